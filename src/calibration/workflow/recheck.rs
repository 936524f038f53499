//! Step 6, white balance recheck: after the exposure step moved shutter, light and gain, the
//! saturation and the balance are measured again and fixed if off.

use crate::calibration::measure::FrameReading;
use crate::calibration::CalibrationError;

use super::gain::GainTask;
use super::white_balance::WbTask;
use super::{reading_text, Ctx, Next};

/// Step 6: after exposure, gain and light changed, check saturation and balance again.
#[derive(Default)]
pub(super) struct RecheckTask {
    stage: RecheckStage,
    lines: Vec<String>,
}

#[derive(Default)]
enum RecheckStage {
    #[default]
    Check,
    Gain(GainTask),
    Balance(WbTask),
    Final,
}

impl RecheckTask {
    pub(super) fn on_frame(
        &mut self,
        ctx: &mut Ctx,
        r: &FrameReading,
    ) -> Result<Next, CalibrationError> {
        let ratios = |ctx: &Ctx, r: &FrameReading| {
            [0, 1, 2].map(|c| r.mean[c] * ctx.data.wb_software[c] / r.mean[1].max(1e-9))
        };
        match &mut self.stage {
            RecheckStage::Check => {
                if r.any_saturated() || r.p999_max() > ctx.target() {
                    self.lines.push(format!(
                        "saturation after the white balance ({}): gain searched again",
                        reading_text(r)
                    ));
                    let mut g = GainTask::default();
                    let next = g.start(ctx)?;
                    self.stage = RecheckStage::Gain(g);
                    return Ok(next);
                }
                self.balance_or_finish(ctx, r, ratios(ctx, r))
            }
            RecheckStage::Gain(g) => match g.on_frame(ctx, r)? {
                Next::Done(lines) => {
                    self.lines.extend(lines.into_iter().take(1));
                    self.stage = RecheckStage::Check;
                    Ok(ctx.settle())
                }
                n => Ok(n),
            },
            RecheckStage::Balance(t) => match t.on_frame(ctx, r)? {
                Next::Done(lines) => {
                    self.lines.extend(lines);
                    self.stage = RecheckStage::Final;
                    Ok(ctx.settle())
                }
                n => Ok(n),
            },
            RecheckStage::Final => {
                let q = ratios(ctx, r);
                ctx.data.wb_residual = q;
                self.lines.push(format!(
                    "balanced: R/G {:.4}, B/G {:.4}; {}",
                    q[0],
                    q[2],
                    reading_text(r)
                ));
                Ok(Next::Done(std::mem::take(&mut self.lines)))
            }
        }
    }

    fn balance_or_finish(
        &mut self,
        ctx: &mut Ctx,
        r: &FrameReading,
        q: [f64; 3],
    ) -> Result<Next, CalibrationError> {
        let off = (q[0] - 1.0).abs().max((q[2] - 1.0).abs());
        if off > ctx.options.wb_tolerance {
            self.lines.push(format!(
                "R/G {:.4}, B/G {:.4}: off by {:.2} %, balanced again",
                q[0],
                q[2],
                100.0 * off
            ));
            let mut t = WbTask::with_neutral(r.mean);
            let next = t.begin_channel(ctx)?;
            self.stage = RecheckStage::Balance(t);
            return Ok(next);
        }
        self.stage = RecheckStage::Final;
        self.on_frame(ctx, r)
    }
}
