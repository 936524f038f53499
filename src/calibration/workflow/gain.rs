//! Step 3, gain: the largest gain whose 99.9th percentile stays at or under the target with no
//! pixel at 255, by bisection over the raw range. Steps 5 and 6 run it again.

use crate::device::camera::Feature;

use crate::calibration::measure::FrameReading;
use crate::calibration::CalibrationError;

use super::{reading_text, Ctx, Next};

/// Step 3 (and in steps 5 and 6): the largest gain that keeps the 99.9th percentile under the
/// target with nothing at 255.
#[derive(Default)]
pub(super) struct GainTask {
    min: u32,
    lo: u32,
    hi: u32,
    probing: u32,
    stage: GainStage,
    absent: bool,
}

#[derive(Default, PartialEq)]
enum GainStage {
    #[default]
    Base,
    Top,
    Bisect,
    Final,
}

impl GainTask {
    pub(super) fn start(&mut self, ctx: &mut Ctx) -> Result<Next, CalibrationError> {
        let info = ctx.cam.feature_info(Feature::Gain)?;
        if !(info.present && info.modes.manual) {
            self.absent = true;
            self.stage = GainStage::Final;
            return Ok(ctx.settle());
        }
        self.min = info.raw_min;
        self.lo = info.raw_min;
        self.hi = info.raw_max;
        self.probing = info.raw_min;
        ctx.cam.set_raw(Feature::Gain, self.probing)?;
        Ok(ctx.settle())
    }

    /// Within the target: the 99.9th percentile at most the target, nothing at 255, and next to
    /// nothing at 250 and above (noise at high gain throws single pixels up).
    fn ok(ctx: &Ctx, r: &FrameReading) -> bool {
        let near: u64 = (0..3).map(|c| r.histogram.stats(c).near_saturated).sum();
        r.p999_max() <= ctx.target()
            && !r.any_saturated()
            && (near as f64) <= 1e-5 * r.histogram.pixels as f64
    }

    fn set(&mut self, ctx: &mut Ctx, raw: u32) -> Result<Next, CalibrationError> {
        self.probing = raw;
        ctx.cam.set_raw(Feature::Gain, raw)?;
        Ok(ctx.settle())
    }

    pub(super) fn on_frame(
        &mut self,
        ctx: &mut Ctx,
        r: &FrameReading,
    ) -> Result<Next, CalibrationError> {
        let ok = Self::ok(ctx, r);
        match self.stage {
            GainStage::Base => {
                if !ok {
                    self.stage = GainStage::Final;
                    let mut lines = self.done(ctx, r)?;
                    lines.insert(
                        0,
                        format!(
                            "even the minimum gain puts the 99.9th percentile over {}: lower the light",
                            ctx.target()
                        ),
                    );
                    return Ok(Next::Done(lines));
                }
                self.stage = GainStage::Top;
                let hi = self.hi;
                self.set(ctx, hi)
            }
            GainStage::Top => {
                if ok {
                    self.stage = GainStage::Final;
                    return Ok(Next::Done(self.done(ctx, r)?));
                }
                self.stage = GainStage::Bisect;
                self.bisect_next(ctx)
            }
            GainStage::Bisect => {
                if ok {
                    self.lo = self.probing;
                } else {
                    self.hi = self.probing;
                }
                self.bisect_next(ctx)
            }
            GainStage::Final => {
                if !self.absent && r.any_saturated() && self.probing > self.min {
                    // The chosen gain still lets a pixel reach 255 now and then: one notch down.
                    let down = self.probing - 1;
                    return self.set(ctx, down);
                }
                Ok(Next::Done(self.done(ctx, r)?))
            }
        }
    }

    fn bisect_next(&mut self, ctx: &mut Ctx) -> Result<Next, CalibrationError> {
        if self.hi - self.lo <= 1 {
            self.stage = GainStage::Final;
            let lo = self.lo;
            return self.set(ctx, lo);
        }
        let mid = self.lo + (self.hi - self.lo) / 2;
        self.set(ctx, mid)
    }

    fn done(&mut self, ctx: &mut Ctx, r: &FrameReading) -> Result<Vec<String>, CalibrationError> {
        if self.absent {
            ctx.data.gain = None;
            return Ok(vec![format!("no gain control; {}", reading_text(r))]);
        }
        let raw = ctx.cam.get_raw(Feature::Gain)?;
        let abs = ctx.cam.get_absolute(Feature::Gain).ok();
        ctx.data.gain = Some((raw, abs));
        Ok(vec![
            format!(
                "gain raw {raw}{}: 99.9th percentile {} (target <= {}), {} pixels at 255",
                abs.map(|a| format!(" ({a:.2} dB)")).unwrap_or_default(),
                r.p999_max(),
                ctx.target(),
                r.saturated.iter().sum::<u64>()
            ),
            reading_text(r),
        ])
    }
}
