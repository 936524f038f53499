//! Step 2, illumination: the searched light segments raised a level at a time until the brightest
//! part of the white target stops following the rest ([`LinearityProbe`]); the last linear level
//! is kept. Step 5 runs it again after it cuts the shutter.

use crate::device::camera::Feature;
use crate::imaging::Frame;

use crate::calibration::measure::{FrameReading, LinearityProbe};
use crate::calibration::CalibrationError;

use super::{reading_text, Ctx, Next, Step};

/// One light level of step 2.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LinearityPoint {
    pub level: u8,
    /// Brightest-to-middle response ratio against the reference level (1 = linear).
    pub compression: f64,
    pub p999_max: u8,
    pub green_mean: f64,
}

/// Step 2 (and again in step 5): raise the light until the response bends.
#[derive(Default)]
pub(super) struct IllumTask {
    level: u8,
    max: u8,
    probe: Option<LinearityProbe>,
    reference_level: u8,
    suspect: Option<u8>,
    chosen: Option<u8>,
    points: Vec<LinearityPoint>,
}

impl IllumTask {
    pub(super) fn start(&mut self, ctx: &mut Ctx) -> Result<Next, CalibrationError> {
        let steps = ctx.light.identify()?.steps;
        ctx.data.light_steps = steps;
        self.max = steps.saturating_sub(1).max(1);
        // The search runs at minimum gain: the bend is in the sensor's well, before the gain.
        let info = ctx.cam.feature_info(Feature::Gain)?;
        if info.present && info.modes.manual {
            ctx.cam.set_raw(Feature::Gain, info.raw_min)?;
        }
        self.level = 1;
        ctx.set_level(self.level)?;
        Ok(ctx.settle())
    }

    fn finish(&mut self, ctx: &mut Ctx, level: u8) -> Result<Next, CalibrationError> {
        let level = level.max(self.reference_level.max(1));
        self.chosen = Some(level);
        ctx.set_level(level)?;
        Ok(ctx.settle())
    }

    pub(super) fn on_frame(
        &mut self,
        ctx: &mut Ctx,
        frame: &Frame,
        r: &FrameReading,
    ) -> Result<Next, CalibrationError> {
        if let Some(level) = self.chosen {
            ctx.data.light_level = Some(level);
            ctx.data.linearity = self.points.clone();
            let at = |l: u8| self.points.iter().find(|p| p.level == l);
            let mut lines = vec![format!(
                "level {level} of {} kept: the last linear one (reference level {})",
                self.max, self.reference_level
            )];
            for p in &self.points {
                lines.push(format!(
                    "  level {:>2}: compression {:.4}, p99.9 {:>3}, green mean {:.1}",
                    p.level, p.compression, p.p999_max, p.green_mean
                ));
            }
            if at(level + 1).is_none() && level == self.max {
                lines.push("the light's maximum is still linear".into());
            }
            lines.push(format!("at level {level}: {}", reading_text(r)));
            return Ok(Next::Done(lines));
        }
        let clipped = r.any_saturated();
        let compression = match &self.probe {
            None => {
                if r.mean.iter().copied().fold(0.0, f64::max) >= 32.0 && !clipped {
                    self.probe = Some(LinearityProbe::new(frame)?);
                    self.reference_level = self.level;
                }
                1.0
            }
            Some(p) => p.compression(frame)?.1,
        };
        self.points.push(LinearityPoint {
            level: self.level,
            compression,
            p999_max: r.p999_max(),
            green_mean: r.mean[1],
        });
        let bent = clipped || compression < 1.0 - ctx.options.linearity_tolerance;
        if bent {
            match self.suspect {
                // Two bent levels in a row: the first of them was past the limit.
                Some(s) => return self.finish(ctx, s - 1),
                None if clipped || self.level == self.max => {
                    return self.finish(ctx, self.level - 1)
                }
                None => self.suspect = Some(self.level),
            }
        } else {
            // A lone low reading was noise.
            self.suspect = None;
        }
        if self.level >= self.max {
            if self.probe.is_none() {
                return Err(CalibrationError::Step {
                    step: Step::Illumination.title(),
                    message: format!(
                        "the white target is too dark even at full light ({})",
                        reading_text(r)
                    ),
                });
            }
            return self.finish(ctx, self.max);
        }
        self.level += 1;
        ctx.set_level(self.level)?;
        Ok(ctx.settle())
    }
}
