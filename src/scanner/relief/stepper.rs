//! A relief capture frame by frame: whoever owns the stream feeds each frame in and switches the
//! lights when told. One state machine for the blocking captures of the CLI and scripts
//! ([`super::capture_at_rest`], [`super::calibrate_lights`]) and for the console, whose frames
//! come from the engine's tap and whose light switches are device jobs.
//!
//! The contract: [`SetCapture::begin`] gives the levels to set first; every frame pushed must
//! have been taken after the last levels asked for were in force (the caller discards the frames
//! in flight across a switch: the console by sequence number, the blocking drivers by taking the
//! next frame of the camera after the controller acknowledged). [`SetCapture::push`] then says
//! what it wants next. On top of that the machine discards `settle_frames` after every switch: a
//! frame whose exposure straddles the switch (a driver's buffered frame) sees both lights.

use crate::device::light::{Segment, SegmentLevels};
use crate::imaging::{Demosaicer, Frame};
use crate::relief::{phase_correlate, FlatField, StillDetector};

use super::{
    frame_luma, luma_demosaicer, CaptureOptions, LightCalibration, ReliefCaptureError, ReliefSet,
    SetLight, WHITE_ALBEDO,
};

/// What the machine wants after a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Want {
    /// The next frame (under the levels in force).
    Frame,
    /// Set these levels, then go on with frames taken under them.
    Lights(SegmentLevels),
    /// Finished: take the result ([`SetCapture::into_set`] or [`SetCapture::into_white`]).
    Done,
}

/// Where a capture is, for a progress line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    /// Waiting for the scanner to move away from the last set's place.
    WaitingForMove,
    /// Waiting for the scanner to rest (frames waited so far).
    WaitingForRest {
        waited: u32,
    },
    /// Taking light `index` of `of` (its frame `frame` of `frames`).
    Light {
        segment: Segment,
        index: usize,
        of: usize,
        frame: usize,
        frames: usize,
    },
    /// The last reference frame, checking that nothing moved.
    Checking,
    Done,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stage {
    /// Frames discarded after a switch, then `then`.
    Settle {
        left: u32,
        then: After,
    },
    /// The first reference frame of the wait.
    First,
    Wait,
    Light {
        index: usize,
    },
    Last,
    Done,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum After {
    First,
    Light(usize),
    Last,
}

/// What kind of capture.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    /// Stop and go: wait for rest under the reference light, one frame per light, check.
    AtRest { require_move: bool },
    /// The white target: `frames` frames per light averaged, no wait, no reference frames.
    White { frames: usize },
}

/// One capture in progress.
pub struct SetCapture {
    options: CaptureOptions,
    kind: Kind,
    /// The light of the wait and of the reference frames.
    reference: SegmentLevels,
    lights: Vec<Segment>,
    stage: Stage,
    dm: Demosaicer,
    size: Option<(usize, usize)>,
    prev: Option<Vec<f32>>,
    still: StillDetector,
    moved_away: bool,
    waited: u32,
    used: u32,
    in_set: u32,
    images: Vec<(SetLight, Vec<f32>)>,
    /// Frames of the current light (white capture).
    taken: Vec<Vec<f32>>,
    whites: Vec<(Segment, Vec<Vec<f32>>)>,
}

/// A frame-to-frame motion counts as "moved away" above this many pixels (or with no peak at all:
/// the view changed too much to correlate).
const MOVED_AWAY_PX: f64 = 3.0;

impl SetCapture {
    fn with(options: &CaptureOptions, kind: Kind, reference: SegmentLevels) -> SetCapture {
        SetCapture {
            options: options.clone(),
            kind,
            reference,
            lights: options.lights(),
            stage: Stage::Done,
            dm: luma_demosaicer(),
            size: None,
            prev: None,
            still: StillDetector::new(options.still_px, options.still_frames),
            moved_away: !matches!(kind, Kind::AtRest { require_move: true }),
            waited: 0,
            used: 0,
            in_set: 0,
            images: Vec::new(),
            taken: Vec::new(),
            whites: Vec::new(),
        }
    }

    /// Stop and go at the next rest, the wait and the reference frames under `reference` (the
    /// operator's lights in the console, `options.all_on_level` on every segment otherwise). With
    /// `require_move`, a rest counts only after the scanner has moved (the next place of a series:
    /// the place of the last set is not taken twice).
    pub fn at_rest(
        options: &CaptureOptions,
        reference: SegmentLevels,
        require_move: bool,
    ) -> SetCapture {
        Self::with(options, Kind::AtRest { require_move }, reference)
    }

    /// The white target under each light, `frames` frames each (the lights' flat fields).
    pub fn white(options: &CaptureOptions, frames: usize) -> SetCapture {
        let reference = options.levels(SetLight::AllOn);
        Self::with(
            options,
            Kind::White {
                frames: frames.max(1),
            },
            reference,
        )
    }

    /// Starts: the levels to set before the first frame.
    pub fn begin(&mut self) -> SegmentLevels {
        match self.kind {
            Kind::AtRest { .. } => {
                self.stage = self.settle(After::First);
                self.reference
            }
            Kind::White { .. } => self.switch_to(0),
        }
    }

    fn settle(&self, then: After) -> Stage {
        Stage::Settle {
            left: self.options.settle_frames,
            then,
        }
    }

    /// Light `index` of the set next (or the last reference frame when there is none left).
    fn switch_to(&mut self, index: usize) -> SegmentLevels {
        match self.lights.get(index) {
            Some(&seg) => {
                self.stage = self.settle(After::Light(index));
                self.options.levels(SetLight::Segment(seg))
            }
            None => {
                self.stage = self.settle(After::Last);
                self.reference
            }
        }
    }

    fn after(then: After) -> Stage {
        match then {
            After::First => Stage::First,
            After::Light(i) => Stage::Light { index: i },
            After::Last => Stage::Last,
        }
    }

    /// Where the capture is.
    pub fn progress(&self) -> Progress {
        let light = |index: usize, frame: usize| {
            let frames = match self.kind {
                Kind::White { frames } => frames,
                Kind::AtRest { .. } => 1,
            };
            Progress::Light {
                segment: self.lights[index.min(self.lights.len().saturating_sub(1))],
                index,
                of: self.lights.len(),
                frame,
                frames,
            }
        };
        match self.stage {
            Stage::Settle {
                then: After::Light(i),
                ..
            }
            | Stage::Light { index: i } => light(i, self.taken.len()),
            Stage::Settle {
                then: After::Last, ..
            }
            | Stage::Last => Progress::Checking,
            Stage::Done => Progress::Done,
            _ if !self.moved_away => Progress::WaitingForMove,
            _ => Progress::WaitingForRest {
                waited: self.waited,
            },
        }
    }

    /// Frames the camera delivered to this capture so far.
    pub fn frames_used(&self) -> u32 {
        self.used + self.in_set
    }

    /// One frame, taken under the levels last asked for.
    pub fn push(&mut self, frame: &Frame) -> Result<Want, ReliefCaptureError> {
        if self.stage == Stage::Done {
            return Ok(Want::Done);
        }
        let in_set = !matches!(
            self.stage,
            Stage::First
                | Stage::Wait
                | Stage::Settle {
                    then: After::First,
                    ..
                }
        );
        if in_set {
            self.in_set += 1;
        } else {
            self.used += 1;
        }
        if let Stage::Settle { left, then } = self.stage {
            if left > 0 {
                self.stage = Stage::Settle {
                    left: left - 1,
                    then,
                };
                return Ok(Want::Frame);
            }
            self.stage = Self::after(then);
        }
        let img = frame_luma(frame, &mut self.dm)?;
        let (w, h) = (frame.width as usize, frame.height as usize);
        match self.size {
            None => self.size = Some((w, h)),
            Some(s) if s != (w, h) => {
                return Err(ReliefCaptureError::Strobe {
                    message: format!(
                        "the frame size changed during the capture ({}x{} to {w}x{h})",
                        s.0, s.1
                    ),
                })
            }
            Some(_) => {}
        }
        match self.stage {
            Stage::First => {
                self.prev = Some(img);
                self.stage = Stage::Wait;
                Ok(Want::Frame)
            }
            Stage::Wait => self.wait(img, w, h),
            Stage::Light { index } => Ok(self.light_frame(index, img)),
            Stage::Last => {
                let reference = self
                    .images
                    .first()
                    .map(|(_, v)| v.as_slice())
                    .unwrap_or(&img);
                let s = phase_correlate(reference, &img, w, h)?;
                let moved_px = (s.dx * s.dx + s.dy * s.dy).sqrt();
                if moved_px > self.options.still_px.max(0.5) {
                    self.stage = Stage::Done;
                    return Err(ReliefCaptureError::Moved { moved_px });
                }
                self.stage = Stage::Done;
                tracing::info!(
                    frames = self.frames_used(),
                    set = self.in_set,
                    "relief set taken"
                );
                Ok(Want::Done)
            }
            Stage::Settle { .. } | Stage::Done => Ok(Want::Frame),
        }
    }

    fn wait(&mut self, img: Vec<f32>, w: usize, h: usize) -> Result<Want, ReliefCaptureError> {
        if self.moved_away && self.waited >= self.options.max_wait_frames {
            self.stage = Stage::Done;
            return Err(ReliefCaptureError::NotStill {
                frames: self.options.still_frames,
                waited: self.waited,
            });
        }
        let prev = self.prev.take().unwrap_or_else(|| img.clone());
        let s = phase_correlate(&prev, &img, w, h)?;
        // A weak peak is no measurement (a blank sheet, a lifted scanner): counts as moving.
        let motion = (s.peak > 0.05).then_some((s.dx, s.dy, 0.0));
        if !self.moved_away {
            if motion.is_none_or(|(dx, dy, _)| dx.hypot(dy) > MOVED_AWAY_PX) {
                self.moved_away = true;
            }
            self.prev = Some(img);
            return Ok(Want::Frame);
        }
        self.waited += 1;
        let half_diag = 0.5 * ((w * w + h * h) as f64).sqrt();
        self.still.push(motion, half_diag);
        if !self.still.is_still() {
            self.prev = Some(img);
            return Ok(Want::Frame);
        }
        self.images.push((SetLight::AllOn, img));
        Ok(Want::Lights(self.switch_to(0)))
    }

    fn light_frame(&mut self, index: usize, img: Vec<f32>) -> Want {
        let seg = self.lights[index];
        match self.kind {
            Kind::AtRest { .. } => self.images.push((SetLight::Segment(seg), img)),
            Kind::White { frames } => {
                self.taken.push(img);
                if self.taken.len() < frames {
                    return Want::Frame;
                }
                self.whites.push((seg, std::mem::take(&mut self.taken)));
                if index + 1 == self.lights.len() {
                    self.stage = Stage::Done;
                    return Want::Lights(self.reference);
                }
            }
        }
        Want::Lights(self.switch_to(index + 1))
    }

    /// The set of a finished stop-and-go capture.
    pub fn into_set(self) -> Result<ReliefSet, ReliefCaptureError> {
        let (width, height) = self.size.unwrap_or((0, 0));
        if self.stage != Stage::Done || !matches!(self.kind, Kind::AtRest { .. }) {
            return Err(ReliefCaptureError::Strobe {
                message: "the relief set is not complete".into(),
            });
        }
        Ok(ReliefSet {
            width,
            height,
            images: self.images,
            frames_used: self.used + self.in_set,
            frames_in_set: self.in_set,
        })
    }

    /// The lights' flat fields of a finished white capture, and the lights' positions: `nominal`
    /// (per segment index) or fitted to the fields ([`crate::relief::fit_light_sources`]).
    pub fn into_white(
        self,
        nominal: Option<[[f64; 3]; 5]>,
    ) -> Result<Vec<LightCalibration>, ReliefCaptureError> {
        let (w, h) = self.size.unwrap_or((0, 0));
        if self.stage != Stage::Done || !matches!(self.kind, Kind::White { .. }) {
            return Err(ReliefCaptureError::Strobe {
                message: "the white frames are not complete".into(),
            });
        }
        let mut flats = Vec::new();
        for (seg, imgs) in &self.whites {
            let refs: Vec<&[f32]> = imgs.iter().map(|v| v.as_slice()).collect();
            let mut flat = FlatField::from_frames(&refs, w, h)?;
            // Relative to the white target's albedo, so that albedo maps read true reflectance.
            for v in &mut flat.white {
                *v /= WHITE_ALBEDO;
            }
            flats.push((*seg, flat));
        }
        let sources: Vec<[f64; 3]> = match nominal {
            Some(n) => flats.iter().map(|(s, _)| n[s.index()]).collect(),
            None => {
                let drawing = crate::relief::drawn_lights(w as u32, h as u32);
                let whites: Vec<&[f32]> = flats.iter().map(|(_, f)| f.white.as_slice()).collect();
                let drawn: Vec<_> = flats.iter().map(|(s, _)| drawing[s.index()]).collect();
                let square: Vec<bool> = flats.iter().map(|(s, _)| *s != Segment::Ring).collect();
                crate::relief::fit_light_sources(&whites, &drawn, &square, w, h)?
            }
        };
        Ok(flats
            .into_iter()
            .zip(sources)
            .map(|((segment, flat), source)| LightCalibration {
                segment,
                flat,
                source,
            })
            .collect())
    }
}

/// Drives `capture` to its end on a streaming camera and a controller (the blocking form).
pub fn drive(
    capture: &mut SetCapture,
    camera: &mut dyn crate::device::camera::Camera,
    light: &mut dyn crate::device::light::LightController,
    timeout: std::time::Duration,
) -> Result<(), ReliefCaptureError> {
    light.set_all(capture.begin())?;
    loop {
        let frame = camera.next_frame(timeout)?;
        match capture.push(&frame)? {
            Want::Frame => {}
            Want::Lights(l) => light.set_all(l)?,
            Want::Done => return Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imaging::PixelFormat;

    const W: u32 = 64;
    const H: u32 = 64;

    /// A seeded texture seen with its origin at `(ox, oy)` (whole pixels).
    fn frame(ox: i64, oy: i64, sequence: u64) -> Frame {
        let texel = |x: i64, y: i64| -> u8 {
            let mut v = (x.wrapping_mul(73_856_093) ^ y.wrapping_mul(19_349_663)) as u64;
            v ^= v >> 13;
            v = v.wrapping_mul(0x5bd1_e995);
            40 + (v >> 40) as u8 % 160
        };
        let mut data = Vec::with_capacity((W * H) as usize);
        for y in 0..H as i64 {
            for x in 0..W as i64 {
                data.push(texel(x + ox, y + oy));
            }
        }
        let mut f = Frame::new(PixelFormat::Gray8, W, H, data).unwrap();
        f.sequence = sequence;
        f
    }

    /// Feeds frames at the offsets `at(k)` until the machine is done or `max` frames; the
    /// light requests in order, and the outcome.
    fn run(
        c: &mut SetCapture,
        at: impl Fn(u64) -> (i64, i64),
        max: u64,
    ) -> (Vec<SegmentLevels>, Result<bool, ReliefCaptureError>) {
        let mut asked = vec![c.begin()];
        for k in 0..max {
            let (x, y) = at(k);
            match c.push(&frame(x, y, k)) {
                Ok(Want::Frame) => {}
                Ok(Want::Lights(l)) => asked.push(l),
                Ok(Want::Done) => return (asked, Ok(true)),
                Err(e) => return (asked, Err(e)),
            }
        }
        (asked, Ok(false))
    }

    fn options() -> CaptureOptions {
        CaptureOptions {
            max_wait_frames: 40,
            ..CaptureOptions::default()
        }
    }

    #[test]
    fn a_set_at_rest_asks_for_each_light_alone_then_the_reference() {
        let o = options();
        let reference = SegmentLevels::new(6, 6, 6, 6, 0);
        let mut c = SetCapture::at_rest(&o, reference, false);
        let (asked, done) = run(&mut c, |_| (0, 0), 100);
        assert!(done.unwrap());
        let mut want = vec![reference];
        want.extend(Segment::SQUARE.map(|s| SegmentLevels::only(s, o.level)));
        want.push(reference);
        assert_eq!(asked, want);
        let set = c.into_set().unwrap();
        assert_eq!(set.images.len(), 5);
        assert_eq!(set.images[0].0, SetLight::AllOn);
        // 4 lights x (1 settling + 1 frame) + the closing frame and its settling.
        assert_eq!(set.frames_in_set, 10);
        // Settling, the first frame and `still_frames` still motions before the set.
        assert_eq!(set.frames_used, 10 + 1 + 1 + o.still_frames);
    }

    #[test]
    fn after_a_set_only_a_move_then_a_rest_starts_the_next() {
        let o = options();
        let mut c = SetCapture::at_rest(&o, SegmentLevels::new(4, 4, 4, 4, 0), true);
        // At rest where the last set was: it waits for the move, however long (no timeout).
        let (asked, done) = run(&mut c, |_| (0, 0), 200);
        assert!(!done.unwrap());
        assert_eq!(asked.len(), 1);
        assert_eq!(c.progress(), Progress::WaitingForMove);
        // Moved by 8 px a frame for 5 frames, then at rest: the set.
        let mut c = SetCapture::at_rest(&o, SegmentLevels::new(4, 4, 4, 4, 0), true);
        let (asked, done) = run(&mut c, |k| (8 * k.min(5) as i64, 0), 100);
        assert!(done.unwrap());
        assert_eq!(asked.len(), 6);
    }

    #[test]
    fn a_move_during_the_set_or_no_rest_is_an_error() {
        let o = options();
        let mut c = SetCapture::at_rest(&o, SegmentLevels::new(4, 4, 4, 4, 0), false);
        // Still until the set's frames begin (frame 6), then the scanner creeps 1 px a frame.
        let (_, done) = run(&mut c, |k| ((k.saturating_sub(6)) as i64, 0), 100);
        assert!(
            matches!(done, Err(ReliefCaptureError::Moved { moved_px }) if moved_px > 5.0),
            "{done:?}"
        );
        // Never at rest: gives up after `max_wait_frames`.
        let mut c = SetCapture::at_rest(&o, SegmentLevels::new(4, 4, 4, 4, 0), false);
        let (_, done) = run(&mut c, |k| (3 * k as i64, 0), 100);
        assert!(
            matches!(done, Err(ReliefCaptureError::NotStill { waited: 40, .. })),
            "{done:?}"
        );
    }

    #[test]
    fn the_white_capture_takes_its_frames_per_light_and_refuses_a_size_change() {
        let o = CaptureOptions {
            ring: true,
            ..options()
        };
        let mut c = SetCapture::white(&o, 3);
        let (asked, done) = run(&mut c, |_| (0, 0), 100);
        assert!(done.unwrap());
        // Each of the five lights alone, then the all-on light back.
        assert_eq!(asked.len(), 6);
        assert_eq!(asked[4], SegmentLevels::only(Segment::Ring, o.level));
        assert_eq!(c.frames_used(), 5 * (1 + 3));
        let cal = c.into_white(Some([[0.0, 0.0, 100.0]; 5])).unwrap();
        assert_eq!(cal.len(), 5);
        assert_eq!(cal[4].segment, Segment::Ring);
        let mut c = SetCapture::white(&o, 3);
        c.begin();
        c.push(&frame(0, 0, 0)).unwrap();
        c.push(&frame(0, 0, 1)).unwrap();
        let small = Frame::new(PixelFormat::Gray8, 32, 32, vec![9; 1024]).unwrap();
        assert!(c.push(&small).is_err());
    }
}
