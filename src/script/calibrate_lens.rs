//! The `calibrate lens [views N] [to FILE]` step: the lens and px/mm from views of the simulated
//! checkerboard (`scanner::lens`), fitted by `calibration::lens`; the runner's frame pipeline
//! corrects the lens from the next frame on, and `to FILE` writes the lens-only TOML
//! (`[lens]`, `px_per_mm`, `[lens_calibration]`) through `crate::fsio`.

use std::path::{Path, PathBuf};

use crate::calibration::lens::{calibrate, store, Checkerboard, DetectOptions, FitOptions};
use crate::imaging::UndistortMap;

use super::rig::Rig;
use super::ScriptError;

/// Options of the step.
#[derive(Debug, Clone, PartialEq)]
pub struct LensStep {
    pub views: usize,
    pub output: Option<PathBuf>,
}

impl Default for LensStep {
    fn default() -> Self {
        LensStep {
            views: 9,
            output: None,
        }
    }
}

/// Runs the step: the message and the remap table for the runner's pipeline.
pub(crate) fn run(
    rig: &mut Rig,
    step: &LensStep,
    output: Option<&Path>,
    seed: u64,
) -> Result<(String, UndistortMap), ScriptError> {
    let board = Checkerboard::DEFAULT;
    let views = crate::scanner::lens::simulated_target_views(rig, &board, step.views, seed)
        .map_err(|e| ScriptError::Unsupported {
            what: format!("calibrate lens: {e}"),
        })?;
    let refs: Vec<&[u8]> = views.frames.iter().map(|f| f.as_slice()).collect();
    let unsupported = |what: String| ScriptError::Unsupported { what };
    let cal = calibrate(
        &refs,
        views.width,
        views.height,
        &board,
        &DetectOptions::default(),
        &FitOptions::default(),
    )
    .map_err(|e| unsupported(format!("calibrate lens: {e}")))?;
    let map = UndistortMap::new(&cal.lens, views.width, views.height)
        .map_err(|e| unsupported(format!("calibrate lens: {e}")))?;
    let mut msg = format!(
        "lens from {} views: reprojection RMS {:.3} px ({:.3} uncorrected), k1 {:.5} k2 {:.5} p1 {:.6} p2 {:.6} k3 {:.5} at f {}, px/mm {:.4}; lens correction in force",
        cal.views.len(),
        cal.rms_px,
        cal.rms_uncorrected_px,
        cal.lens.k1,
        cal.lens.k2,
        cal.lens.p1,
        cal.lens.p2,
        cal.lens.k3,
        cal.lens.fx,
        cal.px_per_mm
    );
    if let Some(t) = &views.true_lens {
        msg.push_str(&format!(
            " (within {:.3} px of the simulator's lens)",
            cal.max_difference(t)
        ));
    }
    if let Some(path) = output {
        let created = humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string();
        let text = store::apply_to_profile_text("", &cal, &created, &path.display().to_string())
            .map_err(|e| unsupported(e.to_string()))?;
        crate::fsio::write_atomic(path, text.as_bytes()).map_err(|e| ScriptError::Io {
            path: path.to_path_buf(),
            message: e.source.to_string(),
        })?;
        msg.push_str(&format!("; wrote {}", path.display()));
    }
    Ok((msg, map))
}
