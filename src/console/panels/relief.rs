//! The relief capture in the console (issue 17, stop and go; key `d`): while it is open, every
//! rest of the scanner after a move is a place: the still detector sees the scanner rest in the
//! tapped frames, each light of the set is switched on alone for one frame, the operator's
//! lights are put back, and the console beeps and flags the set. Each set is solved on a thread
//! (photometric stereo, Frankot-Chellappa) and saved in the sessions folder as `relief-N/`
//! (albedo, height, normals and shaded 16-bit PNGs with px/mm, `relief.toml`); the last one is
//! shown here as albedo, shaded relief or normals.
//!
//! The lights' flat fields and positions come from the active calibration profile's directional
//! step; without one, the white target's frames are taken here first (`w`: the simulated scanner
//! is put on a white paper stack, [`super::white_target`]), kept for this console only.
//!
//! Frames and lights stay in step as the blocking captures do ([`crate::scanner::relief`]): a
//! switch is a device job that answers with the sequence number of the last frame the camera
//! had delivered, and only later frames go to the capture (which discards one more, the frame
//! that may have been exposing during the switch). Mosaicking pauses for the set's own frames
//! (a frame under one segment must not be pasted) and resumes after it. The steering keys of
//! the simulated scanner work here, so that it can be moved between sets.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use crossbeam_channel::Receiver;
use crossterm::event::{KeyCode, KeyEvent};
use ratatui::buffer::Buffer;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Style};
use ratatui::text::Line;
use ratatui::widgets::{Block, Borders, Clear, Paragraph, Widget};

use crate::device::light::{Segment, SegmentLevels};
use crate::scanner::relief::{
    capture_strobed_from, export_maps, export_strobed, solve_set, strobed_relief, CaptureOptions,
    LightCalibration, Progress, ReliefSet, SetCapture, SetLight, Want,
};

use super::super::action::{default_binding, Action, Focus};
use super::super::app::{DeviceJob, Done};
use super::super::component::{Component, Overlay, OverlayHost, OverlayOutcome};
use super::super::devices::Rig;
use super::super::halfblock::{HalfBlock, ImageRef, Viewport};
use super::super::state::ConsoleState;
use super::white_target::WhiteTarget;

/// White frames averaged per light when the white target is taken here.
const WHITE_FRAMES: usize = 4;
/// Frames of a strobed run while moving: three cycles of the strobe's eight patterns (0.8 s at
/// 30 fr/s); the simulated scanner glides this many pixels a frame meanwhile.
const STROBE_FRAMES: usize = 24;
const GLIDE_PX: f64 = 2.0;

/// The frames of a strobed run (luma planes with their pattern's light, frame size), or why not.
type StrobedRun = Result<(Vec<(SetLight, Vec<f32>)>, usize, usize), String>;
type StrobedSlot = Arc<Mutex<Option<StrobedRun>>>;

/// Which map of the last set is shown.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MapView {
    Albedo,
    Shaded,
    Normals,
}

impl MapView {
    fn label(self) -> &'static str {
        match self {
            MapView::Albedo => "albedo",
            MapView::Shaded => "shaded relief",
            MapView::Normals => "normals",
        }
    }

    fn next(self) -> MapView {
        match self {
            MapView::Albedo => MapView::Shaded,
            MapView::Shaded => MapView::Normals,
            MapView::Normals => MapView::Albedo,
        }
    }
}

/// A solved set, as the overlay shows it.
struct Solved {
    number: usize,
    width: u32,
    height: u32,
    /// Packed RGB8 of each view.
    albedo: Vec<u8>,
    shaded: Vec<u8>,
    normals: Vec<u8>,
    saved: Result<PathBuf, String>,
}

/// What the overlay is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// Reading the active profile's light calibration.
    Loading,
    /// No light calibration: waits for `w` (the white target under the head).
    NeedWhite,
    /// The white target's frames per light.
    White,
    /// Stop and go: sets at each rest.
    Series,
}

/// The light calibration in use and where it came from.
struct Lights {
    lights: Vec<LightCalibration>,
    /// The level each light was calibrated at (the sets are taken at it).
    level: u8,
    from: String,
}

type SwitchSlot = Arc<Mutex<Option<Result<Option<u64>, String>>>>;

/// The overlay.
pub struct ReliefOverlay {
    sessions: PathBuf,
    profiles: Option<PathBuf>,
    phase: Phase,
    started: bool,
    loading: Option<Receiver<Result<Option<Lights>, String>>>,
    lights: Option<Lights>,
    /// The white capture's result being computed (flat fields, fitted light positions).
    fitting: Option<Receiver<Result<Vec<LightCalibration>, String>>>,
    capture: Option<SetCapture>,
    /// The light job of the last switch: its answer is the last frame number before it.
    switch: Option<SwitchSlot>,
    /// Frames numbered up to this were delivered before the last switch.
    boundary: Option<u64>,
    /// The operator's lights: the reference light of the sets, put back on close.
    operator: SegmentLevels,
    /// Mosaicking was on when this set's own frames began (it resumes after them).
    paused_mosaicking: bool,
    options: CaptureOptions,
    sets: usize,
    solving: Vec<Receiver<Solved>>,
    shown: Option<Solved>,
    view: MapView,
    white: WhiteTarget,
    status: Option<String>,
    problem: Option<String>,
    half: HalfBlock,
    /// A strobed run out on the devices.
    strobed: Option<StrobedSlot>,
}

impl ReliefOverlay {
    /// The capture, its sets saved under `sessions`, the light calibration from the active
    /// profile in `profiles` (if any).
    pub fn new(sessions: &Path, profiles: Option<&Path>) -> Self {
        ReliefOverlay {
            sessions: sessions.to_path_buf(),
            profiles: profiles.map(Path::to_path_buf),
            phase: Phase::Loading,
            started: false,
            loading: None,
            lights: None,
            fitting: None,
            capture: None,
            switch: None,
            boundary: None,
            operator: SegmentLevels::OFF,
            paused_mosaicking: false,
            options: CaptureOptions {
                // The console waits for the operator as long as it takes.
                max_wait_frames: u32::MAX,
                still_frames: 4,
                ..CaptureOptions::default()
            },
            sets: 0,
            solving: Vec::new(),
            shown: None,
            view: MapView::Shaded,
            white: WhiteTarget::default(),
            status: None,
            problem: None,
            half: HalfBlock::new(),
            strobed: None,
        }
    }

    /// Sets taken so far.
    pub fn sets(&self) -> usize {
        self.sets
    }

    /// The folder of the last solved set, once saved.
    pub fn saved(&self) -> Option<&Path> {
        self.shown
            .as_ref()
            .and_then(|s| s.saved.as_ref().ok())
            .map(|p| p.as_path())
    }

    fn begin(&mut self, host: &mut OverlayHost<'_>) {
        self.started = true;
        // The operator's lights are the sets' reference light; with every light off, the all-on
        // light of the capture (the still detector needs a lit sheet).
        // What the controller last reported (the panel may not have been redrawn since).
        self.operator = host
            .rig
            .store
            .snapshot()
            .light_levels()
            .unwrap_or(host.state.light.levels);
        if self.operator == SegmentLevels::OFF {
            self.operator = self.options.levels(crate::scanner::relief::SetLight::AllOn);
        }
        let profiles = self.profiles.clone();
        let (tx, rx) = crossbeam_channel::bounded(1);
        let spawned = std::thread::Builder::new()
            .name("relief-profile".into())
            .spawn(move || {
                let _ = tx.send(load_lights(profiles.as_deref()));
            });
        match spawned {
            Ok(_) => self.loading = Some(rx),
            Err(e) => {
                self.problem = Some(format!("cannot read the profile: {e}"));
                self.phase = Phase::NeedWhite;
            }
        }
    }

    /// Starts the next set of the series (after a move, unless it is the first).
    fn next_set(&mut self, host: &mut OverlayHost<'_>, require_move: bool) {
        let mut capture = SetCapture::at_rest(&self.options, self.operator, require_move);
        let first = capture.begin();
        self.capture = Some(capture);
        self.phase = Phase::Series;
        self.switch_lights(host, first);
    }

    /// The white target under each light: once it is under the head (the simulated one is
    /// put there; a real one the operator has placed), each light alone.
    fn start_white(&mut self, host: &mut OverlayHost<'_>) {
        self.abort(host);
        if let Err(e) = self.white.begin(host, "relief-white-paper") {
            self.problem = Some(e);
            return;
        }
        self.phase = Phase::White;
        self.problem = None;
    }

    /// The white capture, once the target is in place (frames of the sheet still in flight are
    /// behind the first switch's boundary).
    fn white_in_place(&mut self, host: &mut OverlayHost<'_>) {
        let mut capture = SetCapture::white(&self.options, WHITE_FRAMES);
        let first = capture.begin();
        self.capture = Some(capture);
        self.switch_lights(host, first);
    }

    /// A light switch as a device job; frames are held back until it answers.
    fn switch_lights(&mut self, host: &mut OverlayHost<'_>, levels: SegmentLevels) {
        let slot: SwitchSlot = Arc::new(Mutex::new(None));
        let answer = slot.clone();
        let job: DeviceJob = Box::new(move |rig: &mut Rig| -> Done {
            use crate::device::light::LightController;
            let result = rig
                .light
                .set_all(levels)
                .map(|_| rig.camera.stats().last_sequence)
                .map_err(|e| e.to_string());
            *answer.lock().unwrap_or_else(|e| e.into_inner()) = Some(result);
            Box::new(|_| {})
        });
        host.device("relief: lights", job);
        self.switch = Some(slot);
    }

    /// Stops the capture in progress: the operator's lights back, mosaicking resumed.
    fn abort(&mut self, host: &mut OverlayHost<'_>) {
        if self.capture.take().is_some() {
            let levels = self.operator;
            self.switch_lights(host, levels);
            self.switch = None;
        }
        self.resume(host);
    }

    fn resume(&mut self, host: &mut OverlayHost<'_>) {
        if std::mem::take(&mut self.paused_mosaicking) {
            if let Some(e) = host.engine {
                e.set_mosaicking(true);
            }
            host.state.mosaicking = true;
        }
    }

    /// One frame into the capture, if one is due.
    fn feed(&mut self, host: &mut OverlayHost<'_>) {
        if let Some(slot) = &self.switch {
            let answer = slot.lock().unwrap_or_else(|e| e.into_inner()).take();
            match answer {
                None => return,
                Some(Ok(seq)) => {
                    self.boundary = seq;
                    self.switch = None;
                }
                Some(Err(e)) => {
                    self.switch = None;
                    self.problem = Some(format!("the lights refused: {e}"));
                    self.abort(host);
                    return;
                }
            }
        }
        let Some(engine) = host.engine else {
            return;
        };
        let Some(frame) = engine.tapped_frame() else {
            return;
        };
        if self.boundary.is_some_and(|b| frame.sequence <= b) {
            return;
        }
        let Some(capture) = self.capture.as_mut() else {
            return;
        };
        let before = capture.progress();
        match capture.push(&frame) {
            Ok(Want::Frame) => {}
            Ok(Want::Lights(levels)) => {
                // The set's own frames begin: nothing lit by one segment goes into the mosaic.
                if self.phase == Phase::Series
                    && matches!(before, Progress::WaitingForRest { .. })
                    && host.state.mosaicking
                {
                    if let Some(e) = host.engine {
                        e.set_mosaicking(false);
                    }
                    host.state.mosaicking = false;
                    self.paused_mosaicking = true;
                }
                self.switch_lights(host, levels);
            }
            Ok(Want::Done) => self.finished(host),
            Err(e) => {
                self.problem = Some(format!("{e}: hold the scanner still during the set"));
                self.capture = None;
                let levels = self.operator;
                self.switch_lights(host, levels);
                self.resume(host);
                if self.phase == Phase::Series {
                    // The same place again, once it rests.
                    let mut capture = SetCapture::at_rest(&self.options, self.operator, false);
                    let first = capture.begin();
                    self.capture = Some(capture);
                    self.switch_lights(host, first);
                } else {
                    self.white.end(host);
                    self.phase = Phase::NeedWhite;
                }
            }
        }
    }

    /// A capture ended well.
    fn finished(&mut self, host: &mut OverlayHost<'_>) {
        let Some(capture) = self.capture.take() else {
            return;
        };
        self.resume(host);
        match self.phase {
            Phase::White => {
                self.white.end(host);
                let (tx, rx) = crossbeam_channel::bounded(1);
                let spawned = std::thread::Builder::new()
                    .name("relief-white".into())
                    .spawn(move || {
                        let _ = tx.send(capture.into_white(None).map_err(|e| e.to_string()));
                    });
                match spawned {
                    Ok(_) => self.fitting = Some(rx),
                    Err(e) => self.problem = Some(format!("cannot fit the lights: {e}")),
                }
                self.status = Some("fitting the lights to the white frames...".into());
            }
            _ => {
                let set = match capture.into_set() {
                    Ok(s) => s,
                    Err(e) => {
                        self.problem = Some(e.to_string());
                        return;
                    }
                };
                self.sets += 1;
                host.state.bell = true;
                host.state.info(format!(
                    "relief set {} taken ({} frames, {} in the set): move to the next place",
                    self.sets, set.frames_used, set.frames_in_set
                ));
                self.solve(set, host.state.px_per_mm);
                self.next_set(host, true);
            }
        }
    }

    fn solve(&mut self, set: ReliefSet, px_per_mm: f64) {
        let Some(lights) = self.lights.as_ref().map(|l| l.lights.clone()) else {
            return;
        };
        let number = self.sets;
        let sessions = self.sessions.clone();
        let (tx, rx) = crossbeam_channel::bounded(1);
        let spawned = std::thread::Builder::new()
            .name("relief-solve".into())
            .spawn(move || {
                let _ = tx.send(solve_and_save(&set, &lights, &sessions, number, px_per_mm));
            });
        match spawned {
            Ok(_) => self.solving.push(rx),
            Err(e) => self.problem = Some(format!("cannot solve the set: {e}")),
        }
    }

    /// A strobed run while moving (`m`): the engine lends its frames, and a device job stops
    /// the stream, arms the strobe (all-on between directional patterns), starts the stream
    /// again (its first exposure is the strobe's first step) and takes [`STROBE_FRAMES`] frames,
    /// each lit by its pattern, while the scanner moves (the simulated one glides), then disarms
    /// the strobe and puts the operator's lights back. Registered and solved on a thread.
    fn start_strobed(&mut self, host: &mut OverlayHost<'_>) {
        let Some(engine) = host.engine else {
            return;
        };
        self.abort(host);
        if host.state.mosaicking {
            engine.set_mosaicking(false);
            host.state.mosaicking = false;
            self.paused_mosaicking = true;
        }
        engine.lend_frames(true);
        let slot: StrobedSlot = Arc::new(Mutex::new(None));
        let answer = slot.clone();
        let options = self.options.clone();
        let operator = self.operator;
        let job: DeviceJob = Box::new(move |rig: &mut Rig| -> Done {
            let result = strobed_run(rig, &options, operator);
            *answer.lock().unwrap_or_else(|e| e.into_inner()) = Some(result);
            Box::new(|_| {})
        });
        host.device("relief: strobed run", job);
        self.strobed = Some(slot);
    }

    /// The strobed run's frames are back: the engine gets its frames again, the set is solved.
    fn strobed_done(&mut self, host: &mut OverlayHost<'_>, run: StrobedRun) {
        if let Some(e) = host.engine {
            e.lend_frames(false);
        }
        self.resume(host);
        match run {
            Ok((frames, w, h)) => {
                self.sets += 1;
                host.state.bell = true;
                host.state.info(format!(
                    "relief set {} taken while moving ({} strobed frames)",
                    self.sets,
                    frames.len()
                ));
                if let Some(lights) = self.lights.as_ref().map(|l| l.lights.clone()) {
                    let (number, sessions, px_per_mm) =
                        (self.sets, self.sessions.clone(), host.state.px_per_mm);
                    let (tx, rx) = crossbeam_channel::bounded(1);
                    let spawned = std::thread::Builder::new()
                        .name("relief-strobed".into())
                        .spawn(move || {
                            let solved = match strobed_relief(&frames, w, h, &lights) {
                                Ok((maps, mosaics, canvas)) => {
                                    let mut solved = save(&maps, &sessions, number, px_per_mm);
                                    // Each light's mosaic of the run beside the maps.
                                    if let Ok(dir) = &solved.saved {
                                        if let Err(e) =
                                            export_strobed(&mosaics, &canvas, dir, px_per_mm)
                                        {
                                            solved.saved = Err(e.to_string());
                                        }
                                    }
                                    solved
                                }
                                Err(e) => failed(number, e.to_string()),
                            };
                            let _ = tx.send(solved);
                        });
                    match spawned {
                        Ok(_) => self.solving.push(rx),
                        Err(e) => self.problem = Some(format!("cannot solve the set: {e}")),
                    }
                }
            }
            Err(e) => self.problem = Some(format!("strobed run: {e}")),
        }
        self.next_set(host, true);
    }

    fn progress_line(&self) -> String {
        if self.strobed.is_some() {
            return format!(
                "strobed run: {STROBE_FRAMES} frames while the scanner moves steadily..."
            );
        }
        match self.phase {
            Phase::Loading => "reading the calibration profile...".into(),
            Phase::NeedWhite => {
                "no light calibration: put the white target under the head, then w".into()
            }
            Phase::White | Phase::Series => {
                if self.white.building() {
                    return "putting the white paper under the simulated scanner...".into();
                }
                match self.capture.as_ref().map(SetCapture::progress) {
                    None => "fitting the lights...".into(),
                    Some(Progress::WaitingForMove) => {
                        format!("set {} taken: move to the next place", self.sets)
                    }
                    Some(Progress::WaitingForRest { .. }) => {
                        format!("set {}: hold the scanner still", self.sets + 1)
                    }
                    Some(Progress::Light {
                        segment,
                        index,
                        of,
                        frame,
                        frames,
                    }) => {
                        if frames > 1 {
                            format!(
                                "white target: light {} of {of} ({}): frame {} of {frames}",
                                index + 1,
                                segment.name(),
                                frame + 1
                            )
                        } else {
                            format!(
                                "set {}: light {} of {of} ({}) alone",
                                self.sets + 1,
                                index + 1,
                                segment.name()
                            )
                        }
                    }
                    Some(Progress::Checking) => {
                        format!("set {}: checking for movement", self.sets + 1)
                    }
                    Some(Progress::Done) => "done".into(),
                }
            }
        }
    }

    fn close(&mut self, host: &mut OverlayHost<'_>) {
        self.abort(host);
        self.white.end(host);
        if let Some(e) = host.engine {
            e.set_frame_tap(false);
            // A strobed run's frames handed back, should its answer not have been read yet.
            e.lend_frames(false);
        }
        // The operator's lights, whatever was switched last.
        let levels = self.operator;
        self.switch_lights(host, levels);
        self.switch = None;
    }
}

/// The active profile's light calibration (`None`: no profile, or one without the directional
/// step).
fn load_lights(profiles: Option<&Path>) -> Result<Option<Lights>, String> {
    let Some(dir) = profiles else {
        return Ok(None);
    };
    let Some(path) = crate::calibration::profile::active(dir) else {
        return Ok(None);
    };
    let profile = crate::calibration::CalibrationProfile::load(&path)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    let lights = LightCalibration::from_profile(&profile);
    let level = profile.directional.first().map(|l| l.level);
    Ok(level.map(|level| Lights {
        lights,
        level,
        from: format!("profile {}", path.display()),
    }))
}

/// A solved set that could not be solved or saved.
fn failed(number: usize, why: String) -> Solved {
    Solved {
        number,
        width: 0,
        height: 0,
        albedo: Vec::new(),
        shaded: Vec::new(),
        normals: Vec::new(),
        saved: Err(why),
    }
}

/// The device side of a strobed run (see [`ReliefOverlay::start_strobed`]).
fn strobed_run(rig: &mut Rig, options: &CaptureOptions, operator: SegmentLevels) -> StrobedRun {
    use crate::device::light::LightController;
    let timeout = options.frame_timeout;
    rig.camera.stop().map_err(|e| e.to_string())?;
    // Frames exposed before the strobe was armed.
    while rig.camera.stream().try_recv().is_some() {}
    let mock = rig.mock.clone();
    if let Some(c) = &mock {
        // The simulated operator glides to the right while the run lasts.
        let p0 = rig
            .camera
            .stats()
            .last_sequence
            .and_then(|s| c.true_pose(s))
            .unwrap_or(rig.home);
        let mut k0 = None;
        c.set_path(Box::new(move |k| {
            let k0 = *k0.get_or_insert(k);
            crate::geometry::Pose::new(p0.x + GLIDE_PX * (k - k0) as f64, p0.y, p0.theta)
        }));
    }
    let camera = &mut rig.camera;
    let mut started = false;
    let frames = capture_strobed_from(
        || {
            if !started {
                started = true;
                camera.start()?;
            }
            camera.next_frame(timeout)
        },
        &mut rig.light,
        options,
        STROBE_FRAMES,
    );
    if !rig.camera.is_streaming() {
        // Armed but never started (the strobe failed): the live view needs its stream.
        let _ = rig.camera.start();
    }
    if let Some(c) = &mock {
        // Back to key steering, where the glide ended.
        c.steer(0.0, 0.0, 0.0);
    }
    let restored = rig.light.set_all(operator).map_err(|e| e.to_string());
    let frames = frames.map_err(|e| e.to_string())?;
    restored?;
    let (w, h) = rig
        .camera
        .current_mode()
        .map(|m| (m.width as usize, m.height as usize))
        .map_err(|e| e.to_string())?;
    Ok((frames, w, h))
}

/// Solves a set and saves its maps in a new `relief-N/` of `sessions`.
fn solve_and_save(
    set: &ReliefSet,
    lights: &[LightCalibration],
    sessions: &Path,
    number: usize,
    px_per_mm: f64,
) -> Solved {
    match solve_set(set, lights) {
        Ok(maps) => save(&maps, sessions, number, px_per_mm),
        Err(e) => failed(number, e.to_string()),
    }
}

/// Saves solved maps in a new `relief-N/` of `sessions`, and what the overlay shows of them.
fn save(
    maps: &crate::scanner::relief::ReliefMaps,
    sessions: &Path,
    number: usize,
    px_per_mm: f64,
) -> Solved {
    let gray = |v: &[f32]| -> Vec<u8> {
        v.iter()
            .flat_map(|&x| {
                let g = (x.clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
                [g, g, g]
            })
            .collect()
    };
    let saved = crate::console::session::create_numbered_dir(sessions, "relief")
        .map_err(|e| e.to_string())
        .and_then(|dir| {
            export_maps(maps, &dir, px_per_mm)
                .map(|_| dir)
                .map_err(|e| e.to_string())
        });
    Solved {
        number,
        width: maps.width as u32,
        height: maps.height as u32,
        albedo: gray(&maps.albedo),
        shaded: gray(&crate::relief::view::shaded(&maps.normals)),
        normals: crate::relief::view::normals_rgb8(&maps.normals),
        saved,
    }
}

impl Component for ReliefOverlay {
    fn draw(&mut self, state: &ConsoleState, area: Rect, buf: &mut Buffer) {
        Clear.render(area, buf);
        let block = Block::default()
            .borders(Borders::ALL)
            .title("relief capture (directional light): stop and go")
            .title_bottom(
                "rest: a set · m strobed while moving · i j k l u o steer · Tab views · w white · Esc close",
            );
        let inner = block.inner(area);
        block.render(area, buf);
        let [text_area, map_area] =
            Layout::vertical([Constraint::Length(6), Constraint::Min(4)]).areas(inner);
        let mut text = vec![Line::from(self.progress_line())];
        text.push(Line::from(match &self.lights {
            Some(l) => format!("lights: {} ({} lights)", l.from, l.lights.len()),
            None => "lights: not calibrated".into(),
        }));
        text.push(Line::from(format!(
            "sets taken: {}{}",
            self.sets,
            if self.solving.is_empty() {
                String::new()
            } else {
                format!(", {} being solved", self.solving.len())
            }
        )));
        if let Some(s) = &self.shown {
            text.push(Line::from(match &s.saved {
                Ok(dir) => format!("set {} saved in {}", s.number, dir.display()),
                Err(e) => format!("set {} not saved: {e}", s.number),
            }));
        }
        if let Some(s) = &self.status {
            text.push(Line::from(s.clone()));
        }
        if let Some(p) = &self.problem {
            text.push(Line::styled(p.clone(), Style::default().fg(Color::Red)));
        }
        Paragraph::new(text).render(text_area, buf);
        let Some(s) = &self.shown else {
            return;
        };
        let rgb = match self.view {
            MapView::Albedo => &s.albedo,
            MapView::Shaded => &s.shaded,
            MapView::Normals => &s.normals,
        };
        let [label, picture] =
            Layout::vertical([Constraint::Length(1), Constraint::Min(2)]).areas(map_area);
        Paragraph::new(format!("set {}: {}", s.number, self.view.label())).render(label, buf);
        if let Some(img) = ImageRef::new(s.width, s.height, rgb, None) {
            let view = Viewport::fit(s.width, s.height, picture.width, picture.height);
            self.half
                .render(&img, &view, None, picture, buf, state.color_mode);
        }
    }
}

impl Overlay for ReliefOverlay {
    fn tick(&mut self, host: &mut OverlayHost<'_>) {
        let Some(engine) = host.engine else {
            self.problem = Some("start the engine (the live view) first".into());
            return;
        };
        engine.set_frame_tap(true);
        if !self.started {
            self.begin(host);
            return;
        }
        if let Some(rx) = &self.loading {
            let Ok(loaded) = rx.try_recv() else {
                return;
            };
            self.loading = None;
            match loaded {
                Ok(Some(lights)) => {
                    self.use_lights(lights);
                    self.next_set(host, false);
                }
                Ok(None) => self.phase = Phase::NeedWhite,
                Err(e) => {
                    self.problem = Some(format!("the active profile: {e}"));
                    self.phase = Phase::NeedWhite;
                }
            }
            return;
        }
        if let Some(slot) = &self.strobed {
            let run = slot.lock().unwrap_or_else(|e| e.into_inner()).take();
            match run {
                Some(run) => {
                    self.strobed = None;
                    self.strobed_done(host, run);
                }
                None => return,
            }
        }
        if let Some(rx) = &self.fitting {
            let Ok(fitted) = rx.try_recv() else {
                return;
            };
            self.fitting = None;
            self.status = None;
            match fitted {
                Ok(lights) => {
                    let level = self.options.level;
                    self.use_lights(Lights {
                        lights,
                        level,
                        from: "white target taken here (this console only)".into(),
                    });
                    self.next_set(host, false);
                }
                Err(e) => {
                    self.problem = Some(format!("the white frames: {e}"));
                    self.phase = Phase::NeedWhite;
                }
            }
            return;
        }
        let mut i = 0;
        while i < self.solving.len() {
            match self.solving[i].try_recv() {
                Ok(solved) => {
                    self.solving.remove(i);
                    match &solved.saved {
                        Ok(dir) => host.state.info(format!(
                            "relief set {} saved in {}",
                            solved.number,
                            dir.display()
                        )),
                        Err(e) => host
                            .state
                            .error(format!("relief set {} not saved: {e}", solved.number)),
                    }
                    if self.shown.as_ref().is_none_or(|s| s.number < solved.number) {
                        self.shown = Some(solved);
                    }
                }
                Err(_) => i += 1,
            }
        }
        if self.phase == Phase::White && self.capture.is_none() {
            if self.white.ready(host) {
                self.white_in_place(host);
            }
            return;
        }
        if self.capture.is_some() {
            self.feed(host);
        }
    }

    fn key(&mut self, key: KeyEvent, host: &mut OverlayHost<'_>) -> OverlayOutcome {
        match key.code {
            KeyCode::Esc | KeyCode::Char('q') => {
                self.close(host);
                return OverlayOutcome::Close;
            }
            KeyCode::Tab => self.view = self.view.next(),
            KeyCode::Char('m') if self.phase == Phase::Series && self.strobed.is_none() => {
                self.start_strobed(host)
            }
            KeyCode::Char('w') if self.phase != Phase::White && self.loading.is_none() => {
                self.start_white(host)
            }
            _ => {
                if let Some(Action::Steer(dx, dy, dt)) = default_binding(key, Focus::Preview) {
                    if !host.rig.steer(dx, dy, dt) {
                        self.problem = Some("no simulated scanner to steer".into());
                    }
                }
            }
        }
        OverlayOutcome::Keep
    }

    fn area(&self, screen: Rect) -> Rect {
        super::super::component::centered(screen, 80, 90)
    }
}

impl ReliefOverlay {
    fn use_lights(&mut self, lights: Lights) {
        // The sets are taken as the lights were calibrated: each alone at its level (the
        // profile's), the ring when it was calibrated.
        self.options.ring = lights.lights.iter().any(|l| l.segment == Segment::Ring);
        self.options.level = lights.level;
        self.lights = Some(lights);
    }
}
