//! `brushcam camera` (being built; see its issue).

use std::process::ExitCode;

#[derive(clap::Args)]
pub struct CameraArgs {}

pub fn run(_args: CameraArgs) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`brushcam camera` is not built yet")
}
