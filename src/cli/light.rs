//! `brushcam light` (being built; see its issue).

use std::process::ExitCode;

#[derive(clap::Args)]
pub struct LightArgs {}

pub fn run(_args: LightArgs) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`brushcam light` is not built yet")
}
