//! The guided calibration: a state machine, one step a screen, each step measuring rather than
//! asking (thesis section 5.6, issue 6):
//!
//! 1. [`Step::Reset`]: gamma 1.0, white balance, hue and saturation at mid-range (neutral), gain and
//!    brightness at minimum, every feature manual, as far as the camera (after its quirk profile)
//!    lets them be set;
//! 2. [`Step::Illumination`]: the square light raised a step at a time until the brightest part of
//!    the white target stops following the rest ([`LinearityProbe`]); the last linear level is kept;
//! 3. [`Step::Gain`]: the largest gain whose 99.9th percentile stays at or under the target with no
//!    pixel at 255 (bisection over the raw range);
//! 4. [`Step::WhiteBalance`]: per-channel software gains from the white-target means, coarse (in
//!    1/256 steps, like the thesis' 550/256) where the camera's own control is too weak, then the
//!    camera's white balance tuned by bisection;
//! 5. [`Step::Exposure`]: the bound `T = delta / v` (Eq. 22); a longer shutter is cut to it and the
//!    light and gain searches run again to compensate;
//! 6. [`Step::RecheckWhiteBalance`]: the balance (and saturation) measured again and fixed if off;
//! 7. [`Step::FlatField`]: N white snapshots at different positions, screened and combined
//!    ([`super::flatfield`]), optionally after a dark frame with the lights off;
//! 8. [`Step::Save`]: the calibration profile written ([`super::profile`]).
//!
//! The machine never blocks: [`Workflow::poll`] does at most one frame's work, so the console
//! runs it from its UI tick and the headless command from a loop. After each step the operator
//! (or the headless loop) accepts, redoes, or adjusts by hand ([`Workflow::adjust`]).

use std::path::PathBuf;
use std::time::Duration;

use crate::device::camera::{CameraIdentity, Feature, FeatureMode, VideoMode};
use crate::device::light::{LightController, Segment, SegmentLevels};
use crate::imaging::histogram::RgbHistogram;
use crate::imaging::{FlatField, Frame, PixelFormat};

use super::device::CalibrationCamera;
use super::flatfield::{
    flat_field_from_white_frames, FlatFieldOptions, FlatFieldStats, Rejection, SnapshotChecker,
};
use super::measure::{read_frame, FrameReading, LinearityProbe};
use super::planes;
use super::CalibrationError;

/// The steps, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Step {
    Reset,
    Illumination,
    Gain,
    WhiteBalance,
    Exposure,
    RecheckWhiteBalance,
    FlatField,
    Save,
}

impl Step {
    pub const ALL: [Step; 8] = [
        Step::Reset,
        Step::Illumination,
        Step::Gain,
        Step::WhiteBalance,
        Step::Exposure,
        Step::RecheckWhiteBalance,
        Step::FlatField,
        Step::Save,
    ];

    pub fn number(self) -> usize {
        self as usize + 1
    }

    pub fn title(self) -> &'static str {
        match self {
            Step::Reset => "neutral camera",
            Step::Illumination => "illumination (last linear level)",
            Step::Gain => "gain",
            Step::WhiteBalance => "white balance",
            Step::Exposure => "exposure bound (Eq. 22)",
            Step::RecheckWhiteBalance => "white balance recheck",
            Step::FlatField => "flat field",
            Step::Save => "save profile",
        }
    }

    /// What the operator does meanwhile.
    pub fn instruction(self) -> &'static str {
        match self {
            Step::FlatField => {
                "move the scanner to a new place on the white target after each snapshot"
            }
            Step::Save => "",
            _ => "keep the scanner still on the plain white target",
        }
    }

    fn next(self) -> Option<Step> {
        Step::ALL.get(self as usize + 1).copied()
    }

    /// Whether [`Workflow::adjust`] has something to turn in this step.
    pub fn adjustable(self) -> bool {
        matches!(
            self,
            Step::Illumination | Step::Gain | Step::WhiteBalance | Step::Exposure
        )
    }
}

impl std::fmt::Display for Step {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}. {}", self.number(), self.title())
    }
}

/// Options of a calibration run.
#[derive(Debug, Clone)]
pub struct WorkflowOptions {
    /// White snapshots for the flat field.
    pub snapshots: usize,
    /// The operator's fastest hand movement, mm/s (Eq. 22).
    pub max_speed_mm_s: f64,
    /// Camera pixels per millimetre on the surface.
    pub px_per_mm: f64,
    /// Allowed motion during one exposure, pixels; `None`: 1 for Bayer cameras, 0.5 otherwise.
    pub blur_delta_px: Option<f64>,
    /// Step 3's ceiling for the 99.9th percentile (out of 255).
    pub p999_target: u8,
    /// Step 2 calls a level non-linear when the brightest pixels fall this fraction behind.
    pub linearity_tolerance: f64,
    /// The segments the illumination search raises together.
    pub segments: Vec<Segment>,
    /// Level of every other segment during the search (the thesis removed the ring light).
    pub other_level: u8,
    /// Frames discarded after every device change (frames already in flight).
    pub settle_frames: u32,
    /// White balance is neutral when each channel is within this fraction of green.
    pub wb_tolerance: f64,
    /// Take a dark frame (lights off) before the snapshots.
    pub dark_frame: bool,
    pub flat: FlatFieldOptions,
    /// How long one poll waits for a frame.
    pub frame_timeout: Duration,
    /// Frames one step may take before it gives up.
    pub max_frames_per_step: u32,
    /// Where step 8 writes the profile: a folder or a `.toml` path; `None`: a new folder under
    /// [`super::profile::default_dir`].
    pub output: Option<PathBuf>,
}

impl Default for WorkflowOptions {
    fn default() -> Self {
        WorkflowOptions {
            snapshots: 16,
            max_speed_mm_s: 50.0,
            px_per_mm: 18.0,
            blur_delta_px: None,
            p999_target: 250,
            linearity_tolerance: 0.002,
            segments: Segment::SQUARE.to_vec(),
            other_level: 0,
            settle_frames: 2,
            wb_tolerance: 0.003,
            dark_frame: false,
            flat: FlatFieldOptions::default(),
            frame_timeout: Duration::from_millis(200),
            max_frames_per_step: 2000,
            output: None,
        }
    }
}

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

/// One light level of step 2.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LinearityPoint {
    pub level: u8,
    /// Brightest-to-middle response ratio against the reference level (1 = linear).
    pub compression: f64,
    pub p999_max: u8,
    pub green_mean: f64,
}

/// Everything the steps found, the profile's content.
#[derive(Debug, Clone, Default)]
pub struct CalibrationData {
    pub identity: Option<CameraIdentity>,
    pub camera_profile: String,
    pub mode: Option<VideoMode>,
    /// Step 1: what each feature was set to (or why not).
    pub reset: Vec<String>,
    /// Steps per light channel (levels are `0..steps`).
    pub light_steps: u8,
    /// Step 2's (or step 5's) level of the searched segments.
    pub light_level: Option<u8>,
    pub linearity: Vec<LinearityPoint>,
    /// Raw gain and its absolute value.
    pub gain: Option<(u32, Option<f64>)>,
    /// Software white-balance gains R, G, B (folded into the applied gain map).
    pub wb_software: [f64; 3],
    /// Camera white balance raw values: V/R (red), U/B (blue).
    pub wb_camera: [Option<u32>; 2],
    /// Channel mean / green mean after the balance, R, G, B.
    pub wb_residual: [f64; 3],
    pub exposure: Option<ExposureBound>,
    pub flat: Option<(FlatField, FlatFieldStats)>,
    /// Snapshots turned down while taking the flat field.
    pub flat_rejections: Vec<String>,
    pub dark: Option<Frame>,
    /// Readings of the last measured frame of each step.
    pub readings: Vec<(Step, FrameReading)>,
    pub saved: Option<PathBuf>,
}

/// Where the machine is.
#[derive(Debug, Clone, PartialEq)]
pub enum Phase {
    /// The step is measuring (poll drives it).
    Measuring,
    /// The step's result awaits accept, redo or adjust.
    Review,
    /// The step failed; redo or adjust.
    Failed(String),
    /// Every step accepted.
    Done,
}

/// A finished step's result, as shown and printed.
#[derive(Debug, Clone, PartialEq)]
pub struct StepOutcome {
    pub step: Step,
    pub lines: Vec<String>,
    /// Set by hand rather than searched.
    pub manual: bool,
}

/// What a task wants next.
enum Next {
    Frame { settle: u32 },
    Done(Vec<String>),
}

struct Ctx<'a> {
    cam: &'a mut dyn CalibrationCamera,
    light: &'a mut dyn LightController,
    mover: &'a mut dyn FnMut(usize),
    data: &'a mut CalibrationData,
    options: &'a WorkflowOptions,
}

impl Ctx<'_> {
    fn set_level(&mut self, level: u8) -> Result<(), CalibrationError> {
        let mut l = SegmentLevels::OFF;
        for s in Segment::ALL {
            l[s] = if self.options.segments.contains(&s) {
                level
            } else {
                self.options.other_level
            };
        }
        self.light.set_all(l)?;
        Ok(())
    }

    fn settle(&self) -> Next {
        Next::Frame {
            settle: self.options.settle_frames,
        }
    }

    fn target(&self) -> u8 {
        self.options.p999_target
    }
}

/// The calibration state machine.
pub struct Workflow {
    options: WorkflowOptions,
    step: Step,
    phase: Phase,
    task: Option<Task>,
    waiting: Option<u32>,
    data: CalibrationData,
    outcomes: Vec<StepOutcome>,
    frames_in_step: u32,
    last: Option<FrameReading>,
    /// An adjustment by hand waiting to be made on the next poll.
    pending_manual: Option<i32>,
    /// A hint for the operator while measuring (the flat field's last rejection).
    pub hint: Option<String>,
}

impl Workflow {
    pub fn new(options: WorkflowOptions) -> Self {
        Workflow {
            options,
            step: Step::Reset,
            phase: Phase::Measuring,
            task: None,
            waiting: None,
            data: CalibrationData {
                wb_software: [1.0; 3],
                wb_residual: [1.0; 3],
                ..CalibrationData::default()
            },
            outcomes: Vec::new(),
            frames_in_step: 0,
            last: None,
            pending_manual: None,
            hint: None,
        }
    }

    pub fn options(&self) -> &WorkflowOptions {
        &self.options
    }

    pub fn step(&self) -> Step {
        self.step
    }

    pub fn phase(&self) -> &Phase {
        &self.phase
    }

    pub fn data(&self) -> &CalibrationData {
        &self.data
    }

    /// Results of the steps so far (the latest per step last).
    pub fn outcomes(&self) -> &[StepOutcome] {
        &self.outcomes
    }

    /// The result of the current step, once it has one.
    pub fn current_outcome(&self) -> Option<&StepOutcome> {
        self.outcomes.iter().rev().find(|o| o.step == self.step)
    }

    /// Histogram of the last frame measured.
    pub fn histogram(&self) -> Option<&RgbHistogram> {
        self.last.as_ref().map(|r| &r.histogram)
    }

    pub fn last_reading(&self) -> Option<&FrameReading> {
        self.last.as_ref()
    }

    /// Does at most one frame's work of the current step. `mover(i)` is called when snapshot `i`
    /// of the flat field is wanted somewhere new (the simulated device moves itself there; for a
    /// real one it is a no-op and the operator moves).
    pub fn poll(
        &mut self,
        cam: &mut dyn CalibrationCamera,
        light: &mut dyn LightController,
        mover: &mut dyn FnMut(usize),
    ) -> Result<(), CalibrationError> {
        if self.phase != Phase::Measuring {
            return Ok(());
        }
        let result = self.poll_inner(cam, light, mover);
        if let Err(e) = &result {
            tracing::warn!(step = %self.step, "calibration step failed: {e}");
            self.phase = Phase::Failed(e.to_string());
            self.task = None;
            self.waiting = None;
        }
        result
    }

    fn poll_inner(
        &mut self,
        cam: &mut dyn CalibrationCamera,
        light: &mut dyn LightController,
        mover: &mut dyn FnMut(usize),
    ) -> Result<(), CalibrationError> {
        let mut ctx = Ctx {
            cam,
            light,
            mover,
            data: &mut self.data,
            options: &self.options,
        };
        let next = match self.task.as_mut() {
            None => {
                let mut task = match self.pending_manual.take() {
                    Some(delta) => Task::Manual(ManualTask {
                        step: self.step,
                        delta,
                    }),
                    None => Task::new(self.step),
                };
                self.frames_in_step = 0;
                let next = task.start(&mut ctx)?;
                self.task = Some(task);
                next
            }
            Some(task) => {
                let Some(settle) = self.waiting else {
                    return Ok(());
                };
                let Some(frame) = ctx.cam.frame(ctx.options.frame_timeout)? else {
                    return Ok(());
                };
                self.frames_in_step += 1;
                if self.frames_in_step > ctx.options.max_frames_per_step {
                    return Err(CalibrationError::Step {
                        step: self.step.title(),
                        message: format!(
                            "no result after {} frames",
                            ctx.options.max_frames_per_step
                        ),
                    });
                }
                if settle > 0 {
                    self.waiting = Some(settle - 1);
                    return Ok(());
                }
                let reading = read_frame(&frame)?;
                let next = task.on_frame(&mut ctx, &frame, &reading)?;
                self.hint = task.hint();
                self.last = Some(reading);
                next
            }
        };
        match next {
            Next::Frame { settle } => self.waiting = Some(settle),
            Next::Done(lines) => {
                let manual = matches!(self.task, Some(Task::Manual(_)));
                if let Some(r) = &self.last {
                    self.data.readings.retain(|(s, _)| *s != self.step);
                    self.data.readings.push((self.step, r.clone()));
                }
                for l in &lines {
                    tracing::debug!(step = %self.step, "{l}");
                }
                self.outcomes.push(StepOutcome {
                    step: self.step,
                    lines,
                    manual,
                });
                self.task = None;
                self.waiting = None;
                self.hint = None;
                self.phase = Phase::Review;
            }
        }
        Ok(())
    }

    /// Accepts the step's result and moves on (after step 8: done).
    pub fn accept(&mut self) {
        if self.phase != Phase::Review {
            return;
        }
        match self.step.next() {
            Some(s) => {
                self.step = s;
                self.phase = Phase::Measuring;
            }
            None => self.phase = Phase::Done,
        }
    }

    /// Measures the current step again from scratch.
    pub fn redo(&mut self) {
        if matches!(self.phase, Phase::Review | Phase::Failed(_)) {
            self.task = None;
            self.waiting = None;
            self.phase = Phase::Measuring;
        }
    }

    /// Adjusts the step's quantity by hand by `delta` steps (light level, gain, red white balance,
    /// shutter) and measures the result, which then stands as the step's outcome.
    pub fn adjust(&mut self, delta: i32) {
        if !self.step.adjustable() || !matches!(self.phase, Phase::Review | Phase::Failed(_)) {
            return;
        }
        self.pending_manual = Some(delta);
        self.task = None;
        self.waiting = None;
        self.phase = Phase::Measuring;
    }

    /// Runs every step to the end, accepting each result, printing nothing: for headless runs
    /// and tests. `on_step` sees every outcome as it arrives.
    pub fn run_to_end(
        &mut self,
        cam: &mut dyn CalibrationCamera,
        light: &mut dyn LightController,
        mover: &mut dyn FnMut(usize),
        on_step: &mut dyn FnMut(&StepOutcome),
    ) -> Result<(), CalibrationError> {
        loop {
            match self.phase.clone() {
                Phase::Measuring => self.poll(cam, light, mover)?,
                Phase::Review => {
                    if let Some(o) = self.current_outcome() {
                        on_step(o);
                    }
                    self.accept();
                }
                Phase::Failed(m) => {
                    return Err(CalibrationError::Step {
                        step: self.step.title(),
                        message: m,
                    })
                }
                Phase::Done => return Ok(()),
            }
        }
    }

    /// The flat field the engine should apply: the map times the software white balance.
    pub fn applied_flat_field(&self) -> Option<FlatField> {
        let (ff, _) = self.data.flat.as_ref()?;
        let format = self.data.mode.as_ref()?.format;
        fold_white_balance(ff, format, self.data.wb_software).ok()
    }
}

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

// ---- tasks ---------------------------------------------------------------------------------

enum Task {
    Reset,
    Illumination(IllumTask),
    Gain(GainTask),
    WhiteBalance(WbTask),
    Exposure(ExposureTask),
    Recheck(RecheckTask),
    Flat(FlatTask),
    Save,
    Manual(ManualTask),
}

impl Task {
    fn new(step: Step) -> Task {
        match step {
            Step::Reset => Task::Reset,
            Step::Illumination => Task::Illumination(IllumTask::default()),
            Step::Gain => Task::Gain(GainTask::default()),
            Step::WhiteBalance => Task::WhiteBalance(WbTask::default()),
            Step::Exposure => Task::Exposure(ExposureTask::default()),
            Step::RecheckWhiteBalance => Task::Recheck(RecheckTask::default()),
            Step::FlatField => Task::Flat(FlatTask::default()),
            Step::Save => Task::Save,
        }
    }

    fn start(&mut self, ctx: &mut Ctx) -> Result<Next, CalibrationError> {
        match self {
            Task::Reset => {
                reset_camera(ctx)?;
                Ok(ctx.settle())
            }
            Task::Illumination(t) => t.start(ctx),
            Task::Gain(t) => t.start(ctx),
            Task::WhiteBalance(t) => t.start(ctx),
            Task::Exposure(t) => t.start(ctx),
            Task::Recheck(_) => Ok(ctx.settle()),
            Task::Flat(t) => t.start(ctx),
            Task::Save => save(ctx),
            Task::Manual(t) => t.start(ctx),
        }
    }

    fn on_frame(
        &mut self,
        ctx: &mut Ctx,
        frame: &Frame,
        r: &FrameReading,
    ) -> Result<Next, CalibrationError> {
        match self {
            Task::Reset => {
                let mut lines = ctx.data.reset.clone();
                lines.push(format!("white target: {}", reading_text(r)));
                Ok(Next::Done(lines))
            }
            Task::Illumination(t) => t.on_frame(ctx, frame, r),
            Task::Gain(t) => t.on_frame(ctx, r),
            Task::WhiteBalance(t) => t.on_frame(ctx, r),
            Task::Exposure(t) => t.on_frame(ctx, frame, r),
            Task::Recheck(t) => t.on_frame(ctx, r),
            Task::Flat(t) => t.on_frame(ctx, frame),
            Task::Save => Ok(Next::Done(Vec::new())),
            Task::Manual(t) => t.on_frame(ctx, r),
        }
    }

    fn hint(&self) -> Option<String> {
        match self {
            Task::Flat(t) => t.hint.clone(),
            _ => None,
        }
    }
}

fn reading_text(r: &FrameReading) -> String {
    format!(
        "means R {:.1} G {:.1} B {:.1}, p99.9 R {} G {} B {}, at 255: {}",
        r.mean[0],
        r.mean[1],
        r.mean[2],
        r.p999[0],
        r.p999[1],
        r.p999[2],
        r.saturated.iter().sum::<u64>()
    )
}

/// Step 1: every feature to its neutral value where the camera lets it be set.
fn reset_camera(ctx: &mut Ctx) -> Result<(), CalibrationError> {
    let id = ctx.cam.identity()?;
    ctx.data.identity = Some(id);
    ctx.data.camera_profile = ctx.cam.profile_name();
    ctx.data.mode = Some(ctx.cam.current_mode()?);
    let light_id = ctx.light.identify()?;
    ctx.data.light_steps = light_id.steps;
    let mut lines = Vec::new();
    for feature in [
        Feature::Shutter,
        Feature::Gamma,
        Feature::Gain,
        Feature::WhiteBalanceVR,
        Feature::WhiteBalanceUB,
        Feature::Hue,
        Feature::Saturation,
        Feature::Brightness,
    ] {
        let info = ctx.cam.feature_info(feature)?;
        if !info.present {
            lines.push(format!("{feature}: absent"));
            continue;
        }
        if !info.modes.manual {
            lines.push(format!(
                "{feature}: not settable (claimed or quirk profile), left as is"
            ));
            continue;
        }
        if ctx.cam.get_mode(feature).ok() != Some(FeatureMode::Manual) {
            if let Err(e) = ctx.cam.set_manual(feature) {
                lines.push(format!("{feature}: cannot switch to manual: {e}"));
            }
        }
        let mid = info.raw_min + (info.raw_max - info.raw_min).div_ceil(2);
        let result = match feature {
            // The shutter is step 5's business; it only has to be manual here.
            Feature::Shutter => {
                lines.push(format!("{feature}: manual"));
                continue;
            }
            Feature::Gamma => match info.absolute {
                Some(a) if (a.min..=a.max).contains(&1.0) => ctx
                    .cam
                    .set_absolute(feature, 1.0)
                    .map(|_| "1.0".to_string()),
                _ => {
                    lines.push(format!(
                        "{feature}: no absolute scale to find 1.0 on, left at raw {} (step 2 checks linearity)",
                        ctx.cam.get_raw(feature).map(|v| v.to_string()).unwrap_or("?".into())
                    ));
                    continue;
                }
            },
            Feature::Gain | Feature::Brightness => ctx
                .cam
                .set_raw(feature, info.raw_min)
                .map(|_| format!("minimum (raw {})", info.raw_min)),
            _ => ctx
                .cam
                .set_raw(feature, mid)
                .map(|_| format!("neutral (raw {mid}, mid-range)")),
        };
        match result {
            Ok(text) => lines.push(format!("{feature}: {text}")),
            Err(e) => lines.push(format!("{feature}: {e}")),
        }
    }
    ctx.data.reset = lines;
    ctx.data.wb_software = [1.0; 3];
    ctx.data.wb_camera = [
        ctx.cam.get_raw(Feature::WhiteBalanceVR).ok(),
        ctx.cam.get_raw(Feature::WhiteBalanceUB).ok(),
    ];
    Ok(())
}

/// Step 2 (and again in step 5): raise the light until the response bends.
#[derive(Default)]
struct IllumTask {
    level: u8,
    max: u8,
    probe: Option<LinearityProbe>,
    reference_level: u8,
    suspect: Option<u8>,
    chosen: Option<u8>,
    points: Vec<LinearityPoint>,
}

impl IllumTask {
    fn start(&mut self, ctx: &mut Ctx) -> Result<Next, CalibrationError> {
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

    fn on_frame(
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

/// Step 3 (and in steps 5 and 6): the largest gain that keeps the 99.9th percentile under the
/// target with nothing at 255.
#[derive(Default)]
struct GainTask {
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
    fn start(&mut self, ctx: &mut Ctx) -> Result<Next, CalibrationError> {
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

    fn on_frame(&mut self, ctx: &mut Ctx, r: &FrameReading) -> Result<Next, CalibrationError> {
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

/// Step 4 (and in step 6): software coarse gains and the camera's white balance.
#[derive(Default)]
struct WbTask {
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

const WB_FEATURES: [Feature; 2] = [Feature::WhiteBalanceVR, Feature::WhiteBalanceUB];
const WB_CHANNEL: [usize; 2] = [0, 2];

impl WbTask {
    fn start(&mut self, ctx: &mut Ctx) -> Result<Next, CalibrationError> {
        self.stage = WbStage::Neutral;
        self.channel = 0;
        Ok(ctx.settle())
    }

    fn balance_error(ctx: &Ctx, r: &FrameReading, c: usize) -> f64 {
        r.mean[c] * ctx.data.wb_software[c] / r.mean[1].max(1e-9) - 1.0
    }

    fn on_frame(&mut self, ctx: &mut Ctx, r: &FrameReading) -> Result<Next, CalibrationError> {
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
    fn begin_channel(&mut self, ctx: &mut Ctx) -> Result<Next, CalibrationError> {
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

fn channel_name(c: usize) -> &'static str {
    ["R", "G", "B"][c.min(2)]
}

/// Step 5: cut the shutter to the Eq. 22 bound and make up for it with light and gain.
#[derive(Default)]
struct ExposureTask {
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
    fn start(&mut self, ctx: &mut Ctx) -> Result<Next, CalibrationError> {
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

    fn on_frame(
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

/// Step 6: after exposure, gain and light changed, check saturation and balance again.
#[derive(Default)]
struct RecheckTask {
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
    fn on_frame(&mut self, ctx: &mut Ctx, r: &FrameReading) -> Result<Next, CalibrationError> {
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
            let mut t = WbTask {
                neutral: r.mean,
                ..WbTask::default()
            };
            let next = t.begin_channel(ctx)?;
            self.stage = RecheckStage::Balance(t);
            return Ok(next);
        }
        self.stage = RecheckStage::Final;
        self.on_frame(ctx, r)
    }
}

/// Step 7: the dark frame (optional) and the white snapshots.
#[derive(Default)]
struct FlatTask {
    stage: FlatStage,
    dark: Vec<Frame>,
    lights: SegmentLevels,
    checker: Option<SnapshotChecker>,
    accepted: Vec<Frame>,
    hint: Option<String>,
}

#[derive(Default, PartialEq)]
enum FlatStage {
    #[default]
    Dark,
    Snapshots,
}

const DARK_FRAMES: usize = 5;

impl FlatTask {
    fn start(&mut self, ctx: &mut Ctx) -> Result<Next, CalibrationError> {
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

    fn on_frame(&mut self, ctx: &mut Ctx, frame: &Frame) -> Result<Next, CalibrationError> {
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

/// Step 8.
fn save(ctx: &mut Ctx) -> Result<Next, CalibrationError> {
    let profile =
        super::profile::CalibrationProfile::from_calibration(ctx.data, ctx.cam, ctx.light)?;
    let path = match &ctx.options.output {
        Some(p) => profile.save(p)?,
        None => profile.save_new(&super::profile::default_dir()?)?,
    };
    ctx.data.saved = Some(path.clone());
    Ok(Next::Done(vec![
        format!("profile written to {}", path.display()),
        format!(
            "gain map {}x{}, software white balance R {:.4} B {:.4}",
            profile.flat.flat_field.width(),
            profile.flat.flat_field.height(),
            ctx.data.wb_software[0],
            ctx.data.wb_software[2]
        ),
    ]))
}

/// Adjust by hand: turn the step's quantity and measure.
struct ManualTask {
    step: Step,
    delta: i32,
}

fn nudge(raw: u32, delta: i32, step: u32, min: u32, max: u32) -> u32 {
    let v = raw as i64 + delta as i64 * step.max(1) as i64;
    v.clamp(min as i64, max as i64) as u32
}

impl ManualTask {
    fn start(&mut self, ctx: &mut Ctx) -> Result<Next, CalibrationError> {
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

    fn on_frame(&mut self, ctx: &mut Ctx, r: &FrameReading) -> Result<Next, CalibrationError> {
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
