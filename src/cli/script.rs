//! `brushcam script` (being built; see its issue).

use std::process::ExitCode;

#[derive(clap::Args)]
pub struct ScriptArgs {}

pub fn run(_args: ScriptArgs) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`brushcam script` is not built yet")
}
