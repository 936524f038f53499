//! The guided calibration: a state machine, one step a screen, each step measuring rather than
//! asking (thesis section 5.6, issue 6):
//!
//! 1. [`Step::Reset`]: gamma 1.0, white balance, hue and saturation at mid-range (neutral), gain and
//!    brightness at minimum, every feature manual, as far as the camera (after its quirk profile)
//!    lets them be set;
//! 2. [`Step::Illumination`]: the square light raised a step at a time until the brightest part of
//!    the white target stops following the rest ([`super::measure::LinearityProbe`]); the last
//!    linear level is kept;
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
//! 8. [`Step::Directional`]: each light of the set alone on the white target, its flat field and
//!    its fitted position (issue 17; skippable with [`Workflow::skip`]);
//! 9. [`Step::Save`]: the calibration profile written ([`super::profile`]).
//!
//! Before step 1 the wizard prompts for the thesis' manual set-up ([`ManualStep`]: open the
//! aperture, focus on texture, turn the polariser to its dimmest), each confirmed or skipped by
//! the operator ([`Workflow::confirm`], [`Workflow::skip`]); a headless run skips them with a note.
//!
//! The machine never blocks: [`Workflow::poll`] does at most one frame's work, so the console
//! runs it from its UI tick and the headless command from a loop. After each step the operator
//! (or the headless loop) accepts, redoes, or adjusts by hand ([`Workflow::adjust`]).
//!
//! One module a step: `setup` for the manual steps before them, then `reset` (1),
//! `illumination` (2), `gain` (3), `white_balance` (4), `exposure` (5), `recheck` (6),
//! `flat_field` (7), `directional` (8), `save` (9), and `adjust` for the adjustment by hand of any step. This module
//! holds the sequence and the machine that drives them; `options` the run's settings and `data`
//! what the steps found.

mod adjust;
mod data;
mod directional;
mod exposure;
mod flat_field;
mod gain;
mod illumination;
mod options;
mod recheck;
mod reset;
mod save;
mod setup;
mod white_balance;

use crate::device::light::{LightController, Segment, SegmentLevels};
use crate::imaging::histogram::RgbHistogram;
use crate::imaging::{FlatField, Frame};

use super::device::CalibrationCamera;
use super::measure::{read_frame, FrameReading};
use super::CalibrationError;

pub use data::CalibrationData;
pub use directional::DirectionalLight;
pub use exposure::{blur_delta_px, max_exposure_s, ExposureBound};
pub use flat_field::block_flatness;
pub use illumination::LinearityPoint;
pub use options::WorkflowOptions;
pub use setup::{ManualRecord, ManualStep};
pub use white_balance::fold_white_balance;

use adjust::AdjustTask;
use directional::DirectionalTask;
use exposure::ExposureTask;
use flat_field::FlatTask;
use gain::GainTask;
use illumination::IllumTask;
use recheck::RecheckTask;
use reset::reset_camera;
use save::save;
use white_balance::WbTask;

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
    Directional,
    Save,
}

impl Step {
    pub const ALL: [Step; 9] = [
        Step::Reset,
        Step::Illumination,
        Step::Gain,
        Step::WhiteBalance,
        Step::Exposure,
        Step::RecheckWhiteBalance,
        Step::FlatField,
        Step::Directional,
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
            Step::Directional => "directional light",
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

    /// Whether [`Workflow::skip`] may leave this measured step out (the profile is complete
    /// without it).
    pub fn skippable(self) -> bool {
        matches!(self, Step::Directional)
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

/// Where the machine is.
#[derive(Debug, Clone, PartialEq)]
pub enum Phase {
    /// A manual set-up step awaits the operator: [`Workflow::confirm`] or [`Workflow::skip`].
    Manual(ManualStep),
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
    pending_adjust: Option<i32>,
    /// A skip of a skippable step waiting to be made on the next poll (the lights are put back
    /// there), with its reason.
    pending_skip: Option<String>,
    /// A hint for the operator while measuring (the flat field's last rejection).
    pub hint: Option<String>,
}

/// What a screen shows of a workflow, copied out after each poll: a front-end draws from it while
/// the workflow itself is out measuring with the devices (a few kilobytes: no frames).
#[derive(Debug, Clone)]
pub struct WorkflowView {
    step: Step,
    phase: Phase,
    manual: Vec<ManualRecord>,
    outcomes: Vec<StepOutcome>,
    histogram: Option<RgbHistogram>,
    pub hint: Option<String>,
}

impl WorkflowView {
    pub fn step(&self) -> Step {
        self.step
    }

    pub fn phase(&self) -> &Phase {
        &self.phase
    }

    /// The manual set-up step the operator is at, if any.
    pub fn manual_step(&self) -> Option<ManualStep> {
        match self.phase {
            Phase::Manual(m) => Some(m),
            _ => None,
        }
    }

    pub fn manual_records(&self) -> &[ManualRecord] {
        &self.manual
    }

    pub fn outcomes(&self) -> &[StepOutcome] {
        &self.outcomes
    }

    /// The result of the current step, once it has one.
    pub fn current_outcome(&self) -> Option<&StepOutcome> {
        self.outcomes.iter().rev().find(|o| o.step == self.step)
    }

    /// Histogram of the last frame measured.
    pub fn histogram(&self) -> Option<&RgbHistogram> {
        self.histogram.as_ref()
    }
}

impl Workflow {
    pub fn new(options: WorkflowOptions) -> Self {
        Workflow {
            options,
            step: Step::Reset,
            phase: Phase::Manual(ManualStep::ALL[0]),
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
            pending_adjust: None,
            pending_skip: None,
            hint: None,
        }
    }

    pub fn options(&self) -> &WorkflowOptions {
        &self.options
    }

    /// The manual set-up step awaiting the operator, if the machine is at one.
    pub fn manual_step(&self) -> Option<ManualStep> {
        match self.phase {
            Phase::Manual(m) => Some(m),
            _ => None,
        }
    }

    /// What a screen shows of it (see [`WorkflowView`]).
    pub fn view(&self) -> WorkflowView {
        WorkflowView {
            step: self.step,
            phase: self.phase.clone(),
            manual: self.data.manual.clone(),
            outcomes: self.outcomes.clone(),
            histogram: self.histogram().cloned(),
            hint: self.hint.clone(),
        }
    }

    /// How the manual set-up steps ended so far, in order.
    pub fn manual_records(&self) -> &[ManualRecord] {
        &self.data.manual
    }

    /// The operator did the current manual step: on to the next one, or to step 1.
    pub fn confirm(&mut self) {
        if let Phase::Manual(m) = self.phase {
            self.end_manual(ManualRecord::confirmed(m));
        }
    }

    /// Skips the current manual step, or a [`Step::skippable`] measured step (measuring, in
    /// review or failed: the next poll puts the lights back and records the skip as the step's
    /// outcome); `reason` goes into its note ("non-interactive run").
    pub fn skip(&mut self, reason: &str) {
        match self.phase {
            Phase::Manual(m) => self.end_manual(ManualRecord::skipped(m, reason)),
            Phase::Measuring | Phase::Review | Phase::Failed(_) if self.step.skippable() => {
                self.pending_skip = Some(reason.to_string());
                self.phase = Phase::Measuring;
            }
            _ => {}
        }
    }

    fn end_manual(&mut self, record: ManualRecord) {
        tracing::info!(step = %record.step, "{}", record.note);
        let next = record.step.next();
        self.data.manual.push(record);
        self.phase = match next {
            Some(m) => Phase::Manual(m),
            None => Phase::Measuring,
        };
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
        if let Some(reason) = self.pending_skip.take() {
            if let Some(task) = self.task.as_mut() {
                task.abort(&mut ctx)?;
            }
            ctx.data.directional.clear();
            self.task = None;
            self.waiting = None;
            self.hint = None;
            tracing::info!(step = %self.step, "skipped: {reason}");
            self.outcomes.push(StepOutcome {
                step: self.step,
                lines: vec![format!("skipped: {reason}")],
                manual: true,
            });
            self.phase = Phase::Review;
            return Ok(());
        }
        let next = match self.task.as_mut() {
            None => {
                let mut task = match self.pending_adjust.take() {
                    Some(delta) => Task::Adjust(AdjustTask {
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
                let manual = matches!(self.task, Some(Task::Adjust(_)));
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

    /// Accepts the step's result and moves on (after step 9: done).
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
        self.pending_adjust = Some(delta);
        self.task = None;
        self.waiting = None;
        self.phase = Phase::Measuring;
    }

    /// Runs every step to the end, accepting each result, printing nothing: for headless runs
    /// and tests. Manual set-up steps still pending are skipped (no operator to confirm them),
    /// with a note in [`Workflow::manual_records`]. `on_step` sees every outcome as it arrives.
    pub fn run_to_end(
        &mut self,
        cam: &mut dyn CalibrationCamera,
        light: &mut dyn LightController,
        mover: &mut dyn FnMut(usize),
        on_step: &mut dyn FnMut(&StepOutcome),
    ) -> Result<(), CalibrationError> {
        loop {
            match self.phase.clone() {
                Phase::Manual(_) => self.skip("non-interactive run"),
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

// ---- tasks ---------------------------------------------------------------------------------

enum Task {
    Reset,
    Illumination(IllumTask),
    Gain(GainTask),
    WhiteBalance(WbTask),
    Exposure(ExposureTask),
    Recheck(RecheckTask),
    Flat(FlatTask),
    Directional(DirectionalTask),
    Save,
    Adjust(AdjustTask),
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
            Step::Directional => Task::Directional(DirectionalTask::default()),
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
            Task::Directional(t) => t.start(ctx),
            Task::Save => save(ctx),
            Task::Adjust(t) => t.start(ctx),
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
            Task::Directional(t) => t.on_frame(ctx, frame),
            Task::Save => Ok(Next::Done(Vec::new())),
            Task::Adjust(t) => t.on_frame(ctx, r),
        }
    }

    fn hint(&self) -> Option<String> {
        match self {
            Task::Flat(t) => t.hint.clone(),
            Task::Directional(t) => t.hint.clone(),
            _ => None,
        }
    }

    /// Leaves the task part way (a skip): puts back what it changed.
    fn abort(&mut self, ctx: &mut Ctx) -> Result<(), CalibrationError> {
        match self {
            Task::Directional(t) => t.abort(ctx),
            _ => Ok(()),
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

fn channel_name(c: usize) -> &'static str {
    ["R", "G", "B"][c.min(2)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_manual_setup_comes_first_and_each_is_confirmed_or_skipped() {
        let mut wf = Workflow::new(WorkflowOptions::default());
        assert_eq!(wf.phase(), &Phase::Manual(ManualStep::Aperture));
        // Nothing but an answer moves a manual step on.
        wf.accept();
        wf.redo();
        wf.adjust(1);
        assert_eq!(wf.manual_step(), Some(ManualStep::Aperture));
        wf.confirm();
        assert_eq!(wf.manual_step(), Some(ManualStep::Focus));
        wf.skip("non-interactive run");
        assert_eq!(wf.manual_step(), Some(ManualStep::Polariser));
        wf.confirm();
        assert_eq!(wf.phase(), &Phase::Measuring);
        assert_eq!(wf.step(), Step::Reset);
        let r = wf.manual_records();
        assert_eq!(
            r.iter().map(|r| (r.step, r.confirmed)).collect::<Vec<_>>(),
            [
                (ManualStep::Aperture, true),
                (ManualStep::Focus, false),
                (ManualStep::Polariser, true)
            ]
        );
        assert!(r[1].note.contains("non-interactive run"), "{r:?}");
        assert_eq!(wf.data().manual, r);
        // Past the set-up, answers do nothing.
        wf.confirm();
        wf.skip("late");
        assert_eq!(wf.manual_records().len(), 3);
        assert_eq!(wf.phase(), &Phase::Measuring);
    }
}
