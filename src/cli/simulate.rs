//! `brushcam simulate` (being built; see its issue).

use std::process::ExitCode;

#[derive(clap::Args)]
pub struct SimulateArgs {}

pub fn run(_args: SimulateArgs) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`brushcam simulate` is not built yet")
}
