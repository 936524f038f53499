//! Step 7, flat field: an optional dark frame with the lights off, then N white snapshots at
//! different positions, screened and combined ([`crate::calibration::flatfield`]); and the
//! flatness measure of a corrected white frame.

use crate::device::light::SegmentLevels;
use crate::imaging::Frame;

use crate::calibration::flatfield::{flat_field_from_white_frames, Rejection, SnapshotChecker};
use crate::calibration::{planes, CalibrationError};

use super::{channel_name, Ctx, Next};

/// Step 7: the dark frame (optional) and the white snapshots.
#[derive(Default)]
pub(super) struct FlatTask {
    stage: FlatStage,
    dark: Vec<Frame>,
    lights: SegmentLevels,
    checker: Option<SnapshotChecker>,
    accepted: Vec<Frame>,
    pub(super) hint: Option<String>,
}

#[derive(Default, PartialEq)]
enum FlatStage {
    #[default]
    Dark,
    Snapshots,
}

const DARK_FRAMES: usize = 5;

impl FlatTask {
    pub(super) fn start(&mut self, ctx: &mut Ctx) -> Result<Next, CalibrationError> {
        ctx.data.flat_rejections.clear();
        if ctx.options.dark_frame {
            self.lights = ctx.light.get()?;
            ctx.light.all_off()?;
            self.stage = FlatStage::Dark;
            self.hint = Some("dark frame: lights off".into());
            return Ok(ctx.settle());
        }
        self.begin_snapshots(ctx)
    }

    fn begin_snapshots(&mut self, ctx: &mut Ctx) -> Result<Next, CalibrationError> {
        let mut options = ctx.options.flat.clone();
        options.dark = ctx.data.dark.clone();
        self.checker = Some(SnapshotChecker::new(options)?);
        self.stage = FlatStage::Snapshots;
        (ctx.mover)(0);
        self.hint = Some(format!("snapshot 1 of {}", ctx.options.snapshots));
        Ok(ctx.settle())
    }

    pub(super) fn on_frame(
        &mut self,
        ctx: &mut Ctx,
        frame: &Frame,
    ) -> Result<Next, CalibrationError> {
        match self.stage {
            FlatStage::Dark => {
                self.dark.push(frame.clone());
                if self.dark.len() < DARK_FRAMES {
                    return Ok(Next::Frame { settle: 0 });
                }
                ctx.data.dark = Some(median_frame(&self.dark));
                ctx.light.set_all(self.lights)?;
                self.begin_snapshots(ctx)
            }
            FlatStage::Snapshots => {
                let Some(checker) = self.checker.as_mut() else {
                    return self.begin_snapshots(ctx);
                };
                match checker.check(frame)? {
                    Ok(()) => {
                        self.accepted.push(frame.clone());
                        let n = self.accepted.len();
                        if n >= ctx.options.snapshots {
                            return self.finish(ctx);
                        }
                        (ctx.mover)(n);
                        self.hint = Some(format!(
                            "snapshot {} of {}: move the scanner",
                            n + 1,
                            ctx.options.snapshots
                        ));
                        Ok(ctx.settle())
                    }
                    Err(rejection) => {
                        self.hint = Some(match &rejection {
                            Rejection::SamePosition { .. } => {
                                "move the scanner to a new place on the target".to_string()
                            }
                            Rejection::Texture { .. } => {
                                "texture in view: move to a clean part of the target".to_string()
                            }
                            other => other.to_string(),
                        });
                        // Frames of the old place are still in flight after a move: only
                        // rejections of frames that were truly taken count.
                        if !matches!(rejection, Rejection::SamePosition { .. }) {
                            ctx.data
                                .flat_rejections
                                .push(format!("frame {}: {rejection}", frame.sequence));
                        }
                        Ok(Next::Frame { settle: 0 })
                    }
                }
            }
        }
    }

    fn finish(&mut self, ctx: &mut Ctx) -> Result<Next, CalibrationError> {
        let mut options = ctx.options.flat.clone();
        options.dark = ctx.data.dark.clone();
        let (ff, stats) = flat_field_from_white_frames(&self.accepted, &options)?;
        let mut lines = vec![format!(
            "{} snapshots taken, {} used, {} rejected while taking them{}",
            stats.snapshots,
            stats.used,
            ctx.data.flat_rejections.len(),
            if ctx.data.dark.is_some() {
                ", dark frame subtracted"
            } else {
                ""
            }
        )];
        for c in 0..3 {
            lines.push(format!(
                "{}: mean {:.1} DN, illumination non-uniformity {:.1} %, gains {:.3}..{:.3}, noise before smoothing {:.2} %",
                channel_name(c),
                stats.channel_mean[c],
                100.0 * stats.nonuniformity[c],
                stats.gain_min[c],
                stats.gain_max[c],
                100.0 * stats.residual_rms[c]
            ));
        }
        ctx.data.flat = Some((ff, stats));
        self.hint = None;
        Ok(Next::Done(lines))
    }
}

/// Per-pixel median of a few frames of one format.
fn median_frame(frames: &[Frame]) -> Frame {
    let mut out = frames[0].clone();
    let mut v = Vec::with_capacity(frames.len());
    for (i, o) in out.data.iter_mut().enumerate() {
        v.clear();
        v.extend(frames.iter().map(|f| f.data.get(i).copied().unwrap_or(0)));
        v.sort_unstable();
        *o = v[v.len() / 2];
    }
    out
}

/// RMS deviation of 16x16-block means from their mean, per plane, skipping a border: the
/// flatness of a corrected white frame.
pub fn block_flatness(frame: &Frame, border: usize) -> Result<f64, CalibrationError> {
    let p = planes::Planes::from_frame(frame)?;
    let mut worst = 0.0f64;
    let cell = match p.layout {
        planes::Layout::Bayer(_) => 8,
        _ => 16,
    };
    let b = match p.layout {
        planes::Layout::Bayer(_) => border / 2,
        _ => border,
    };
    for plane in &p.planes {
        let (bw, bh, cells) = planes::block_means(plane, p.w, p.h, cell);
        let skip = b.div_ceil(cell);
        let inner: Vec<f64> = (0..bh)
            .filter(|&y| y >= skip && y + skip < bh)
            .flat_map(|y| {
                let cells = &cells;
                (0..bw)
                    .filter(move |&x| x >= skip && x + skip < bw)
                    .map(move |x| cells[y * bw + x])
            })
            .collect();
        if inner.is_empty() {
            continue;
        }
        let m = inner.iter().sum::<f64>() / inner.len() as f64;
        let rms =
            (inner.iter().map(|v| (v / m - 1.0).powi(2)).sum::<f64>() / inner.len() as f64).sqrt();
        worst = worst.max(rms);
    }
    Ok(worst)
}
