//! The guided linearity run on the rig (issue 15 point 3, thesis sec. 5.7 and Fig. 16), shared by
//! `brushcam calibrate linearity` and the script step: the four square segments at one level, the
//! shutter doubled from a short start until the response saturates
//! ([`crate::calibration::linearity::shutter_sweep`]), then the light stepped 1..=15 at the
//! longest shutter that was still on the line in every channel. The camera's shutter and the
//! light levels are put back afterwards, whatever happened: a script goes on with them.

use crate::calibration::linearity::{
    analyse, measure, shutter_sweep, LinearityError, LinearityReport, Sample, SweepOptions,
    DEFAULT_TOLERANCE,
};
use crate::device::camera::Feature;
use crate::device::light::{LightController, SegmentLevels};

use super::calibration::RigCamera;
use super::rig::Rig;
use super::ScannerError;

/// How the run goes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearityPlan {
    /// Level (1..=15) of the four square segments during the shutter sweep.
    pub level: u8,
    /// The first exposure, seconds.
    pub start_s: f64,
}

impl Default for LinearityPlan {
    fn default() -> Self {
        LinearityPlan {
            level: 8,
            start_s: 50e-6,
        }
    }
}

/// Which part of the run a sample belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sweep {
    Shutter,
    Light,
}

/// What the run measured.
#[derive(Debug, Clone)]
pub struct LinearityRun {
    pub shutter: Vec<Sample>,
    pub report: LinearityReport,
    /// The shutter the light steps were taken at, seconds.
    pub light_shutter_s: f64,
    pub light: Vec<Sample>,
    /// `None` with why when the light steps could not be analysed (too few on the line).
    pub light_report: Result<LinearityReport, String>,
}

fn failed(e: LinearityError) -> ScannerError {
    match e {
        LinearityError::Camera(e) => ScannerError::Camera(e),
        other => ScannerError::Unsupported {
            what: format!("linearity test: {other}"),
        },
    }
}

/// Runs the test on `rig` (its camera looking at a white target); `on_sample` sees each sample
/// as it is taken.
pub fn run(
    rig: &mut Rig,
    plan: &LinearityPlan,
    on_sample: &mut dyn FnMut(Sweep, &Sample),
) -> Result<LinearityRun, ScannerError> {
    if !(1..=15).contains(&plan.level) {
        return Err(ScannerError::Unsupported {
            what: format!(
                "linearity test: light level {}: expected 1 to 15",
                plan.level
            ),
        });
    }
    if !(plan.start_s.is_finite() && plan.start_s > 0.0) {
        return Err(ScannerError::Unsupported {
            what: format!(
                "linearity test: first exposure {} s: expected a positive time",
                plan.start_s
            ),
        });
    }
    let lights_before = rig.light.get()?;
    let shutter_before = rig.camera.get_raw(Feature::Shutter)?;
    let result = sweeps(rig, plan, on_sample);
    // Put back whatever happened; a failure here is said, the run's own error wins.
    if let Err(e) = rig.camera.set_raw(Feature::Shutter, shutter_before) {
        tracing::warn!("linearity test: restoring the shutter: {e}");
    }
    if let Err(e) = rig.light.set_all(lights_before) {
        tracing::warn!("linearity test: restoring the lights: {e}");
    }
    result
}

fn sweeps(
    rig: &mut Rig,
    plan: &LinearityPlan,
    on_sample: &mut dyn FnMut(Sweep, &Sample),
) -> Result<LinearityRun, ScannerError> {
    let l = plan.level;
    rig.light.set_all(SegmentLevels::new(l, l, l, l, 0))?;
    let options = SweepOptions {
        start_s: plan.start_s,
        // A simulated camera renders on request: nothing is in flight after a change.
        settle_frames: if rig.mock.is_some() { 0 } else { 2 },
        ..SweepOptions::default()
    };
    let credits = RigCamera::credits_of(rig);
    let mut camera = RigCamera::new(&mut rig.camera, credits);
    let shutter = shutter_sweep(&mut camera, &options, &mut |s| on_sample(Sweep::Shutter, s))
        .map_err(failed)?;
    let report = analyse(&shutter, DEFAULT_TOLERANCE).map_err(|e| ScannerError::Unsupported {
        what: format!("linearity test: {e}"),
    })?;
    // The light steps at the longest shutter still on the line in every channel.
    let fixed = shutter
        .iter()
        .map(|s| s.x)
        .filter(|&x| {
            report
                .channels
                .iter()
                .flatten()
                .all(|f| f.onset.is_none_or(|o| x < o))
        })
        .fold(options.start_s, f64::max);
    camera
        .set_absolute(Feature::Shutter, fixed)
        .map_err(ScannerError::Camera)?;
    drop(camera);
    let mut light = Vec::new();
    for level in 1..=15u8 {
        rig.light
            .set_all(SegmentLevels::new(level, level, level, level, 0))?;
        let credits = RigCamera::credits_of(rig);
        let mut camera = RigCamera::new(&mut rig.camera, credits);
        let s = measure(
            &mut camera,
            options.settle_frames,
            options.average_frames,
            options.frame_timeout,
            f64::from(level),
        )
        .map_err(failed)?;
        on_sample(Sweep::Light, &s);
        light.push(s);
    }
    let light_report = analyse(&light, DEFAULT_TOLERANCE).map_err(|e| e.to_string());
    Ok(LinearityRun {
        shutter,
        report,
        light_shutter_s: fixed,
        light,
        light_report,
    })
}
