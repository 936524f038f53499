//! `brushcam mosaic` (being built; see its issue).

use std::process::ExitCode;

#[derive(clap::Args)]
pub struct MosaicArgs {}

pub fn run(_args: MosaicArgs) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`brushcam mosaic` is not built yet")
}
