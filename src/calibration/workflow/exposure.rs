//! Step 5, exposure bound: `T = delta / v` (Eq. 22); a longer shutter is cut to it and the light
//! and gain searches run again to compensate.

use crate::device::camera::Feature;
use crate::imaging::{Frame, PixelFormat};

use crate::calibration::measure::FrameReading;
use crate::calibration::CalibrationError;

use super::gain::GainTask;
use super::illumination::IllumTask;
use super::white_balance::WB_FEATURES;
use super::{reading_text, Ctx, Next, Step};

/// Eq. 22: the longest exposure for a hand speed, and what it was set to.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ExposureBound {
    pub max_speed_mm_s: f64,
    pub px_per_mm: f64,
    pub delta_px: f64,
    /// `T = delta / (v px_per_mm)`, seconds.
    pub bound_s: f64,
    /// The shutter in force, seconds (None when the camera has no absolute shutter).
    pub exposure_s: Option<f64>,
}

impl ExposureBound {
    pub fn new(max_speed_mm_s: f64, px_per_mm: f64, delta_px: f64) -> Self {
        ExposureBound {
            max_speed_mm_s,
            px_per_mm,
            delta_px,
            bound_s: max_exposure_s(delta_px, max_speed_mm_s * px_per_mm),
            exposure_s: None,
        }
    }

    /// The fastest hand speed the exposure in force allows, mm/s (what the console's guard shows).
    pub fn allowed_speed_mm_s(&self) -> Option<f64> {
        self.exposure_s
            .filter(|&t| t > 0.0)
            .map(|t| self.delta_px / t / self.px_per_mm)
    }
}

/// Eq. 22: `T = delta / v` for motion `delta` pixels per exposure at `v` pixels per second.
pub fn max_exposure_s(delta_px: f64, speed_px_s: f64) -> f64 {
    if speed_px_s > 0.0 {
        delta_px / speed_px_s
    } else {
        f64::INFINITY
    }
}

/// Blur allowed during one exposure (thesis' rule of thumb): 1 px for Bayer, 0.5 px otherwise.
pub fn blur_delta_px(format: PixelFormat) -> f64 {
    match format {
        PixelFormat::Bayer8(_) => 1.0,
        _ => 0.5,
    }
}

/// Step 5: cut the shutter to the Eq. 22 bound and make up for it with light and gain.
#[derive(Default)]
pub(super) struct ExposureTask {
    stage: ExposureStage,
    lines: Vec<String>,
    /// The camera's white balance, set aside while the light search runs at neutral.
    balance: Vec<(Feature, u32)>,
}

#[derive(Default)]
enum ExposureStage {
    #[default]
    Measure,
    Illumination(IllumTask),
    Gain(GainTask),
}

impl ExposureTask {
    pub(super) fn start(&mut self, ctx: &mut Ctx) -> Result<Next, CalibrationError> {
        let format = ctx
            .data
            .mode
            .as_ref()
            .map(|m| m.format)
            .unwrap_or(PixelFormat::Gray8);
        let delta = ctx.options.blur_delta_px.unwrap_or(blur_delta_px(format));
        let mut bound =
            ExposureBound::new(ctx.options.max_speed_mm_s, ctx.options.px_per_mm, delta);
        self.lines.push(format!(
            "T = delta / v = {delta} px / ({} mm/s x {} px/mm) = {:.4} ms",
            ctx.options.max_speed_mm_s,
            ctx.options.px_per_mm,
            1e3 * bound.bound_s
        ));
        let info = ctx.cam.feature_info(Feature::Shutter)?;
        if info.absolute.is_none() || !info.present {
            self.lines.push(
                "the shutter has no absolute scale: Eq. 22 cannot be checked, shutter left as is"
                    .into(),
            );
            ctx.data.exposure = Some(bound);
            return Ok(ctx.settle());
        }
        let current = ctx.cam.get_absolute(Feature::Shutter)?;
        if current <= bound.bound_s {
            bound.exposure_s = Some(current);
            self.lines.push(format!(
                "exposure {:.4} ms is within the bound",
                1e3 * current
            ));
            ctx.data.exposure = Some(bound);
            return Ok(ctx.settle());
        }
        // The nearest raw step may land above the bound: step down until it does not.
        let _ = ctx.cam.set_absolute(Feature::Shutter, bound.bound_s);
        let mut t = ctx.cam.get_absolute(Feature::Shutter)?;
        let mut guard = 0;
        while t > bound.bound_s && guard < 64 {
            let raw = ctx.cam.get_raw(Feature::Shutter)?;
            if raw <= info.raw_min {
                break;
            }
            ctx.cam.set_raw(Feature::Shutter, raw - 1)?;
            t = ctx.cam.get_absolute(Feature::Shutter)?;
            guard += 1;
        }
        if t > bound.bound_s {
            return Err(CalibrationError::Step {
                step: Step::Exposure.title(),
                message: format!(
                    "the shortest shutter {:.4} ms is longer than the bound {:.4} ms",
                    1e3 * t,
                    1e3 * bound.bound_s
                ),
            });
        }
        bound.exposure_s = Some(t);
        ctx.data.exposure = Some(bound);
        self.lines.push(format!(
            "shutter cut from {:.4} ms to {:.4} ms; light and gain searched again to compensate",
            1e3 * current,
            1e3 * t
        ));
        // The search judges the channel with the most signal as the one with the most electrons,
        // which holds only at neutral white balance: set the balance aside meanwhile.
        self.balance.clear();
        for f in WB_FEATURES {
            let info = ctx.cam.feature_info(f)?;
            if info.present && info.modes.manual {
                self.balance.push((f, ctx.cam.get_raw(f)?));
                let mid = info.raw_min + (info.raw_max - info.raw_min).div_ceil(2);
                ctx.cam.set_raw(f, mid)?;
            }
        }
        let mut illum = IllumTask::default();
        let next = illum.start(ctx)?;
        self.stage = ExposureStage::Illumination(illum);
        Ok(next)
    }

    pub(super) fn on_frame(
        &mut self,
        ctx: &mut Ctx,
        frame: &Frame,
        r: &FrameReading,
    ) -> Result<Next, CalibrationError> {
        match &mut self.stage {
            ExposureStage::Measure => {
                let b = ctx.data.exposure;
                if let Some(v) = b.and_then(|b| b.allowed_speed_mm_s()) {
                    self.lines
                        .push(format!("allowed hand speed at this exposure: {v:.1} mm/s"));
                }
                self.lines.push(reading_text(r));
                Ok(Next::Done(std::mem::take(&mut self.lines)))
            }
            ExposureStage::Illumination(t) => match t.on_frame(ctx, frame, r)? {
                Next::Done(lines) => {
                    self.lines.extend(lines.into_iter().take(1));
                    for &(f, raw) in &self.balance {
                        ctx.cam.set_raw(f, raw)?;
                    }
                    let mut g = GainTask::default();
                    let next = g.start(ctx)?;
                    self.stage = ExposureStage::Gain(g);
                    Ok(next)
                }
                n => Ok(n),
            },
            ExposureStage::Gain(g) => match g.on_frame(ctx, r)? {
                Next::Done(lines) => {
                    self.lines.extend(lines.into_iter().take(1));
                    self.stage = ExposureStage::Measure;
                    Ok(ctx.settle())
                }
                n => Ok(n),
            },
        }
    }
}
