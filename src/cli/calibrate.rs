//! `brushcam calibrate` (being built; see its issue).

use std::process::ExitCode;

#[derive(clap::Args)]
pub struct CalibrateArgs {}

pub fn run(_args: CalibrateArgs) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`brushcam calibrate` is not built yet")
}
