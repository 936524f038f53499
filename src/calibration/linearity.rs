//! The response-linearity test (thesis sec. 5.7, Fig. 16; issue 15 point 3), the analysis half:
//! per-channel mean responses at a rising stimulus (the shutter doubled from a short start, or
//! the light level stepped at a fixed shutter), the straight line fitted to the linear part, the
//! onset of non-linearity and the saturation point; and the shutter sweep that takes the
//! samples through any [`CalibrationCamera`]. No disk: the CSV and the plot are written above.
//!
//! Criteria (the words every report uses):
//! - the linear part: samples whose response is above [`FLOOR_DN`] (clear of the black level's
//!   rounding) and at most half the channel's plateau (the largest response of the run), where
//!   every sensor is linear; a least-squares line `a + b x` through them;
//! - onset of non-linearity: the first sample, in stimulus order, whose response deviates from
//!   the line by more than `tolerance` (2 % by default) of the line's value;
//! - saturation: the first sample at 99 % of the plateau or at the 8-bit clip (254.5 DN).

use std::time::Duration;

use crate::device::camera::{CameraError, Feature};

use super::device::CalibrationCamera;
use super::planes::Planes;
use super::CalibrationError;

/// Errors of a linearity run.
#[derive(Debug, thiserror::Error)]
pub enum LinearityError {
    #[error(transparent)]
    Camera(#[from] CameraError),
    #[error(transparent)]
    Calibration(#[from] CalibrationError),
    #[error("no frame within {0:?} at shutter {1} s")]
    NoFrame(Duration, f64),
    #[error("{0}")]
    Setup(String),
}

/// How the shutter sweep runs.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepOptions {
    /// The first exposure, seconds; each step doubles it.
    pub start_s: f64,
    /// At most this many steps (the sweep stops at saturation or at the shutter's maximum).
    pub max_steps: usize,
    /// Frames skipped after each change (the camera takes the new exposure from the next frame).
    pub settle_frames: usize,
    /// Frames averaged per sample.
    pub average_frames: usize,
    pub frame_timeout: Duration,
}

impl Default for SweepOptions {
    fn default() -> Self {
        SweepOptions {
            start_s: 50e-6,
            max_steps: 16,
            settle_frames: 1,
            average_frames: 2,
            frame_timeout: Duration::from_secs(5),
        }
    }
}

/// The mean response of each channel over `n` frames (Bayer sites: R, both G, B).
pub fn measure<C: CalibrationCamera + ?Sized>(
    cam: &mut C,
    skip: usize,
    n: usize,
    timeout: Duration,
    x: f64,
) -> Result<Sample, LinearityError> {
    for _ in 0..skip {
        cam.frame(timeout)?
            .ok_or(LinearityError::NoFrame(timeout, x))?;
    }
    let mut sums = [0.0f64; 3];
    let mut counts = [0usize; 3];
    for _ in 0..n.max(1) {
        let frame = cam
            .frame(timeout)?
            .ok_or(LinearityError::NoFrame(timeout, x))?;
        let means = Planes::from_frame(&frame)?.channel_means();
        for c in 0..3 {
            if let Some(m) = means[c] {
                sums[c] += m;
                counts[c] += 1;
            }
        }
    }
    let mut means = [None; 3];
    for c in 0..3 {
        if counts[c] > 0 {
            means[c] = Some(sums[c] / counts[c] as f64);
        }
    }
    Ok(Sample { x, means })
}

/// Doubles the shutter from `start_s` until the response saturates ([`saturated`]) or the
/// shutter's range ends, one sample a step (`on_sample` sees each as it comes: the console's
/// chart grows with it). The shutter is left as it was found.
pub fn shutter_sweep<C: CalibrationCamera + ?Sized>(
    cam: &mut C,
    options: &SweepOptions,
    on_sample: &mut dyn FnMut(&Sample),
) -> Result<Vec<Sample>, LinearityError> {
    let info = cam.feature_info(Feature::Shutter)?;
    let Some(range) = info.absolute.filter(|_| info.present) else {
        return Err(LinearityError::Setup(
            "the shutter has no absolute (seconds) control: the sweep needs exposure times".into(),
        ));
    };
    let before = cam.get_raw(Feature::Shutter)?;
    let mut samples = Vec::new();
    let mut exposure = options.start_s.max(range.min);
    let result = (|| {
        for _ in 0..options.max_steps {
            cam.set_absolute(Feature::Shutter, exposure)?;
            let actual = cam.get_absolute(Feature::Shutter)?;
            let s = measure(
                cam,
                options.settle_frames,
                options.average_frames,
                options.frame_timeout,
                actual,
            )?;
            on_sample(&s);
            samples.push(s);
            if saturated(&samples) || exposure * 2.0 > range.max {
                break;
            }
            exposure *= 2.0;
        }
        Ok::<(), LinearityError>(())
    })();
    // Put the shutter back whatever happened (a refused set leaves the camera as it was).
    if let Err(e) = cam.set_raw(Feature::Shutter, before) {
        tracing::warn!("restoring the shutter after the linearity sweep: {e}");
    }
    result.map(|()| samples)
}

/// Responses below this are too close to the black level to judge linearity by.
pub const FLOOR_DN: f64 = 4.0;
/// The default deviation that marks the onset of non-linearity.
pub const DEFAULT_TOLERANCE: f64 = 0.02;
/// A response at or above this is clipped by the 8-bit output.
pub const CLIP_DN: f64 = 254.5;

/// One measurement: the stimulus (exposure in seconds, or a light level) and the mean response
/// of each channel (R, G, B; `None` for a channel the frame has not: gray cameras).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub x: f64,
    pub means: [Option<f64>; 3],
}

/// One channel's verdict.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChannelFit {
    /// Response per unit of stimulus, and at zero stimulus.
    pub slope: f64,
    pub intercept: f64,
    /// Samples the line was fitted to.
    pub fitted: usize,
    /// Stimulus of the first sample off the line by more than the tolerance.
    pub onset: Option<f64>,
    /// Stimulus of the first sample at the plateau or the clip.
    pub saturation: Option<f64>,
    /// The largest response of the run.
    pub plateau: f64,
}

impl ChannelFit {
    /// The line's response at `x`.
    pub fn line(&self, x: f64) -> f64 {
        self.intercept + self.slope * x
    }
}

/// The verdict for every channel present.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearityReport {
    pub tolerance: f64,
    pub channels: [Option<ChannelFit>; 3],
}

/// Channel names in report order.
pub const CHANNEL_NAMES: [&str; 3] = ["red", "green", "blue"];

impl LinearityReport {
    /// One line per channel, saying the criterion.
    pub fn lines(&self, unit: &str) -> Vec<String> {
        let mut out = Vec::new();
        for (name, fit) in CHANNEL_NAMES.iter().zip(self.channels.iter()) {
            let Some(f) = fit else { continue };
            let at =
                |v: Option<f64>| v.map_or("not reached".to_string(), |x| format!("{x:.6} {unit}"));
            out.push(format!(
                "{name:<5} slope {:.4} DN/{unit} (offset {:.2} DN, {} points); onset (> {:.0} % off the line) {}; saturation (99 % of {:.1} DN or clipped) {}",
                f.slope,
                f.intercept,
                f.fitted,
                100.0 * self.tolerance,
                at(f.onset),
                f.plateau,
                at(f.saturation)
            ));
        }
        out
    }
}

/// Whether a run has gone far enough: the last sample is clipped in some channel, or the last
/// two steps raised no channel by more than 1 % (the well is full).
pub fn saturated(samples: &[Sample]) -> bool {
    let Some(last) = samples.last() else {
        return false;
    };
    if last.means.iter().flatten().any(|&m| m >= CLIP_DN) {
        return true;
    }
    if samples.len() < 3 {
        return false;
    }
    let n = samples.len();
    (0..3).all(|c| {
        let v: Vec<f64> = samples[n - 3..].iter().filter_map(|s| s.means[c]).collect();
        v.len() < 3 || (v[2] <= v[1] * 1.01 && v[1] <= v[0] * 1.01)
    })
}

/// Fits every channel present in `samples` (sorted by stimulus here).
pub fn analyse(samples: &[Sample], tolerance: f64) -> Result<LinearityReport, CalibrationError> {
    let mut sorted = samples.to_vec();
    sorted.sort_by(|a, b| a.x.total_cmp(&b.x));
    let mut channels = [None; 3];
    for (c, slot) in channels.iter_mut().enumerate() {
        let points: Vec<(f64, f64)> = sorted
            .iter()
            .filter_map(|s| s.means[c].map(|m| (s.x, m)))
            .collect();
        if points.is_empty() {
            continue;
        }
        *slot = Some(fit_channel(&points, tolerance).ok_or_else(|| {
            CalibrationError::Mismatch {
                what: format!(
                    "{} channel: fewer than two responses between {FLOOR_DN} DN and half its plateau; start the run with a shorter shutter or a dimmer light",
                    CHANNEL_NAMES[c]
                ),
            }
        })?);
    }
    if channels.iter().all(Option::is_none) {
        return Err(CalibrationError::Mismatch {
            what: "no samples to analyse".into(),
        });
    }
    Ok(LinearityReport {
        tolerance,
        channels,
    })
}

fn fit_channel(points: &[(f64, f64)], tolerance: f64) -> Option<ChannelFit> {
    let plateau = points.iter().map(|p| p.1).fold(f64::MIN, f64::max);
    let linear: Vec<(f64, f64)> = points
        .iter()
        .copied()
        .filter(|&(_, y)| y > FLOOR_DN && y <= 0.5 * plateau)
        .collect();
    if linear.len() < 2 {
        return None;
    }
    let n = linear.len() as f64;
    let (sx, sy) = linear
        .iter()
        .fold((0.0, 0.0), |(a, b), &(x, y)| (a + x, b + y));
    let (mx, my) = (sx / n, sy / n);
    let sxx: f64 = linear.iter().map(|&(x, _)| (x - mx) * (x - mx)).sum();
    let sxy: f64 = linear.iter().map(|&(x, y)| (x - mx) * (y - my)).sum();
    if sxx <= 0.0 {
        return None;
    }
    let slope = sxy / sxx;
    let intercept = my - slope * mx;
    let line = |x: f64| intercept + slope * x;
    let onset = points
        .iter()
        .find(|&&(x, y)| {
            let l = line(x);
            l > FLOOR_DN && ((y - l) / l).abs() > tolerance
        })
        .map(|p| p.0);
    let saturation = points
        .iter()
        .find(|&&(_, y)| y >= 0.99 * plateau || y >= CLIP_DN)
        .map(|p| p.0);
    Some(ChannelFit {
        slope,
        intercept,
        fitted: linear.len(),
        onset,
        saturation,
        plateau,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A response linear up to 100 DN, then bending (a knee) and clipped at 255.
    fn knee(x: f64) -> f64 {
        let y = 10.0 * x;
        let bent = if y <= 100.0 {
            y
        } else {
            100.0 + 155.0 * (1.0 - (-(y - 100.0) / 155.0).exp())
        };
        bent.min(255.0)
    }

    #[test]
    fn finds_the_line_the_onset_and_the_plateau() {
        let samples: Vec<Sample> = (0..12)
            .map(|k| {
                let x = 0.5 * 2f64.powi(k);
                Sample {
                    x,
                    means: [Some(knee(x)), Some(knee(2.0 * x)), None],
                }
            })
            .collect();
        let r = analyse(&samples, DEFAULT_TOLERANCE).unwrap();
        let red = r.channels[0].unwrap();
        assert!((red.slope - 10.0).abs() < 1e-9 && red.intercept.abs() < 1e-6);
        // 10x = 100 at x = 10: the doubling after 8 (x = 16, 160 DN linear) is the first off it.
        assert_eq!(red.onset, Some(16.0));
        let green = r.channels[1].unwrap();
        assert!((green.slope - 20.0).abs() < 1e-9);
        assert_eq!(green.onset, Some(8.0));
        assert!(r.channels[2].is_none());
        assert!(red.saturation.unwrap() > red.onset.unwrap());
        assert_eq!(r.lines("s").len(), 2);
        assert!(saturated(&samples));
        assert!(!saturated(&samples[..3]));
    }

    #[test]
    fn too_few_linear_points_is_an_error_naming_the_channel() {
        let samples = [
            Sample {
                x: 1.0,
                means: [Some(200.0), None, None],
            },
            Sample {
                x: 2.0,
                means: [Some(250.0), None, None],
            },
        ];
        let e = analyse(&samples, 0.02).unwrap_err().to_string();
        assert!(
            e.contains("red channel") && e.contains("shorter shutter"),
            "{e}"
        );
    }
}
