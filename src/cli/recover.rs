//! `brushcam recover` (being built; see its issue).

use std::process::ExitCode;

#[derive(clap::Args)]
pub struct RecoverArgs {}

pub fn run(_args: RecoverArgs) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`brushcam recover` is not built yet")
}
