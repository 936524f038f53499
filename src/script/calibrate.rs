//! The `calibrate white` step: the guided white-target calibration of [`crate::calibration`]
//! ([`Workflow::run_to_end`], every step accepted) on the rig's camera and LED controller, the
//! same machine the console's wizard and `brushcam calibrate` run. The camera keeps the settings
//! the workflow leaves (light level, gain, white balance, shutter); the caller puts the gain map
//! (with the software white balance folded in) into its frame pipeline.

use std::path::{Path, PathBuf};
use std::time::Duration;

use rand::{Rng, SeedableRng};

use crate::calibration::{CalibrationError, Workflow, WorkflowOptions};
use crate::geometry::Pose;
use crate::imaging::FlatField;
use crate::scanner::calibration::RigCamera;

use super::parse::CalibrateOptions;
use super::rig::Rig;
use super::ScriptError;

/// The figures of a finished white calibration that expectations check.
#[derive(Debug, Clone)]
pub(crate) struct CalibrationResult {
    pub profile: PathBuf,
    /// Worst channel's illumination non-uniformity, fraction.
    pub nonuniformity: f64,
    /// Worst channel's noise before smoothing, fraction.
    pub flat_rms: f64,
    /// Channel mean / green mean after the balance, R, G, B.
    pub wb_residual: [f64; 3],
    pub snapshots: usize,
    pub gain: Option<u32>,
    pub light_level: Option<u8>,
    pub exposure_s: Option<f64>,
    pub bound_s: Option<f64>,
    /// One line per step, for the step's message.
    pub summary: String,
}

/// A profile path under `work_dir/calibration/` that does not exist yet, named after the script.
pub(crate) fn default_output(work_dir: &Path, script: &str) -> PathBuf {
    fresh_output(&work_dir.join("calibration"), script)
}

/// `root/STEM`, or `root/STEM-2`, `-3`, ... : the first that does not exist yet, `STEM` the
/// script's file stem (`script` if it has none). A step's default output never lands on an
/// earlier run's files.
pub(crate) fn fresh_output(root: &Path, script: &str) -> PathBuf {
    let stem = Path::new(script)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "script".into());
    (1..)
        .map(|k| match k {
            1 => root.join(&stem),
            k => root.join(format!("{stem}-{k}")),
        })
        .find(|p| !p.exists())
        .unwrap_or_else(|| root.to_path_buf())
}

/// Runs the white calibration on `rig` and writes the profile to `output`. Returns the figures
/// and the gain map the pipeline should apply (software white balance folded in).
pub(crate) fn run_white(
    rig: &mut Rig,
    o: &CalibrateOptions,
    output: PathBuf,
    seed: u64,
) -> Result<(CalibrationResult, FlatField), ScriptError> {
    // Refused before any device is touched: the workflow would only find out at its last step.
    let toml_path = if output.extension().is_some_and(|e| e == "toml") {
        output.clone()
    } else {
        output.join(crate::calibration::profile::PROFILE_FILE)
    };
    if toml_path.exists() {
        return Err(CalibrationError::Exists { path: toml_path }.into());
    }
    let simulated = rig.mock.is_some();
    let defaults = WorkflowOptions::default();
    let options = WorkflowOptions {
        snapshots: o.snapshots as usize,
        max_speed_mm_s: o.max_speed_mm_s.unwrap_or(defaults.max_speed_mm_s),
        px_per_mm: rig.px_per_mm,
        p999_target: o.target.unwrap_or(defaults.p999_target),
        dark_frame: o.dark,
        output: Some(output),
        // The simulated camera renders on request: nothing is in flight after a change.
        settle_frames: if simulated { 0 } else { defaults.settle_frames },
        frame_timeout: if simulated {
            Duration::from_secs(5)
        } else {
            defaults.frame_timeout
        },
        ..defaults
    };
    // Frames granted before the step and not taken would be measured as if taken after a change.
    let credits = RigCamera::credits_of(rig);
    let stream = rig.camera.stream();
    while stream.try_recv().is_some() {}

    let mock = rig.mock.clone();
    let (cx, cy) = (rig.home.x, rig.home.y);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_ca1b);
    let mut mover = move |i: usize| match &mock {
        // The simulated operator puts the scanner somewhere new on the white target.
        Some(c) => c.set_pose(Pose::new(
            cx * rng.gen_range(0.2..1.8),
            cy * rng.gen_range(0.2..1.8),
            rng.gen_range(-3.1..3.1),
        )),
        None => tracing::info!(
            "snapshot {}: move the scanner to a new place on the white target",
            i + 1
        ),
    };
    let mut camera = RigCamera::new(&mut rig.camera, credits);
    let mut wf = Workflow::new(options);
    let mut lines = Vec::new();
    let result = wf.run_to_end(&mut camera, &mut rig.light, &mut mover, &mut |outcome| {
        tracing::info!(step = %outcome.step, "{}", outcome.lines.join("; "));
        if let Some(first) = outcome.lines.first() {
            lines.push(format!("{}: {first}", outcome.step.title()));
        }
    });
    if let Some(c) = &rig.mock {
        c.set_pose(Pose::new(cx, cy, 0.0));
    }
    result?;
    // A script has no operator to confirm the thesis' manual set-up: say it was not confirmed.
    let skipped: Vec<&str> = wf
        .manual_records()
        .iter()
        .filter(|r| !r.confirmed)
        .map(|r| r.step.title())
        .collect();
    if !skipped.is_empty() {
        tracing::info!(
            "manual set-up not confirmed in a scripted run: {}",
            skipped.join(", ")
        );
        lines.insert(
            0,
            format!(
                "manual set-up skipped (scripted run): {}",
                skipped.join(", ")
            ),
        );
    }
    let data = wf.data();
    let flat = wf
        .applied_flat_field()
        .ok_or_else(|| ScriptError::Unsupported {
            what: "the calibration produced no flat field".into(),
        })?;
    let (_, stats) = data.flat.as_ref().ok_or_else(|| ScriptError::Unsupported {
        what: "the calibration produced no flat field".into(),
    })?;
    let worst = |v: &[f64; 3]| v.iter().copied().fold(0.0, f64::max);
    let result = CalibrationResult {
        profile: data.saved.clone().unwrap_or_default(),
        nonuniformity: worst(&stats.nonuniformity),
        flat_rms: worst(&stats.residual_rms),
        wb_residual: data.wb_residual,
        snapshots: stats.used,
        gain: data.gain.map(|g| g.0),
        light_level: data.light_level,
        exposure_s: data.exposure.and_then(|e| e.exposure_s),
        bound_s: data.exposure.map(|e| e.bound_s),
        summary: lines.join("; "),
    };
    Ok((result, flat))
}
