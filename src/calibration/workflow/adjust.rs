//! Adjust by hand ([`super::Workflow::adjust`]): the step's quantity (light level, gain, red
//! white balance, shutter) turned by whole steps and measured; the result stands as the step's
//! outcome, marked as set by hand.

use crate::device::camera::Feature;

use crate::calibration::measure::FrameReading;
use crate::calibration::CalibrationError;

use super::{reading_text, Ctx, Next, Step};

/// Adjust by hand: turn the step's quantity and measure.
pub(super) struct AdjustTask {
    pub(super) step: Step,
    pub(super) delta: i32,
}

fn nudge(raw: u32, delta: i32, step: u32, min: u32, max: u32) -> u32 {
    let v = raw as i64 + delta as i64 * step.max(1) as i64;
    v.clamp(min as i64, max as i64) as u32
}

impl AdjustTask {
    pub(super) fn start(&mut self, ctx: &mut Ctx) -> Result<Next, CalibrationError> {
        match self.step {
            Step::Illumination => {
                let top = ctx.data.light_steps.saturating_sub(1).max(1);
                let l = ctx.data.light_level.unwrap_or(1) as i32 + self.delta;
                let l = l.clamp(1, top as i32) as u8;
                ctx.data.light_level = Some(l);
                ctx.set_level(l)?;
            }
            Step::Gain | Step::WhiteBalance | Step::Exposure => {
                let feature = match self.step {
                    Step::Gain => Feature::Gain,
                    Step::WhiteBalance => Feature::WhiteBalanceVR,
                    _ => Feature::Shutter,
                };
                let info = ctx.cam.feature_info(feature)?;
                if !(info.present && info.modes.manual) {
                    return Err(CalibrationError::Step {
                        step: self.step.title(),
                        message: format!("{feature} cannot be set on this camera"),
                    });
                }
                let raw = ctx.cam.get_raw(feature)?;
                let unit = ((info.raw_max - info.raw_min) / 128).max(1);
                ctx.cam.set_raw(
                    feature,
                    nudge(raw, self.delta, unit, info.raw_min, info.raw_max),
                )?;
            }
            _ => {}
        }
        Ok(ctx.settle())
    }

    pub(super) fn on_frame(
        &mut self,
        ctx: &mut Ctx,
        r: &FrameReading,
    ) -> Result<Next, CalibrationError> {
        let mut lines = vec![format!("set by hand; {}", reading_text(r))];
        match self.step {
            Step::Illumination => lines.push(format!(
                "light level {} (not searched: linearity not checked)",
                ctx.data.light_level.unwrap_or(0)
            )),
            Step::Gain => {
                let raw = ctx.cam.get_raw(Feature::Gain)?;
                let abs = ctx.cam.get_absolute(Feature::Gain).ok();
                ctx.data.gain = Some((raw, abs));
                lines.push(format!("gain raw {raw}"));
                if r.any_saturated() {
                    lines.push("warning: pixels at 255".into());
                }
            }
            Step::WhiteBalance => {
                let raw = ctx.cam.get_raw(Feature::WhiteBalanceVR)?;
                ctx.data.wb_camera[0] = Some(raw);
                let q = r.mean[0] * ctx.data.wb_software[0] / r.mean[1].max(1e-9);
                lines.push(format!("white balance V/R raw {raw}: R/G {q:.4}"));
            }
            Step::Exposure => {
                let t = ctx.cam.get_absolute(Feature::Shutter).ok();
                if let Some(b) = ctx.data.exposure.as_mut() {
                    b.exposure_s = t;
                    if let Some(t) = t {
                        lines.push(format!(
                            "shutter {:.4} ms, bound {:.4} ms{}",
                            1e3 * t,
                            1e3 * b.bound_s,
                            if t > b.bound_s {
                                ": over the Eq. 22 bound, expect motion blur"
                            } else {
                                ""
                            }
                        ));
                    }
                }
            }
            _ => {}
        }
        Ok(Next::Done(lines))
    }
}
