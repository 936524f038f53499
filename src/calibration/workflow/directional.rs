//! Step 8, directional light (issue 17): on the white target, each light of the set (north,
//! east, south, west, optionally the ring) switched on alone, a few frames of it averaged into
//! its flat field ([`crate::relief::FlatField`], luma, relative to the target's reflectance), and
//! its position fitted from the fields ([`crate::relief::fit_light_sources`], the LEDs' lines as
//! drawn). Relief captures divide each light's frames by its field and take its direction from
//! the fitted position, so that the white frames need not be taken again at every capture.
//!
//! The step is skippable ([`super::Workflow::skip`]): a profile without it still calibrates the
//! mosaicking, and relief captures then take their own white frames.

use crate::device::light::{Segment, SegmentLevels};
use crate::imaging::luma::{frame_luma, luma_demosaicer};
use crate::imaging::{Demosaicer, Frame};
use crate::relief::{drawn_lights, fit_light_sources, FlatField};

use crate::calibration::CalibrationError;

use super::{Ctx, Next};

/// One light's calibration: its flat field and its fitted position.
#[derive(Debug, Clone, PartialEq)]
pub struct DirectionalLight {
    pub segment: Segment,
    /// The level it was lit at (0..steps), alone.
    pub level: u8,
    /// The white target under this light alone, luma DN divided by the target's reflectance.
    pub flat: FlatField,
    /// Equivalent point source (its LEDs' centroid) in frame pixels, z towards the camera.
    pub source: [f64; 3],
}

impl DirectionalLight {
    /// Unit direction from frame pixel `(x, y)` of the sheet to the light.
    pub fn direction_at(&self, x: f64, y: f64) -> [f64; 3] {
        let v = [self.source[0] - x, self.source[1] - y, self.source[2]];
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-12);
        [v[0] / n, v[1] / n, v[2] / n]
    }
}

/// Step 8's measuring.
#[derive(Default)]
pub(super) struct DirectionalTask {
    lights: Vec<Segment>,
    /// Index into `lights` of the one lit now.
    current: usize,
    level: u8,
    frames: Vec<Vec<f32>>,
    flats: Vec<(Segment, FlatField)>,
    restore: SegmentLevels,
    demosaicer: Option<Demosaicer>,
    pub(super) hint: Option<String>,
}

impl DirectionalTask {
    pub(super) fn start(&mut self, ctx: &mut Ctx) -> Result<Next, CalibrationError> {
        ctx.data.directional.clear();
        if !ctx.options.directional {
            return Ok(Next::Done(vec![
                "skipped: directional light not calibrated (relief captures take their own white frames)"
                    .into(),
            ]));
        }
        self.lights = Segment::SQUARE.to_vec();
        if ctx.options.directional_ring {
            self.lights.push(Segment::Ring);
        }
        // A light alone at the level the square was searched at: a quarter of the square's
        // light, so nothing saturates at the gain and shutter found for all four.
        let top = ctx.data.light_steps.saturating_sub(1).max(1);
        self.level = ctx
            .options
            .directional_level
            .or(ctx.data.light_level)
            .unwrap_or(top)
            .min(top);
        self.restore = ctx.light.get()?;
        self.current = 0;
        self.frames.clear();
        self.flats.clear();
        self.demosaicer = Some(luma_demosaicer());
        self.light_up(ctx)
    }

    /// A skip part way: the lights as they were before the step.
    pub(super) fn abort(&mut self, ctx: &mut Ctx) -> Result<(), CalibrationError> {
        if !self.lights.is_empty() && self.current < self.lights.len() {
            ctx.light.set_all(self.restore)?;
        }
        Ok(())
    }

    fn light_up(&mut self, ctx: &mut Ctx) -> Result<Next, CalibrationError> {
        let seg = self.lights[self.current];
        ctx.light.set_all(SegmentLevels::only(seg, self.level))?;
        self.hint = Some(self.progress(ctx));
        Ok(ctx.settle())
    }

    fn progress(&self, ctx: &Ctx) -> String {
        format!(
            "light {} of {} ({}) alone: frame {} of {}",
            self.current + 1,
            self.lights.len(),
            self.lights[self.current].name(),
            self.frames.len() + 1,
            ctx.options.directional_frames.max(1)
        )
    }

    pub(super) fn on_frame(
        &mut self,
        ctx: &mut Ctx,
        frame: &Frame,
    ) -> Result<Next, CalibrationError> {
        let dm = self.demosaicer.get_or_insert_with(luma_demosaicer);
        self.frames
            .push(frame_luma(frame, dm).map_err(CalibrationError::Imaging)?);
        if self.frames.len() < ctx.options.directional_frames.max(1) {
            self.hint = Some(self.progress(ctx));
            return Ok(Next::Frame { settle: 0 });
        }
        let refs: Vec<&[f32]> = self.frames.iter().map(|f| f.as_slice()).collect();
        let mut flat = FlatField::from_frames(&refs, frame.width as usize, frame.height as usize)
            .map_err(relief_error)?;
        // Relative to the target's reflectance, so that albedo maps read true reflectance.
        let r = ctx.options.white_reflectance.clamp(0.05, 1.0) as f32;
        for v in &mut flat.white {
            *v /= r;
        }
        self.flats.push((self.lights[self.current], flat));
        self.frames.clear();
        self.current += 1;
        if self.current < self.lights.len() {
            return self.light_up(ctx);
        }
        ctx.light.set_all(self.restore)?;
        self.finish(ctx, frame.width, frame.height)
    }

    fn finish(&mut self, ctx: &mut Ctx, width: u32, height: u32) -> Result<Next, CalibrationError> {
        self.hint = Some("fitting the lights' positions".into());
        let (w, h) = (width as usize, height as usize);
        // Lights that light the target alike (a camera whose head has no sides, or a
        // simulator without them) have no direction to fit: nothing is stored, and captures
        // take their own white frames.
        let contrast = self
            .flats
            .iter()
            .map(|(s, f)| side_contrast(*s, f))
            .fold(0.0f64, f64::max);
        if contrast < MIN_SIDE_CONTRAST {
            self.flats.clear();
            self.hint = None;
            return Ok(Next::Done(vec![format!(
                "the lights alone light the target alike (strongest side contrast {:.1} %): no directional calibration stored",
                100.0 * contrast
            )]));
        }
        let drawing = drawn_lights(width, height);
        let whites: Vec<&[f32]> = self.flats.iter().map(|(_, f)| f.white.as_slice()).collect();
        let drawn: Vec<_> = self.flats.iter().map(|(s, _)| drawing[s.index()]).collect();
        let square: Vec<bool> = self
            .flats
            .iter()
            .map(|(s, _)| *s != Segment::Ring)
            .collect();
        let sources = fit_light_sources(&whites, &drawn, &square, w, h).map_err(relief_error)?;
        let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
        let mut lines = vec![format!(
            "{} lights alone at level {}, {} white frames each",
            self.flats.len(),
            self.level,
            ctx.options.directional_frames.max(1)
        )];
        for ((segment, flat), source) in std::mem::take(&mut self.flats).into_iter().zip(sources) {
            let light = DirectionalLight {
                segment,
                level: self.level,
                flat,
                source,
            };
            let d = light.direction_at(cx, cy);
            let n = light.flat.white.len().max(1) as f64;
            let mean = light.flat.white.iter().map(|&v| v as f64).sum::<f64>() / n;
            lines.push(format!(
                "{}: source at ({:.0}, {:.0}, {:.0}) px, at the centre azimuth {:.1} deg, elevation {:.1} deg; white mean {:.1} DN",
                segment.name(),
                source[0],
                source[1],
                source[2],
                d[1].atan2(d[0]).to_degrees(),
                d[2].asin().to_degrees(),
                mean
            ));
            ctx.data.directional.push(light);
        }
        self.hint = None;
        Ok(Next::Done(lines))
    }
}

/// A side light's field is brighter on its side: below this (the far half over the near half,
/// less one) the lights are not told apart. The simulated FO323C's are over 20 %.
const MIN_SIDE_CONTRAST: f64 = 0.05;

/// How much brighter `segment`'s field is in the half of the frame towards it than in the other
/// half, less one (0 for the ring, which has no side).
fn side_contrast(segment: Segment, f: &FlatField) -> f64 {
    let (w, h) = (f.width, f.height);
    let mut near = (0.0f64, 0usize);
    let mut far = (0.0f64, 0usize);
    for y in 0..h {
        for x in 0..w {
            let toward = match segment {
                Segment::North => Some(y < h / 2),
                Segment::South => Some(y >= h - h / 2),
                Segment::East => Some(x >= w - w / 2),
                Segment::West => Some(x < w / 2),
                Segment::Ring => None,
            };
            let v = f.white[y * w + x] as f64;
            match toward {
                Some(true) => near = (near.0 + v, near.1 + 1),
                Some(false) => far = (far.0 + v, far.1 + 1),
                None => return 0.0,
            }
        }
    }
    if near.1 == 0 || far.1 == 0 || far.0 <= 0.0 {
        return 0.0;
    }
    (near.0 / near.1 as f64) / (far.0 / far.1 as f64) - 1.0
}

fn relief_error(e: crate::relief::ReliefError) -> CalibrationError {
    CalibrationError::Step {
        step: super::Step::Directional.title(),
        message: e.to_string(),
    }
}
