//! The `calibrate linearity [level N] [to DIR]` step: the response-linearity test
//! ([`crate::scanner::linearity`]) on the rig's camera, which should look at the white target
//! (`connect mock ... white`), its files written by [`crate::output::linearity`] into `DIR`
//! (default `linearity/SCRIPT/` in the work folder; never over existing files). The shutter and
//! the lights are as before the step afterwards.

use std::path::{Path, PathBuf};

use crate::calibration::linearity::CHANNEL_NAMES;
use crate::output::linearity::{self as files, LinearityData};
use crate::scanner::linearity::{self, LinearityPlan};

use super::rig::Rig;
use super::ScriptError;

/// Options of the step.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearityStep {
    /// Level of the four square segments during the shutter sweep, 1..=15.
    pub level: u8,
    pub output: Option<PathBuf>,
}

impl Default for LinearityStep {
    fn default() -> Self {
        LinearityStep {
            level: LinearityPlan::default().level,
            output: None,
        }
    }
}

/// A folder under `work_dir/linearity/` that does not exist yet, named after the script.
pub(crate) fn default_output(work_dir: &Path, script: &str) -> PathBuf {
    super::calibrate::fresh_output(&work_dir.join("linearity"), script)
}

/// Runs the step; its message.
pub(crate) fn run(
    rig: &mut Rig,
    step: &LinearityStep,
    output: &Path,
) -> Result<String, ScriptError> {
    let unsupported = |what: String| ScriptError::Unsupported { what };
    // Refused before anything is measured.
    files::check(output, false).map_err(|e| unsupported(format!("calibrate linearity: {e}")))?;
    let plan = LinearityPlan {
        level: step.level,
        ..LinearityPlan::default()
    };
    let run = linearity::run(rig, &plan, &mut |_, s| {
        tracing::info!(x = s.x, means = ?s.means, "linearity sample");
    })?;
    let data = LinearityData {
        shutter: &run.shutter,
        report: &run.report,
        light: &run.light,
        light_report: run.light_report.as_ref().ok(),
    };
    let [csv, png] = files::write(output, &data, false)
        .map_err(|e| unsupported(format!("calibrate linearity: {e}")))?;
    let channels: Vec<String> = run
        .report
        .channels
        .iter()
        .enumerate()
        .filter_map(|(c, f)| {
            f.map(|f| {
                format!(
                    "{} {:.0} DN/s, onset {}, saturation {}",
                    CHANNEL_NAMES[c],
                    f.slope,
                    f.onset
                        .map_or("none".into(), |o| format!("{:.3} ms", o * 1e3)),
                    f.saturation
                        .map_or("none".into(), |s| format!("{:.3} ms", s * 1e3))
                )
            })
        })
        .collect();
    Ok(format!(
        "linearity over {} shutter steps and {} light steps: {}; wrote {} and {}",
        run.shutter.len(),
        run.light.len(),
        channels.join("; "),
        csv.display(),
        png.display()
    ))
}
