//! The script runner: executes steps in order against a [`Rig`], feeding every camera frame
//! through the imaging pipeline (histogram) and, while a scan runs, the engine (mosaic, pose
//! error against the simulator's truth, crash-safe session). Prints nothing: each step yields a
//! [`StepOutcome`] the caller prints or reports.
//!
//! The engine runs on the runner's thread, one frame at a time, so a script run is reproducible.
//! `fault engine slow` puts a drop-oldest queue between capture and engine on a simulated clock
//! (frames arrive one per frame period; the engine needs `factor` periods per frame): the same
//! queue the console uses, with the same counting, but deterministic.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::device::camera::units::format_number;
use crate::device::camera::{
    CameraEvent, CameraHandle, Feature, FeatureInfo, Setting, TypedUnit, TypedValue,
};
use crate::device::light::{LightConfig, LightController, SegmentLevels};
use crate::geometry::Pose;
use crate::imaging::histogram::RgbHistogram;
use crate::imaging::{DemosaicMethod, Frame, FramePipeline};
use crate::mosaic::{Canvas, Engine, EngineConfig, FrameReport, TrackStatus};
use crate::scanner::{ScanSink, ScanStep, Scanned, ScannerError, StepOutcome as ScanOutcome};
use crate::session::{Reacquired, ScanSession, SessionInfo, SessionOptions};
use crate::stream::{drop_oldest, DropReceiver, DropSender};

use super::calibrate::{self, CalibrationResult};
use super::parse::{
    CalibrateOptions, CalibrationMeasure, Channel, Command, Compare, ConnectTarget, Counter,
    Expectation, FailKind, Fault, FrameMeasure, HistStat, LightSet, MosaicMeasure, MoveCommand,
    PoseErrorKind, ScanCommand, Script, TrackingWord,
};
use super::rig::{LightLink, LockstepOptions, Rig};
use super::ScriptError;

/// How a script run is set up.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Devices used when a step needs them before any `connect` step.
    pub connect: ConnectTarget,
    pub engine: EngineConfig,
    /// Relative output paths (grab folders, sessions, saves) are taken from here.
    pub work_dir: PathBuf,
    /// Carry on after a failed expectation (errors still end the script).
    pub keep_going: bool,
    /// Longest wait for one frame.
    pub frame_timeout: Duration,
    /// Freeze the scan after this many processed frames (to reproduce a checkpoint exactly).
    pub stop_scan_after: Option<u64>,
    /// Set non-zero (to the signal's number) to stop the run: the step in progress ends with
    /// [`ScriptError::Interrupted`] at its next frame, the rest are skipped, and the report is
    /// still complete. The CLI's SIGINT/SIGTERM handler sets it.
    pub cancel: Option<Arc<AtomicUsize>>,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            connect: ConnectTarget::default(),
            engine: EngineConfig::default(),
            work_dir: PathBuf::from("."),
            keep_going: false,
            frame_timeout: Duration::from_secs(30),
            stop_scan_after: None,
            cancel: None,
        }
    }
}

/// How a step ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepStatus {
    Passed,
    /// An expectation did not hold.
    Failed,
    /// The step could not be carried out.
    Error,
    /// Not run: an earlier step ended the script.
    Skipped,
}

/// One step's result.
#[derive(Debug, Clone, PartialEq)]
pub struct StepOutcome {
    pub line: usize,
    pub text: String,
    pub status: StepStatus,
    /// What was measured or done, or why it failed.
    pub message: String,
    pub duration: Duration,
}

/// One script's results.
#[derive(Debug, Clone, PartialEq)]
pub struct ScriptReport {
    pub path: PathBuf,
    pub steps: Vec<StepOutcome>,
    pub duration: Duration,
}

impl ScriptReport {
    /// The report of a script that could not run at all (unreadable, a parse error, bad options):
    /// one erroneous step at `line` (0: the file as a whole), so a JUnit report still says why.
    pub fn unrunnable(path: &Path, line: usize, message: String) -> Self {
        ScriptReport {
            path: path.to_path_buf(),
            steps: vec![StepOutcome {
                line,
                text: "(script not run)".into(),
                status: StepStatus::Error,
                message,
                duration: Duration::ZERO,
            }],
            duration: Duration::ZERO,
        }
    }

    pub fn passed(&self) -> bool {
        self.steps
            .iter()
            .all(|s| matches!(s.status, StepStatus::Passed))
    }

    pub fn failures(&self) -> impl Iterator<Item = &StepOutcome> {
        self.steps
            .iter()
            .filter(|s| matches!(s.status, StepStatus::Failed | StepStatus::Error))
    }
}

/// Why a step did not pass.
#[derive(Debug)]
pub enum StepFailure {
    Expectation(String),
    Error(ScriptError),
}

impl From<ScriptError> for StepFailure {
    fn from(e: ScriptError) -> Self {
        StepFailure::Error(e)
    }
}

macro_rules! from_error {
    ($($t:ty),*) => {$(
        impl From<$t> for StepFailure {
            fn from(e: $t) -> Self {
                StepFailure::Error(e.into())
            }
        }
    )*};
}
from_error!(
    crate::device::camera::CameraError,
    crate::device::light::LightError,
    crate::mosaic::EngineError,
    crate::session::SessionError,
    crate::sequence::SequenceError,
    crate::calibration::CalibrationError,
    crate::scanner::ScannerError
);

type StepResult = Result<String, StepFailure>;

/// Counts kept by the runner.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    pub frames: u64,
    pub rejected: u64,
    pub queue_dropped: u64,
    pub queue_peak: u64,
}

/// The scan in progress (or last stopped); the scan step keeps its counters and pose log.
#[derive(Default)]
struct Scan {
    active: bool,
    frozen: bool,
    session: Option<ScanSession>,
    checkpoints: u64,
    truth_origin: Option<Pose>,
    err_sum2: f64,
    err_max: f64,
    err_last: f64,
    err_count: u64,
}

/// The script's session as a sink of the scan step: every processed frame journalled, a
/// checkpoint when one is due (on the runner's thread: a script run is reproducible).
struct SessionSink<'a> {
    session: Option<&'a mut ScanSession>,
    checkpoints: &'a mut u64,
}

impl ScanSink for SessionSink<'_> {
    fn scanned(&mut self, frame: &Scanned<'_>, engine: &mut Engine) -> Result<(), ScannerError> {
        let (Some(session), Some(report)) = (self.session.as_mut(), frame.report) else {
            return Ok(());
        };
        session.record(frame.sequence, report)?;
        if session
            .maybe_checkpoint(engine.canvas_mut(), Instant::now())?
            .is_some()
        {
            *self.checkpoints += 1;
        }
        Ok(())
    }
}

/// What `expect histogram` and `expect frame` measure: the last converted frame.
struct FrameView<'a> {
    histogram: &'a mut Option<RgbHistogram>,
    rgb: &'a mut Vec<u8>,
    size: &'a mut (u32, u32),
}

impl ScanSink for FrameView<'_> {
    fn scanned(&mut self, frame: &Scanned<'_>, _engine: &mut Engine) -> Result<(), ScannerError> {
        *self.histogram = Some(RgbHistogram::from_rgb(frame.rgb, 4));
        self.rgb.clear();
        self.rgb.extend_from_slice(frame.rgb);
        *self.size = (frame.width, frame.height);
        Ok(())
    }
}

/// The simulated capture -> engine queue of `fault engine slow`.
struct SlowEngine {
    factor: f64,
    tx: DropSender<(Frame, f64)>,
    rx: DropReceiver<(Frame, f64)>,
    free_at: f64,
}

/// Executes scripts.
pub struct Runner {
    options: RunOptions,
    rig: Option<Rig>,
    /// The scan step of the connected rig (its pipeline carries over to the next rig).
    step: Option<ScanStep>,
    /// The pipeline before any rig is connected.
    pipeline: Option<FramePipeline>,
    scan: Scan,
    counters: Counters,
    last_report: Option<FrameReport>,
    histogram: Option<RgbHistogram>,
    slow: Option<SlowEngine>,
    clock: f64,
    camera_lost: Option<String>,
    last_true: Option<Pose>,
    script_dir: PathBuf,
    script_name: String,
    /// What the last `calibrate white` found.
    calibration: Option<CalibrationResult>,
    /// The lights' white frames of the last `relief white`.
    relief_white: Option<super::relief::WhiteLights>,
    /// The last frame as converted (RGB), kept for `expect frame ...`; reused between frames.
    last_rgb: Vec<u8>,
    last_size: (u32, u32),
}

/// Creates a fresh run folder `base/STEM-N` (the smallest N from 1 not yet taken) for the
/// outputs of the script at `script`, so that running a script again never finds the outputs
/// of its last run. Creation is the claim: two runs started at once get different folders.
pub fn fresh_run_dir(base: &Path, script: &Path) -> std::io::Result<PathBuf> {
    let stem = script
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "script".into());
    std::fs::create_dir_all(base)?;
    // Bounded: a folder with a million runs in it is a mistake worth an error, not a slow loop.
    for n in 1..=1_000_000u32 {
        let dir = base.join(format!("{stem}-{n}"));
        match std::fs::create_dir(&dir) {
            Ok(()) => return Ok(dir),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e),
        }
    }
    Err(std::io::Error::new(
        std::io::ErrorKind::AlreadyExists,
        format!("{}: a million runs of {stem} already", base.display()),
    ))
}

/// Frames of the simulated scanner's path are one frame period apart at this rate.
fn fps_of(mode: &crate::device::camera::VideoMode) -> f64 {
    mode.frame_rates.first().copied().unwrap_or(30.0).max(0.1)
}

impl Runner {
    pub fn new(options: RunOptions) -> Self {
        Runner {
            options,
            rig: None,
            step: None,
            pipeline: Some(FramePipeline::new(DemosaicMethod::Bilinear, None)),
            scan: Scan::default(),
            counters: Counters::default(),
            last_report: None,
            histogram: None,
            slow: None,
            clock: 0.0,
            camera_lost: None,
            last_true: None,
            script_dir: PathBuf::from("."),
            script_name: String::new(),
            calibration: None,
            relief_white: None,
            last_rgb: Vec::new(),
            last_size: (0, 0),
        }
    }

    /// Runs every step of `script`, calling `on_step` after each. Stops at the first error, and
    /// at the first failed expectation unless `keep_going`.
    pub fn run(&mut self, script: &Script, on_step: &mut dyn FnMut(&StepOutcome)) -> ScriptReport {
        let started = Instant::now();
        self.script_dir = script
            .path
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_default();
        self.script_name = script.path.display().to_string();
        let mut steps = Vec::with_capacity(script.steps.len());
        let mut stop = false;
        for step in &script.steps {
            if !stop && self.cancelled().is_some() {
                stop = true;
            }
            if stop {
                let message = match self.cancelled() {
                    Some(signal) => format!("not run: interrupted by signal {signal}"),
                    None => "not run: an earlier step failed".into(),
                };
                let outcome = StepOutcome {
                    line: step.line,
                    text: step.text.clone(),
                    status: StepStatus::Skipped,
                    message,
                    duration: Duration::ZERO,
                };
                on_step(&outcome);
                steps.push(outcome);
                continue;
            }
            let t0 = Instant::now();
            let (status, message) = match self.step(&step.command) {
                Ok(m) => (StepStatus::Passed, m),
                Err(StepFailure::Expectation(m)) => {
                    stop = !self.options.keep_going;
                    (StepStatus::Failed, m)
                }
                Err(StepFailure::Error(e)) => {
                    stop = true;
                    (StepStatus::Error, e.to_string())
                }
            };
            let outcome = StepOutcome {
                line: step.line,
                text: step.text.clone(),
                status,
                message,
                duration: t0.elapsed(),
            };
            on_step(&outcome);
            steps.push(outcome);
        }
        ScriptReport {
            path: script.path.clone(),
            steps,
            duration: started.elapsed(),
        }
    }

    /// The signal that asked the run to stop, if one did.
    fn cancelled(&self) -> Option<usize> {
        let flag = self.options.cancel.as_ref()?;
        match flag.load(Ordering::SeqCst) {
            0 => None,
            signal => Some(signal),
        }
    }

    fn check_cancelled(&self) -> Result<(), ScriptError> {
        cancelled_by(self.options.cancel.as_deref())
    }

    /// The mosaic of the current (or last) scan.
    pub fn canvas(&self) -> Option<&Canvas> {
        self.step.as_ref().map(ScanStep::canvas)
    }

    /// The devices, once connected.
    pub fn rig(&self) -> Option<&Rig> {
        self.rig.as_ref()
    }

    pub fn rig_mut(&mut self) -> Option<&mut Rig> {
        self.rig.as_mut()
    }

    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// Poses of the current (or last) scan: (camera sequence, pose, status).
    pub fn scan_poses(&self) -> &[(u64, Pose, TrackStatus)] {
        self.step.as_ref().map_or(&[][..], |s| s.poses().as_slice())
    }

    /// The last re-acquisition after a reconnect.
    pub fn last_reacquisition(&self) -> Option<Reacquired> {
        self.step.as_ref().and_then(ScanStep::last_reacquisition)
    }

    fn out_path(&self, p: &Path) -> PathBuf {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.options.work_dir.join(p)
        }
    }

    fn in_path(&self, p: &Path) -> PathBuf {
        if p.is_absolute() || p.exists() {
            p.to_path_buf()
        } else {
            self.script_dir.join(p)
        }
    }

    fn connect(&mut self, target: &ConnectTarget) -> Result<String, ScriptError> {
        // Old devices go first: the simulated controller and camera are rebuilt from scratch.
        self.finish_scan();
        self.rig = None;
        let rig = match target {
            ConnectTarget::Mock {
                model,
                seed,
                white,
                sheet,
            } => {
                let light = LightConfig {
                    first_seq: 0,
                    timeout: Duration::from_millis(50),
                    ..LightConfig::default()
                };
                let lockstep = LockstepOptions {
                    white: *white,
                    pty_light: Some(light),
                };
                Rig::lockstep_on_sheet(model, *seed, &lockstep, None, *sheet)?
            }
            ConnectTarget::Config(p) => Rig::from_config_lockstep(&self.in_path(p), true, false)?,
        };
        let (w, h) = (rig.mode.width, rig.mode.height);
        let engine = Engine::new(self.options.engine.clone(), w, h)?;
        let pipeline = match self.step.take() {
            Some(step) => step.into_pipeline(),
            None => self
                .pipeline
                .take()
                .unwrap_or_else(|| FramePipeline::new(DemosaicMethod::Bilinear, None)),
        };
        self.step = Some(ScanStep::new(engine, pipeline));
        self.camera_lost = None;
        self.counters = Counters::default();
        self.scan = Scan::default();
        let msg = format!("{}: {}", rig.description, rig.camera.identity());
        self.rig = Some(rig);
        Ok(msg)
    }

    /// How the relief steps take frames: this run's frame timeout and stop flag.
    fn relief_driver(&self) -> super::relief::Driver {
        super::relief::Driver {
            timeout: self.options.frame_timeout,
            cancel: self.options.cancel.clone(),
        }
    }

    fn rig_or_connect(&mut self) -> Result<&mut Rig, ScriptError> {
        if self.rig.is_none() {
            let target = self.options.connect.clone();
            self.connect(&target)?;
        }
        self.rig.as_mut().ok_or(ScriptError::NotConnected)
    }

    /// Runs one command.
    pub fn step(&mut self, command: &Command) -> StepResult {
        match command {
            Command::Connect(t) => Ok(self.connect(t)?),
            Command::Echo(t) => Ok(t.clone()),
            Command::Lens(f) => {
                let rig = self.rig_or_connect()?;
                let Some(mock) = rig.mock.clone() else {
                    return Err(StepFailure::Error(ScriptError::Unsupported {
                        what: "turning the focus ring needs the simulated scanner".into(),
                    }));
                };
                mock.set_focus_field(*f);
                Ok(format!(
                    "simulated lens: defocus {} px, tilt {} / {} px",
                    f.defocus_px, f.tilt_x_px, f.tilt_y_px
                ))
            }
            Command::SetCamera { feature, value } => {
                let rig = self.rig_or_connect()?;
                let cam = &mut rig.camera;
                let info = cam.feature_info(*feature)?;
                match value.resolve(*feature, &info).map_err(ScriptError::Value)? {
                    Setting::Raw(raw) => {
                        cam.set_raw(*feature, raw)?;
                        Ok(format!(
                            "{feature} raw {} read back",
                            cam.get_raw(*feature)?
                        ))
                    }
                    Setting::Absolute(v) => {
                        cam.set_absolute(*feature, v)?;
                        let back = cam.get_absolute(*feature)?;
                        Ok(format!(
                            "{feature} read back {}",
                            display_text(*feature, &info, back)
                        ))
                    }
                }
            }
            Command::SetLight(set) => {
                let rig = self.rig_or_connect()?;
                let r = match set {
                    LightSet::One(s, l) => rig.light.set(*s, *l),
                    LightSet::All(v) => rig.light.set_all(SegmentLevels(*v)),
                    LightSet::Off => rig.light.all_off(),
                };
                match r {
                    Ok(()) => {
                        let back = rig.light.get()?;
                        Ok(format!("read back {}", levels_text(&back)))
                    }
                    Err(e) => {
                        // Find out what the lights are at now; if that fails too the belief
                        // stays unknown and `expect light unknown` says so.
                        let now = rig.light.get();
                        tracing::warn!("light: {e}; re-read: {now:?}");
                        Err(StepFailure::Error(e.into()))
                    }
                }
            }
            Command::WaitFrames(n) => self.frames(*n),
            Command::WaitSeconds(s) => {
                let fps = fps_of(&self.rig_or_connect()?.mode);
                if self.rig.as_ref().is_some_and(|r| r.mock.is_some()) {
                    let n = (s * fps).round() as u64;
                    self.frames(n)
                } else {
                    let deadline = Instant::now() + Duration::from_secs_f64(*s);
                    let mut got = 0u64;
                    while Instant::now() < deadline {
                        self.frames(1)?;
                        got += 1;
                    }
                    Ok(format!("{got} frames in {s} s"))
                }
            }
            Command::Grab { frames, dir } => self.grab(*frames, dir),
            Command::Expect(e) => self.expect(e),
            Command::ExpectFail { kind, step } => match self.step(step) {
                // Being told to stop is not the failure the script expected.
                Err(StepFailure::Error(e @ ScriptError::Interrupted { .. })) => {
                    Err(StepFailure::Error(e))
                }
                Ok(m) => Err(StepFailure::Expectation(format!(
                    "expected the step to fail, it passed: {m}"
                ))),
                Err(StepFailure::Expectation(m)) if *kind == FailKind::Any => {
                    Ok(format!("failed as expected: {m}"))
                }
                Err(StepFailure::Expectation(m)) => Err(StepFailure::Expectation(format!(
                    "expected a {kind:?} error, the expectation failed instead: {m}"
                ))),
                Err(StepFailure::Error(e)) => {
                    if *kind == FailKind::Any || e.fail_kind() == *kind {
                        Ok(format!("failed as expected: {e}"))
                    } else {
                        Err(StepFailure::Expectation(format!(
                            "expected a {kind:?} error, got {:?}: {e}",
                            e.fail_kind()
                        )))
                    }
                }
            },
            Command::Calibrate(o) => self.calibrate(o),
            Command::CalibrateLens(o) => {
                let out = o.output.as_ref().map(|p| self.out_path(p));
                let seed = self.counters.frames;
                let rig = self.rig_or_connect()?;
                let (msg, map) = super::calibrate_lens::run(rig, o, out.as_deref(), seed)?;
                if let Some(step) = self.step.as_mut() {
                    step.pipeline_mut().set_undistort(Some(map));
                }
                Ok(msg)
            }
            Command::CalibrateLinearity(o) => {
                let out = match &o.output {
                    Some(p) => self.out_path(p),
                    None => {
                        super::linearity::default_output(&self.options.work_dir, &self.script_name)
                    }
                };
                let rig = self.rig_or_connect()?;
                Ok(super::linearity::run(rig, o, &out)?)
            }
            Command::ReliefWhite(o) => {
                let driver = self.relief_driver();
                let rig = self.rig_or_connect()?;
                let (msg, lights) = super::relief::white(rig, o, &driver)?;
                self.relief_white = Some(lights);
                Ok(msg)
            }
            Command::ReliefCapture(o) => {
                let out = match &o.output {
                    Some(p) => self.out_path(p),
                    None => {
                        super::relief::default_output(&self.options.work_dir, &self.script_name)
                    }
                };
                let driver = self.relief_driver();
                let profile = self.calibration.as_ref().map(|c| c.profile.clone());
                let white = self.relief_white.clone();
                let rig = self.rig_or_connect()?;
                Ok(super::relief::capture(
                    rig,
                    o,
                    &out,
                    profile.as_deref(),
                    white.as_ref(),
                    &driver,
                )?)
            }
            Command::Scan(s) => self.scan_command(s),
            Command::Move(m) => self.move_command(m),
            Command::Fault(f) => self.fault(f),
            Command::CameraMode(m) => self.camera_mode(m),
            Command::ReconnectCamera => {
                let rig = self.rig_or_connect()?;
                rig.hangs.clear();
                rig.camera.reconnect()?;
                rig.drain_credits();
                while rig.camera.events().try_recv().is_ok() {}
                self.camera_lost = None;
                self.note_camera_lost();
                Ok(format!(
                    "reconnected {}",
                    self.rig
                        .as_ref()
                        .map_or(String::new(), |r| r.camera.identity().to_string())
                ))
            }
        }
    }

    /// A video mode, region or trigger step; a new frame size gets a fresh engine at that size
    /// (refused during a scan: a mosaic has one frame size).
    fn camera_mode(&mut self, step: &super::modes::ModeStep) -> StepResult {
        let resizes = !matches!(
            step,
            super::modes::ModeStep::Trigger(_) | super::modes::ModeStep::Fire(_)
        );
        if resizes && self.scan.active {
            return Err(StepFailure::Error(ScriptError::Unsupported {
                what: "changing the video mode or region during a scan (stop the scan first)"
                    .into(),
            }));
        }
        let rig = self.rig_or_connect()?;
        let (msg, resized) = super::modes::run(&mut rig.camera, step)?;
        if resized {
            // Frames rendered before the change (on credits a failed wait left) are of the old
            // size: take them and their credits back.
            rig.drain_credits();
            let stream = rig.camera.stream();
            while stream.try_recv().is_some() {}
            let mode = rig.camera.current_mode()?;
            let (w, h) = (mode.width, mode.height);
            rig.mode = mode;
            if let Some(old) = self.step.take() {
                let engine = Engine::new(self.options.engine.clone(), w, h)?;
                self.step = Some(ScanStep::new(engine, old.into_pipeline()));
            }
        }
        Ok(msg)
    }

    // ---- frames -----------------------------------------------------------------------------

    /// Takes `n` frames (fewer if the camera is lost).
    fn frames(&mut self, n: u64) -> StepResult {
        self.rig_or_connect()?;
        let before = self.scan_counters();
        for k in 0..n {
            self.check_cancelled()?;
            match self.next_frame()? {
                Some(frame) => self.arrive(frame)?,
                None => {
                    return Ok(format!(
                        "camera lost after {k} of {n} frames: {}",
                        self.camera_lost.clone().unwrap_or_default()
                    ))
                }
            }
        }
        let mut msg = format!("{n} frames");
        if self.scan.active {
            msg += &format!(
                ", {} processed, {} lost, pose {}",
                self.scan_counters().processed - before.processed,
                self.scan_counters().lost - before.lost,
                pose_text(
                    self.step
                        .as_ref()
                        .map_or(Pose::default(), ScanStep::last_pose)
                )
            );
        }
        Ok(msg)
    }

    /// One frame from the camera; `None` when the camera is (or just got) lost. Corrupt frames
    /// are counted by the camera handle and skipped here.
    fn next_frame(&mut self) -> Result<Option<Frame>, ScriptError> {
        if self.camera_lost.is_some() {
            return Ok(None);
        }
        let timeout = self.options.frame_timeout;
        let Some(rig) = self.rig.as_mut() else {
            return Err(ScriptError::NotConnected);
        };
        if let Some(reason) = rig.camera.needs_reconnect() {
            self.camera_lost = Some(reason.to_string());
            return Ok(None);
        }
        let deadline = Instant::now() + timeout;
        loop {
            // One credit per attempt: a corrupt frame uses its credit up.
            rig.grant_frame();
            let outcome = wait_frame(&rig.camera, deadline);
            match outcome {
                Waited::Frame(f) => {
                    if let Some(m) = &rig.mock {
                        self.last_true = m.true_pose(f.sequence).or(self.last_true);
                    }
                    return Ok(Some(f));
                }
                Waited::Corrupt => continue,
                Waited::Lost(reason) => {
                    rig.drain_credits();
                    tracing::warn!("camera lost: {reason}");
                    self.camera_lost = Some(reason);
                    self.note_camera_lost();
                    return Ok(None);
                }
                Waited::Timeout => {
                    return Err(ScriptError::NoFrame {
                        seconds: timeout.as_secs_f64(),
                    })
                }
            }
        }
    }

    /// A frame arrives at the engine, directly or through the slow-engine queue.
    fn arrive(&mut self, frame: Frame) -> Result<(), ScriptError> {
        self.counters.frames += 1;
        let now = self.clock;
        self.clock += 1.0;
        let Some(slow) = self.slow.as_mut() else {
            return self.process(frame);
        };
        if slow.tx.send((frame, now)).is_some() {
            self.counters.queue_dropped += 1;
        }
        self.counters.queue_peak = self.counters.queue_peak.max(slow.rx.len() as u64);
        let mut ready = Vec::new();
        while slow.free_at <= now {
            let Some((f, t)) = slow.rx.try_recv() else {
                break;
            };
            slow.free_at = slow.free_at.max(t) + slow.factor;
            ready.push(f);
        }
        for f in ready {
            self.process(f)?;
        }
        Ok(())
    }

    /// The counters of the current (or last) scan.
    fn scan_counters(&self) -> crate::scanner::ScanCounters {
        self.step
            .as_ref()
            .map(ScanStep::counters)
            .unwrap_or_default()
    }

    /// A camera loss during a scan: the next frame is re-acquired on the mosaic first.
    fn note_camera_lost(&mut self) {
        if self.scan.active {
            if let Some(step) = self.step.as_mut() {
                step.camera_lost();
            }
        }
    }

    /// The scan step: pipeline, histogram and (while scanning) the engine and the session
    /// journal; then the pose error against the simulator's truth.
    fn process(&mut self, frame: Frame) -> Result<(), ScriptError> {
        let Some(step) = self.step.as_mut() else {
            return Ok(());
        };
        let mosaic = self.scan.active && !self.scan.frozen;
        let mut view = FrameView {
            histogram: &mut self.histogram,
            rgb: &mut self.last_rgb,
            size: &mut self.last_size,
        };
        let mut session = SessionSink {
            session: self.scan.session.as_mut(),
            checkpoints: &mut self.scan.checkpoints,
        };
        let report = match step.process(&frame, mosaic, &mut [&mut view, &mut session])? {
            ScanOutcome::Rejected(_) => {
                self.counters.rejected += 1;
                return Ok(());
            }
            ScanOutcome::Converted => return Ok(()),
            ScanOutcome::Processed(r) => *r,
        };
        let processed = step.counters().processed;
        let scan = &mut self.scan;
        if let Some(truth) = self
            .rig
            .as_ref()
            .and_then(|r| r.mock.as_ref())
            .and_then(|m| m.true_pose(frame.sequence))
        {
            let origin = *scan.truth_origin.get_or_insert(truth);
            let t = truth.relative_to(origin);
            let e = (report.pose.x - t.x).hypot(report.pose.y - t.y);
            scan.err_sum2 += e * e;
            scan.err_max = scan.err_max.max(e);
            scan.err_last = e;
            scan.err_count += 1;
        }
        if self.options.stop_scan_after == Some(processed) {
            scan.frozen = true;
        }
        self.last_report = Some(report);
        Ok(())
    }

    fn grab(&mut self, n: u64, dir: &Path) -> StepResult {
        let out = self.out_path(dir);
        let rig = self.rig_or_connect()?;
        let info = crate::sequence::SequenceInfo {
            width: rig.mode.width,
            height: rig.mode.height,
            pixel_format: rig.mode.format,
            fps: fps_of(&rig.mode),
            px_per_mm: Some(rig.px_per_mm),
            lens: None,
        };
        // The stream recorder's own thread writes; `push` waits for room, since the runner
        // paces the simulated camera and a reproducible run records every frame.
        let recorder = crate::sequence::recorder::Recorder::start(
            &out,
            &info,
            crate::sequence::recorder::DEFAULT_CAPACITY,
        )?;
        for _ in 0..n {
            self.check_cancelled()?;
            let Some(frame) = self.next_frame()? else {
                break;
            };
            recorder.push(frame.clone());
            self.arrive(frame)?;
        }
        let mock = self.rig.as_ref().and_then(|r| r.mock.clone());
        let summary = match mock {
            Some(m) => recorder.finish_with_truth(|s| m.true_pose(s))?,
            None => recorder.finish()?,
        };
        Ok(format!(
            "{} frames to {} ({} dropped)",
            summary.written,
            out.display(),
            summary.dropped
        ))
    }

    // ---- calibration ------------------------------------------------------------------------

    /// `calibrate white`: the guided white-target calibration on the rig; the camera keeps its
    /// settings and the runner's pipeline (histogram, frame figures, scans) applies the new gain
    /// map from the next frame on.
    fn calibrate(&mut self, o: &CalibrateOptions) -> StepResult {
        let output = match &o.output {
            Some(p) => self.out_path(p),
            None => calibrate::default_output(&self.options.work_dir, &self.script_name),
        };
        let seed = self.counters.frames;
        let rig = self.rig_or_connect()?;
        let centre = Pose::new(rig.home.x, rig.home.y, 0.0);
        // The old gain map must not be folded into the new measurements: the workflow reads raw
        // frames, the pipeline is only the runner's.
        let (result, flat) = calibrate::run_white(rig, o, output, seed)?;
        if rig.mock.is_some() {
            self.last_true = Some(centre);
        }
        if let Some(step) = self.step.as_mut() {
            step.set_flat_field(Some(flat));
        }
        self.histogram = None;
        let msg = format!(
            "profile {}: {} snapshots, illumination non-uniformity {:.1} %, R/G {:.4}, B/G {:.4}; gain map in force ({})",
            result.profile.display(),
            result.snapshots,
            100.0 * result.nonuniformity,
            result.wb_residual[0],
            result.wb_residual[2],
            result.summary
        );
        self.calibration = Some(result);
        Ok(msg)
    }

    // ---- scan -------------------------------------------------------------------------------

    fn finish_scan(&mut self) {
        if let (Some(session), Some(step)) = (self.scan.session.take(), self.step.as_mut()) {
            if let Err(e) = session.finish(step.engine_mut().canvas_mut()) {
                tracing::error!("finishing the scan session: {e}");
            }
        }
        self.scan.active = false;
    }

    fn scan_command(&mut self, s: &ScanCommand) -> StepResult {
        self.rig_or_connect()?;
        match s {
            ScanCommand::Start {
                session,
                checkpoint_s,
            } => {
                self.finish_scan();
                let (w, h, px_per_mm) = {
                    let rig = self.rig.as_ref().ok_or(ScriptError::NotConnected)?;
                    (rig.mode.width, rig.mode.height, rig.px_per_mm)
                };
                let step = self.step.as_mut().ok_or(ScriptError::NotConnected)?;
                step.reset();
                step.reset_counters();
                self.scan = Scan {
                    active: true,
                    ..Scan::default()
                };
                if let Some(dir) = session {
                    let dir = self.out_path(dir);
                    let info = SessionInfo {
                        frame_width: w,
                        frame_height: h,
                        tile_size: self.options.engine.mosaic.tile_size,
                        px_per_mm: Some(px_per_mm),
                        started: humantime::format_rfc3339_seconds(std::time::SystemTime::now())
                            .to_string(),
                        source: format!("brushcam script {}", self.script_name),
                    };
                    let options = SessionOptions {
                        checkpoint_every: Duration::from_secs_f64(checkpoint_s.unwrap_or(3.0)),
                        ..SessionOptions::default()
                    };
                    self.scan.session = Some(ScanSession::create(&dir, info, options)?);
                    return Ok(format!("scanning, session {}", dir.display()));
                }
                Ok("scanning".into())
            }
            ScanCommand::Stop => {
                let had_session = self.scan.session.is_some();
                self.finish_scan();
                Ok(format!(
                    "stopped after {} frames{}",
                    self.scan_counters().processed,
                    if had_session {
                        ", session finished"
                    } else {
                        ""
                    }
                ))
            }
            ScanCommand::Reset => {
                if let Some(step) = self.step.as_mut() {
                    step.reset();
                    step.reset_counters();
                }
                let active = self.scan.active;
                let session = self.scan.session.take();
                self.scan = Scan {
                    active,
                    session,
                    ..Scan::default()
                };
                Ok("mosaic reset".into())
            }
            ScanCommand::Save(dir) => {
                let dir = self.out_path(dir);
                let canvas = self.canvas().ok_or(ScriptError::NotConnected)?;
                std::fs::create_dir_all(&dir).map_err(|e| ScriptError::Io {
                    path: dir.clone(),
                    message: e.to_string(),
                })?;
                let px = self.rig.as_ref().map(|r| r.px_per_mm);
                let (w, h) = crate::output::save_mosaic(canvas, &dir.join("mosaic.png"), px)
                    .map_err(|e| ScriptError::Io {
                        path: dir.join("mosaic.png"),
                        message: e.to_string(),
                    })?;
                let rows = self
                    .scan_poses()
                    .iter()
                    .map(|&(seq, p, status)| (seq, p, crate::session::status_word(status)));
                crate::sequence::pose_csv::write_scan(&dir.join("poses.csv"), rows).map_err(
                    |e| ScriptError::Io {
                        path: dir.join("poses.csv"),
                        message: e.to_string(),
                    },
                )?;
                Ok(format!(
                    "saved {w}x{h} mosaic and {} poses to {}",
                    self.scan_poses().len(),
                    dir.display()
                ))
            }
        }
    }

    fn move_command(&mut self, m: &MoveCommand) -> StepResult {
        let last_true = self.last_true;
        let rig = self.rig_or_connect()?;
        let Some(mock) = rig.mock.clone() else {
            return Err(StepFailure::Error(ScriptError::Unsupported {
                what: "moving needs the simulated scanner".into(),
            }));
        };
        let (cx, cy) = (rig.home.x, rig.home.y);
        let here = last_true.unwrap_or(Pose::new(cx, cy, 0.0));
        match *m {
            MoveCommand::Raster { frames } => {
                let poses = crate::sim::path::raster(&crate::sim::path::Raster {
                    frames,
                    view: (rig.mode.width, rig.mode.height),
                    centre: (cx, cy),
                    ..Default::default()
                });
                let n = poses.len();
                let mut start = None;
                mock.set_path(Box::new(move |tick| {
                    let t0 = *start.get_or_insert(tick);
                    let k = ((tick - t0) as usize).min(n - 1);
                    poses[k]
                }));
                Ok(format!("raster path of {n} frames"))
            }
            MoveCommand::Line { dx, dy, dtheta } => {
                let mut start = None;
                mock.set_path(Box::new(move |tick| {
                    let t0 = *start.get_or_insert(tick);
                    let k = (tick - t0 + 1) as f64;
                    Pose::new(here.x + dx * k, here.y + dy * k, here.theta + dtheta * k)
                }));
                Ok(format!(
                    "moving {dx} {dy} px per frame from {}",
                    pose_text(here)
                ))
            }
            MoveCommand::Stationary => {
                mock.set_pose(here);
                Ok(format!("holding at {}", pose_text(here)))
            }
            MoveCommand::To { x, y, theta } => {
                mock.set_pose(Pose::new(cx + x, cy + y, theta));
                Ok(format!(
                    "at {}",
                    pose_text(Pose::new(cx + x, cy + y, theta))
                ))
            }
            MoveCommand::By { dx, dy, dtheta } => {
                let to = Pose::new(here.x + dx, here.y + dy, here.theta + dtheta);
                mock.set_pose(to);
                self.last_true = Some(to);
                Ok(format!("at {}", pose_text(to)))
            }
        }
    }

    fn fault(&mut self, f: &Fault) -> StepResult {
        if let Fault::EngineSlow { factor, queue } = f {
            let (tx, rx) = drop_oldest(*queue);
            self.slow = Some(SlowEngine {
                factor: *factor,
                tx,
                rx,
                free_at: self.clock,
            });
            return Ok(format!(
                "engine needs {factor} frame periods per frame, queue of {queue}"
            ));
        }
        if let Fault::EngineNormal = f {
            if let Some(slow) = self.slow.take() {
                let mut rest = Vec::new();
                while let Some((frame, _)) = slow.rx.try_recv() {
                    rest.push(frame);
                }
                let n = rest.len();
                for frame in rest {
                    self.process(frame)?;
                }
                return Ok(format!("engine at full speed; {n} queued frames processed"));
            }
            return Ok("engine at full speed".into());
        }
        let rig = self.rig_or_connect()?;
        let mock = || {
            rig.mock.clone().ok_or(ScriptError::Unsupported {
                what: "camera faults need the simulated camera".into(),
            })
        };
        let msg = match f {
            Fault::CameraDrop(n) => {
                mock()?.drop_frames(*n);
                format!("the next {n} frames are lost")
            }
            Fault::CameraCorrupt(n) => {
                let m = mock()?;
                for _ in 0..*n {
                    m.corrupt_next();
                }
                format!("the next {n} frames arrive truncated")
            }
            Fault::CameraHang(feature) => {
                let gate = mock()?.hang_on(*feature);
                rig.hangs.push(gate);
                format!("calls on {feature} hang")
            }
            Fault::CameraRelease => {
                rig.hangs.clear();
                "hung calls released".into()
            }
            Fault::CameraDisconnect => {
                mock()?.disconnect();
                "the camera bus jams".into()
            }
            Fault::LightSilent | Fault::LightTalk | Fault::LightUnplug => {
                match rig.light.inner_mut() {
                    #[cfg(unix)]
                    LightLink::Pty { mock, .. } => match f {
                        Fault::LightSilent => mock.set_silent(true),
                        Fault::LightTalk => mock.set_silent(false),
                        _ => mock.unplug(),
                    },
                    _ => {
                        return Err(StepFailure::Error(ScriptError::Unsupported {
                            what: "light faults need the simulated light controller".into(),
                        }))
                    }
                }
                match f {
                    Fault::LightSilent => "the light controller stops answering",
                    Fault::LightTalk => "the light controller answers again",
                    _ => "the light controller's cable is pulled",
                }
                .into()
            }
            Fault::LightCorrupt(p) => {
                rig.set_light_plan(|plan| {
                    plan.to_device.corrupt = *p;
                    plan.to_host.corrupt = *p;
                })?;
                format!("{p} of the serial bytes are corrupted, both ways")
            }
            Fault::LightClean => {
                rig.set_light_plan(|plan| {
                    plan.to_device = Default::default();
                    plan.to_host = Default::default();
                })?;
                "serial line clean".into()
            }
            Fault::EngineSlow { .. } | Fault::EngineNormal => unreachable!("handled above"),
        };
        Ok(msg)
    }

    // ---- expectations -----------------------------------------------------------------------

    fn expect(&mut self, e: &Expectation) -> StepResult {
        let check = |what: String, v: f64, c: &Compare| -> StepResult {
            if c.holds(v) {
                Ok(format!("{what} = {v}"))
            } else {
                Err(StepFailure::Expectation(format!(
                    "{what} = {v}, expected {c}"
                )))
            }
        };
        match e {
            Expectation::Histogram(ch, stat, c) => {
                let h = self.histogram.as_ref().ok_or_else(|| {
                    StepFailure::Expectation("no frame yet: wait for frames first".into())
                })?;
                let i = match ch {
                    Channel::Red => 0,
                    Channel::Green => 1,
                    Channel::Blue => 2,
                };
                let s = h.stats(i);
                let px = h.pixels.max(1) as f64;
                let v = match stat {
                    HistStat::Mean => s.mean,
                    HistStat::Std => s.std,
                    HistStat::Min => s.min as f64,
                    HistStat::Max => s.max as f64,
                    HistStat::Saturated => s.saturated as f64 / px,
                    HistStat::NearSaturated => s.near_saturated as f64 / px,
                };
                check(format!("{ch:?} {stat:?}").to_lowercase(), v, c)
            }
            Expectation::Feature {
                feature,
                raw,
                compare,
            } => {
                let cam = &mut self.rig_or_connect()?.camera;
                if *raw {
                    let v = cam.get_raw(*feature)? as f64;
                    return check(format!("{feature} raw"), v, compare);
                }
                let info = cam.feature_info(*feature)?;
                let v = cam.get_absolute(*feature)?;
                let (v, unit) = match TypedValue::display_unit(*feature, &info) {
                    TypedUnit::Time(f) => (v / f, "ms"),
                    TypedUnit::Absolute(u) => (v, u.symbol()),
                    _ => (v, ""),
                };
                let what = match unit {
                    "" => feature.to_string(),
                    u => format!("{feature} ({u})"),
                };
                check(what, v, compare)
            }
            Expectation::CameraConnected(want) => {
                let known = self.camera_lost.clone();
                let rig = self.rig_or_connect()?;
                let lost = known.or_else(|| rig.camera.needs_reconnect().map(str::to_string));
                match (want, lost) {
                    (true, None) => Ok("camera connected".into()),
                    (false, Some(r)) => Ok(format!("camera lost: {r}")),
                    (true, Some(r)) => Err(StepFailure::Expectation(format!("camera lost: {r}"))),
                    (false, None) => Err(StepFailure::Expectation("camera still connected".into())),
                }
            }
            Expectation::LightLevel(s, c) => {
                let levels = self.rig_or_connect()?.light.get()?;
                check(format!("light {s}"), levels[*s] as f64, c)
            }
            Expectation::LightKnown(want) => {
                let rig = self.rig_or_connect()?;
                let belief = rig.light.believed();
                let text = belief
                    .as_ref()
                    .map_or("unknown".to_string(), |l| format!("{:?}", l.as_slice()));
                if belief.is_some() == *want {
                    Ok(format!("host believes the lights are at {text}"))
                } else {
                    Err(StepFailure::Expectation(format!(
                        "host believes the lights are at {text}"
                    )))
                }
            }
            Expectation::Tracking(word) => {
                let r = self.last_report.as_ref().ok_or_else(|| {
                    StepFailure::Expectation(
                        "no frame processed yet (scan start, then wait)".into(),
                    )
                })?;
                let ok = match word {
                    TrackingWord::Ok => r.status == TrackStatus::Ok,
                    TrackingWord::Weak => r.status == TrackStatus::Weak,
                    TrackingWord::Lost => r.status == TrackStatus::Lost,
                    TrackingWord::Tracked => r.status.is_tracked(),
                };
                let text = format!(
                    "tracking {:?} ({} inliers, {} trackers)",
                    r.status, r.inliers, r.alive
                );
                if ok {
                    Ok(text)
                } else {
                    Err(StepFailure::Expectation(text))
                }
            }
            Expectation::Counter(counter, c) => {
                let stats = self.rig_or_connect()?.camera.stats();
                let retries = self.rig.as_ref().map_or(0, |r| r.light.retries());
                let v = match counter {
                    Counter::Frames => self.counters.frames,
                    Counter::Processed => self.scan_counters().processed,
                    Counter::Lost => self.scan_counters().lost,
                    Counter::Dropped => stats.dropped,
                    Counter::Corrupt => stats.corrupt,
                    Counter::Rejected => self.counters.rejected,
                    Counter::QueueDropped => self.counters.queue_dropped,
                    Counter::QueuePeak => self.counters.queue_peak,
                    Counter::Reconnects => stats.reconnects,
                    Counter::LightRetries => retries,
                    Counter::Checkpoints => self.scan.checkpoints,
                };
                check(format!("{counter:?}").to_lowercase(), v as f64, c)
            }
            Expectation::Mosaic(m, c) => {
                let canvas = self
                    .canvas()
                    .ok_or_else(|| StepFailure::Expectation("no mosaic".into()))?;
                let b = canvas.bounds();
                let v = match m {
                    MosaicMeasure::Coverage => canvas.covered_pixels() as f64,
                    MosaicMeasure::Width => b.map_or(0, |b| b.width()) as f64,
                    MosaicMeasure::Height => b.map_or(0, |b| b.height()) as f64,
                    MosaicMeasure::Tiles => canvas.tile_count() as f64,
                };
                check(format!("mosaic {m:?}").to_lowercase(), v, c)
            }
            Expectation::PoseError(k, c) => {
                let s = &self.scan;
                if s.err_count == 0 {
                    return Err(StepFailure::Expectation(
                        "no pose error: needs a scan on the simulated scanner".into(),
                    ));
                }
                let v = match k {
                    PoseErrorKind::Rms => (s.err_sum2 / s.err_count as f64).sqrt(),
                    PoseErrorKind::Max => s.err_max,
                    PoseErrorKind::Final => s.err_last,
                };
                check(format!("pose error {k:?} (px)").to_lowercase(), v, c)
            }
            Expectation::Calibration(m, c) => {
                let r = self.calibration.as_ref().ok_or_else(|| {
                    StepFailure::Expectation(
                        "no calibration yet: run `calibrate white` first".into(),
                    )
                })?;
                let missing =
                    |what: &str| StepFailure::Expectation(format!("the calibration has no {what}"));
                let v = match m {
                    CalibrationMeasure::Nonuniformity => r.nonuniformity,
                    CalibrationMeasure::FlatRms => r.flat_rms,
                    CalibrationMeasure::WbRed => r.wb_residual[0],
                    CalibrationMeasure::WbBlue => r.wb_residual[2],
                    CalibrationMeasure::Snapshots => r.snapshots as f64,
                    CalibrationMeasure::Gain => r.gain.ok_or_else(|| missing("gain"))? as f64,
                    CalibrationMeasure::LightLevel => {
                        r.light_level.ok_or_else(|| missing("light level"))? as f64
                    }
                    CalibrationMeasure::ExposureMs => {
                        1e3 * r.exposure_s.ok_or_else(|| missing("absolute shutter"))?
                    }
                    CalibrationMeasure::BoundMs => {
                        1e3 * r.bound_s.ok_or_else(|| missing("exposure bound"))?
                    }
                };
                check(format!("calibration {}", m.name()), v, c)
            }
            Expectation::Frame(m, c) => {
                let (w, h) = self.last_size;
                if self.last_rgb.is_empty() {
                    return Err(StepFailure::Expectation(
                        "no frame yet: wait for frames first".into(),
                    ));
                }
                let v = match m {
                    FrameMeasure::Flatness => {
                        flatness(&self.last_rgb, w as usize, h as usize, 16, w as usize / 10)
                    }
                    FrameMeasure::Sharpness(area) => {
                        let luma = crate::imaging::sharpness::Luma::from_rgb(&self.last_rgb, w, h)
                            .map_err(|e| StepFailure::Expectation(e.to_string()))?;
                        let r = crate::imaging::sharpness::FocusReport::measure(&luma);
                        area.map_or_else(|| r.mean(), |i| r.figure(i))
                    }
                    FrameMeasure::ChannelSpread => {
                        let h = self.histogram.as_ref().ok_or_else(|| {
                            StepFailure::Expectation("no frame yet: wait for frames first".into())
                        })?;
                        let means = [h.stats(0).mean, h.stats(1).mean, h.stats(2).mean];
                        let max = means.iter().copied().fold(f64::MIN, f64::max);
                        let min = means.iter().copied().fold(f64::MAX, f64::min);
                        max - min
                    }
                };
                check(format!("frame {}", m.name()), v, c)
            }
            Expectation::FrameSize(w, h) => {
                if self.last_rgb.is_empty() {
                    return Err(StepFailure::Expectation(
                        "no frame yet: wait for frames first".into(),
                    ));
                }
                let (fw, fh) = self.last_size;
                if (fw, fh) == (*w, *h) {
                    Ok(format!("frame size {fw}x{fh}"))
                } else {
                    Err(StepFailure::Expectation(format!(
                        "frame size {fw}x{fh}, expected {w}x{h}"
                    )))
                }
            }
            Expectation::Reacquired => match self.last_reacquisition() {
                Some(r) if r.inliers > 0 => Ok(format!(
                    "re-acquired at {} (shift {:?}, {} inliers, overlap {:.2})",
                    pose_text(r.pose),
                    r.shift,
                    r.inliers,
                    r.overlap
                )),
                Some(r) => Err(StepFailure::Expectation(format!(
                    "only a whole-pixel re-acquisition at {} (fine registration failed)",
                    pose_text(r.pose)
                ))),
                None => Err(StepFailure::Expectation(
                    "no re-acquisition against the mosaic".into(),
                )),
            },
        }
    }
}

impl Drop for Runner {
    fn drop(&mut self) {
        self.finish_scan();
    }
}

/// [`ScriptError::Interrupted`] once `flag` holds a signal's number.
pub(super) fn cancelled_by(flag: Option<&AtomicUsize>) -> Result<(), ScriptError> {
    match flag.map_or(0, |f| f.load(Ordering::SeqCst)) {
        0 => Ok(()),
        signal => Err(ScriptError::Interrupted { signal }),
    }
}

pub(super) enum Waited {
    Frame(Frame),
    Corrupt,
    Lost(String),
    Timeout,
}

/// Waits for a frame or the camera event that replaces it.
pub(super) fn wait_frame(camera: &CameraHandle, deadline: Instant) -> Waited {
    let stream = camera.stream();
    loop {
        match stream.recv_timeout(Duration::from_millis(10)) {
            Ok(f) => return Waited::Frame(f),
            Err(crate::stream::RecvError::Closed) => {
                return Waited::Lost("frame queue closed".into())
            }
            Err(crate::stream::RecvError::Timeout) => {}
        }
        while let Ok(ev) = camera.events().try_recv() {
            match ev {
                CameraEvent::Corrupt(e) => {
                    tracing::info!("{e}");
                    return Waited::Corrupt;
                }
                CameraEvent::Lost(e) | CameraEvent::Hung(e) => return Waited::Lost(e.to_string()),
                CameraEvent::Reconnected => {}
            }
        }
        if Instant::now() >= deadline {
            return Waited::Timeout;
        }
    }
}

/// Worst channel's RMS deviation of `cell`x`cell` block means from their mean, relative to it,
/// over packed RGB skipping `border` pixels on every side: 0 for a perfectly flat white frame;
/// vignetting and uneven light raise it.
pub fn flatness(rgb: &[u8], w: usize, h: usize, cell: usize, border: usize) -> f64 {
    let cell = cell.max(1);
    let (x0, y0) = (border.min(w), border.min(h));
    let (bw, bh) = (
        w.saturating_sub(2 * x0) / cell,
        h.saturating_sub(2 * y0) / cell,
    );
    if bw == 0 || bh == 0 || rgb.len() < 3 * w * h {
        return 0.0;
    }
    let mut worst = 0.0f64;
    let mut means = vec![0.0f64; bw * bh];
    for c in 0..3 {
        for by in 0..bh {
            for bx in 0..bw {
                let mut sum = 0u64;
                for y in y0 + by * cell..y0 + (by + 1) * cell {
                    let row =
                        &rgb[3 * (y * w + x0 + bx * cell)..3 * (y * w + x0 + (bx + 1) * cell)];
                    sum += row
                        .iter()
                        .skip(c)
                        .step_by(3)
                        .map(|&v| v as u64)
                        .sum::<u64>();
                }
                means[by * bw + bx] = sum as f64 / (cell * cell) as f64;
            }
        }
        let m = means.iter().sum::<f64>() / means.len() as f64;
        if m <= 0.0 {
            continue;
        }
        let rms =
            (means.iter().map(|v| (v / m - 1.0).powi(2)).sum::<f64>() / means.len() as f64).sqrt();
        worst = worst.max(rms);
    }
    worst
}

/// An absolute read-back in the feature's display unit (`5 ms`, `6 dB`).
fn display_text(feature: Feature, info: &FeatureInfo, v: f64) -> String {
    match TypedValue::display_unit(feature, info) {
        TypedUnit::Time(f) => format!("{} ms", format_number(v / f)),
        TypedUnit::Absolute(u) => format!("{} {}", format_number(v), u.symbol())
            .trim_end()
            .to_string(),
        _ => format_number(v),
    }
}

fn pose_text(p: Pose) -> String {
    format!("({:.1}, {:.1}, {:.2} deg)", p.x, p.y, p.theta.to_degrees())
}

fn levels_text(l: &SegmentLevels) -> String {
    l.iter()
        .map(|(s, v)| format!("{s} {v}"))
        .collect::<Vec<_>>()
        .join(", ")
}
