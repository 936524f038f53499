//! `brushcam console` (being built; see its issue).

use std::process::ExitCode;

#[derive(clap::Args)]
pub struct ConsoleArgs {}

pub fn run(_args: ConsoleArgs, _log: &str) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`brushcam console` is not built yet")
}
