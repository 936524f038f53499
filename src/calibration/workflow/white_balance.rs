//! Step 4, white balance: per-channel software gains from the white-target means, coarse (in
//! 1/256 steps, like the thesis' 550/256) where the camera's own control is too weak, then the
//! camera's white balance tuned by bisection; and the software gains folded into the gain map.
//! Step 6 runs it again when the balance drifted.

use crate::device::camera::Feature;
use crate::imaging::{FlatField, PixelFormat};

use crate::calibration::measure::FrameReading;
use crate::calibration::CalibrationError;

use super::{channel_name, Ctx, Next};

/// Multiplies each pixel's gain by its channel's software white-balance gain.
pub fn fold_white_balance(
    ff: &FlatField,
    format: PixelFormat,
    wb: [f64; 3],
) -> Result<FlatField, CalibrationError> {
    let (w, h) = (ff.width() as usize, ff.height() as usize);
    let channels = ff.channels();
    let gains: Vec<f32> = (0..ff.gains().len())
        .map(|i| {
            let c = match (format, channels) {
                (_, 3) => i % 3,
                (PixelFormat::Bayer8(p), _) => {
                    let (x, y) = ((i % w) as u32, (i / w) as u32);
                    crate::imaging::channel_index(p.channel_at(x, y))
                }
                _ => 1,
            };
            let _ = h;
            (ff.gain(i).unwrap_or(1.0) * wb[c]) as f32
        })
        .collect();
    FlatField::from_gains(
        ff.width(),
        ff.height(),
        channels,
        &gains,
        ff.dark().map(|d| d.to_vec()),
    )
    .map_err(CalibrationError::Imaging)
}

/// Step 4 (and in step 6): software coarse gains and the camera's white balance.
#[derive(Default)]
pub(super) struct WbTask {
    stage: WbStage,
    /// 0: red (V/R), 1: blue (U/B).
    channel: usize,
    neutral: [f64; 3],
    lo: u32,
    hi: u32,
    probing: u32,
    /// (raw, balance error) of every probe of the current channel.
    probes: Vec<(u32, f64)>,
    lines: Vec<String>,
}

#[derive(Default, PartialEq, Clone, Copy)]
enum WbStage {
    #[default]
    Neutral,
    Top,
    Bisect,
    Final,
}

pub(super) const WB_FEATURES: [Feature; 2] = [Feature::WhiteBalanceVR, Feature::WhiteBalanceUB];
const WB_CHANNEL: [usize; 2] = [0, 2];

impl WbTask {
    /// A balance from channel means already measured (step 6 has them in hand).
    pub(super) fn with_neutral(neutral: [f64; 3]) -> Self {
        WbTask {
            neutral,
            ..WbTask::default()
        }
    }

    pub(super) fn start(&mut self, ctx: &mut Ctx) -> Result<Next, CalibrationError> {
        self.stage = WbStage::Neutral;
        self.channel = 0;
        Ok(ctx.settle())
    }

    fn balance_error(ctx: &Ctx, r: &FrameReading, c: usize) -> f64 {
        r.mean[c] * ctx.data.wb_software[c] / r.mean[1].max(1e-9) - 1.0
    }

    pub(super) fn on_frame(
        &mut self,
        ctx: &mut Ctx,
        r: &FrameReading,
    ) -> Result<Next, CalibrationError> {
        match self.stage {
            WbStage::Neutral => {
                self.neutral = r.mean;
                self.begin_channel(ctx)
            }
            WbStage::Top => {
                let c = WB_CHANNEL[self.channel];
                let top = r.mean[c];
                if top * 1.002 < r.mean[1] {
                    // The camera's control is too weak (the thesis' red channel): a coarse
                    // software gain in 1/256 steps brings the channel within its reach.
                    let k = (256.0 * r.mean[1] / top.max(1e-9)).ceil();
                    ctx.data.wb_software[c] = k / 256.0;
                    self.lines.push(format!(
                        "{}: the camera's white balance reaches only {:.3} of green; software gain {}/256",
                        channel_name(c),
                        top / r.mean[1],
                        k
                    ));
                } else {
                    ctx.data.wb_software[c] = 1.0;
                }
                self.probes
                    .push((self.probing, Self::balance_error(ctx, r, c)));
                self.stage = WbStage::Bisect;
                self.bisect_next(ctx)
            }
            WbStage::Bisect => {
                let c = WB_CHANNEL[self.channel];
                let e = Self::balance_error(ctx, r, c);
                self.probes.push((self.probing, e));
                if e < 0.0 {
                    self.lo = self.probing;
                } else {
                    self.hi = self.probing;
                }
                self.bisect_next(ctx)
            }
            WbStage::Final => {
                let c = WB_CHANNEL[self.channel];
                let mut e = Self::balance_error(ctx, r, c);
                if e.abs() > ctx.options.wb_tolerance {
                    // Out of the camera's reach (or between its steps): software takes the rest.
                    ctx.data.wb_software[c] /= 1.0 + e;
                    self.lines.push(format!(
                        "{}: {:.2} % left after the camera's control, taken up in software",
                        channel_name(c),
                        100.0 * e
                    ));
                    e = 0.0;
                }
                self.lines.push(format!(
                    "{}: camera {} raw {}, software {:.4}: {}/G = {:.4}",
                    channel_name(c),
                    WB_FEATURES[self.channel],
                    self.probing,
                    ctx.data.wb_software[c],
                    channel_name(c),
                    1.0 + e
                ));
                ctx.data.wb_camera[self.channel] = Some(self.probing);
                self.channel += 1;
                self.begin_channel(ctx)
            }
        }
    }

    /// Starts the next channel, or finishes.
    pub(super) fn begin_channel(&mut self, ctx: &mut Ctx) -> Result<Next, CalibrationError> {
        self.probes.clear();
        while self.channel < 2 {
            let feature = WB_FEATURES[self.channel];
            let c = WB_CHANNEL[self.channel];
            let info = ctx.cam.feature_info(feature)?;
            if info.present && info.modes.manual && self.neutral[c] > 0.0 {
                self.lo = info.raw_min;
                self.hi = info.raw_max;
                self.stage = WbStage::Top;
                self.probing = info.raw_max;
                ctx.cam.set_raw(feature, info.raw_max)?;
                return Ok(ctx.settle());
            }
            // No camera control: software does it all.
            let g = self.neutral[1] / self.neutral[c].max(1e-9);
            ctx.data.wb_software[c] = g;
            ctx.data.wb_camera[self.channel] = None;
            self.lines.push(format!(
                "{}: no camera white balance ({feature}); software gain {g:.4}",
                channel_name(c)
            ));
            self.channel += 1;
        }
        Ok(Next::Done(std::mem::take(&mut self.lines)))
    }

    fn bisect_next(&mut self, ctx: &mut Ctx) -> Result<Next, CalibrationError> {
        let feature = WB_FEATURES[self.channel];
        if self.hi - self.lo <= 1 {
            // The probe closest to neutral.
            let best = self
                .probes
                .iter()
                .filter(|(raw, _)| *raw == self.lo || *raw == self.hi)
                .min_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
                .map(|p| p.0)
                .unwrap_or(self.lo);
            self.probing = best;
            self.stage = WbStage::Final;
            ctx.cam.set_raw(feature, best)?;
            return Ok(ctx.settle());
        }
        let mid = self.lo + (self.hi - self.lo) / 2;
        self.probing = mid;
        ctx.cam.set_raw(feature, mid)?;
        Ok(ctx.settle())
    }
}
