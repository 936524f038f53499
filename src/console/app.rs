//! The console application: owns the devices, the engine link and the state; turns keys into
//! actions and actions into device and engine calls; folds engine snapshots and reports into the
//! state on every tick. No terminal here: tests drive it with key events.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};

use crate::device::camera::{Feature, FeatureMode};
use crate::device::light::{LightController, Segment};
use crate::mosaic::EngineConfig;

use super::action::{default_binding, Action, Focus};
use super::color::ColorMode;
use super::component::{Overlay, OverlayHost, OverlayOutcome};
use super::devices::Rig;
use super::engine_link::EngineLink;
use super::logging::LogBuffer;
use super::panels::confirm::{ConfirmOverlay, Question};
use super::panels::help::HelpOverlay;
use super::panels::light::SELECTION;
use super::session::{
    save_session, CameraSettings, FeatureSetting, LightSettings, SavedSession, ScannerSettings,
    SessionSettings,
};
use super::speed::{blur_delta_px, SpeedGuard};
use super::state::{CameraRow, ConsoleState, LiveImage};
use super::ConsoleError;

/// How long a save waits for the engine to hand over the mosaic.
pub const EXPORT_TIMEOUT: Duration = Duration::from_secs(10);
/// Light controller status is polled this often.
pub const LIGHT_POLL: Duration = Duration::from_secs(1);
/// Rates are averaged over windows of this length.
pub const RATE_WINDOW: Duration = Duration::from_millis(1000);

/// Console options from the command line.
#[derive(Debug, Clone)]
pub struct AppOptions {
    pub sessions: PathBuf,
    pub engine: EngineConfig,
    pub color_mode: ColorMode,
    /// Calibration profiles folder whose active profile's gain map the engine applies on start
    /// (`None`: start uncorrected).
    pub calibration: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy)]
struct RateMark {
    at: Instant,
    captured: u64,
    processed: u64,
    draws: u64,
}

/// The console.
pub struct App {
    pub state: ConsoleState,
    pub rig: Rig,
    engine: Option<EngineLink>,
    overlay: Option<Box<dyn Overlay>>,
    quit: bool,
    speed: SpeedGuard,
    config: EngineConfig,
    sessions: PathBuf,
    calibration: Option<PathBuf>,
    mark: Option<RateMark>,
    draws: u64,
    last_light_poll: Option<Instant>,
    /// The preview size last asked of the engine.
    requested_preview: Option<(u32, u32)>,
    nominal_fps: f64,
    /// Time between checkpoints of a scan's crash-safe session.
    checkpoint_every: Duration,
    /// The device-store revision the panels show.
    synced_revision: Option<u64>,
    /// The lights were set to their safe levels on shutdown.
    lights_safe: bool,
}

impl App {
    /// A console over `rig`; reads every camera feature and the light levels once.
    pub fn new(mut rig: Rig, options: AppOptions, log: LogBuffer) -> Self {
        let mut state = ConsoleState::new(log, options.color_mode);
        state.devices = rig.description.clone();
        state.camera_identity = format!(
            "{} {}",
            rig.camera.identity().vendor,
            rig.camera.identity().model
        );
        state.camera_profile = rig.camera.profile().name();
        state.px_per_mm = rig.px_per_mm;
        state.scripted = rig.is_scripted();
        let format = rig
            .camera
            .current_mode()
            .map(|m| m.format)
            .unwrap_or(crate::imaging::PixelFormat::Gray8);
        state.format = format;
        let t = &options.engine.tracker;
        let speed = SpeedGuard::new(format, t.search_radius as f64, t.predict_motion);
        let mut app = App {
            state,
            rig,
            engine: None,
            overlay: None,
            quit: false,
            speed,
            config: options.engine,
            sessions: options.sessions,
            calibration: options.calibration,
            mark: None,
            draws: 0,
            last_light_poll: None,
            requested_preview: None,
            nominal_fps: 30.0,
            checkpoint_every: crate::session::SessionOptions::default().checkpoint_every,
            synced_revision: None,
            lights_safe: false,
        };
        app.refresh_camera();
        app.refresh_light(true);
        app
    }

    /// Starts capture and the engine thread (paused: the live view and histogram run, mosaicking
    /// waits for Space).
    pub fn start_engine(&mut self) -> Result<(), ConsoleError> {
        let restored = self.restore_killed_sessions();
        // Every scan is a crash-safe session in the sessions folder (a restored one goes on in
        // its own); the engine thread journals and checkpoints it.
        let journal = super::engine_link::JournalSetup {
            root: self.sessions.clone(),
            px_per_mm: Some(self.rig.px_per_mm),
            source: format!("brushcam console: {}", self.rig.description),
            session: crate::session::SessionOptions {
                checkpoint_every: self.checkpoint_every,
                ..crate::session::SessionOptions::default()
            },
        };
        let link =
            EngineLink::start_journalled(&mut self.rig, self.config.clone(), restored, journal)?;
        self.state.frame_size = link.frame_size();
        self.apply_active_calibration(&link);
        self.engine = Some(link);
        Ok(())
    }

    /// Applies the active calibration profile in full (camera settings, lights, gain map), if
    /// there is one and it was taken with this camera model in this video mode; otherwise says
    /// why it is not applied.
    fn apply_active_calibration(&mut self, link: &EngineLink) {
        let Some(dir) = self.calibration.clone() else {
            return;
        };
        let Some(path) = crate::calibration::profile::active(&dir) else {
            return;
        };
        let mut host = OverlayHost {
            rig: &mut self.rig,
            state: &mut self.state,
            engine: Some(link),
        };
        super::panels::settings::apply_profile(&mut host, &path, true);
        self.sync_from_store();
    }

    /// Recovers every scan session under the sessions folder that was killed mid-way
    /// (`crate::session`): each gets `recovered/mosaic.png` and `poses.csv`, and the newest one's
    /// mosaic, if its frame size matches the camera, is where mosaicking continues.
    fn restore_killed_sessions(
        &mut self,
    ) -> Option<(crate::session::Recovered, crate::geometry::Pose)> {
        let mut restored = None;
        let frame = self
            .rig
            .camera
            .current_mode()
            .ok()
            .map(|m| (m.width, m.height));
        for dir in crate::session::unfinished_sessions(&self.sessions) {
            let result = crate::session::recover(&dir).and_then(|r| {
                crate::session::write_recovered(&r)?;
                Ok(r)
            });
            match result {
                Ok(r) => {
                    self.state.info(format!(
                        "restored killed scan {}: {} tiles, {} poses (recovered/ written)",
                        dir.display(),
                        r.canvas.tile_count(),
                        r.poses.len()
                    ));
                    let fits = frame == Some((r.info.frame_width, r.info.frame_height));
                    if let (true, Some(pose)) = (fits && r.canvas.bounds().is_some(), r.last_pose())
                    {
                        self.state.unsaved = true;
                        restored = Some((r, pose));
                    }
                }
                Err(e) => self
                    .state
                    .error(format!("cannot restore {}: {e}", dir.display())),
            }
        }
        restored
    }

    /// Sets the time between checkpoints of a scan's crash-safe session (before `start_engine`).
    pub fn set_checkpoint_every(&mut self, every: Duration) {
        self.checkpoint_every = every;
    }

    pub fn should_quit(&self) -> bool {
        self.quit
    }

    pub fn overlay_open(&self) -> bool {
        self.overlay.is_some()
    }

    /// Opens a modal overlay (help, a question, the calibration wizard).
    pub fn open_overlay(&mut self, overlay: Box<dyn Overlay>) {
        self.overlay = Some(overlay);
    }

    /// Draws the open overlay, if any, over `screen`.
    pub fn draw_overlay(
        &mut self,
        screen: ratatui::layout::Rect,
        buf: &mut ratatui::buffer::Buffer,
    ) {
        if let Some(o) = self.overlay.as_mut() {
            let area = o.area(screen);
            o.draw(&self.state, area, buf);
        }
    }

    pub fn engine(&self) -> Option<&EngineLink> {
        self.engine.as_ref()
    }

    /// Counts a drawn frame (for the preview rate).
    pub fn count_draw(&mut self) {
        self.draws += 1;
    }

    // ---- keys -------------------------------------------------------------------------------

    /// A key from the terminal: to the overlay, to the text being typed, or through the key map.
    pub fn handle_key(&mut self, key: KeyEvent) {
        if let Some(mut overlay) = self.overlay.take() {
            let outcome = {
                let mut host = OverlayHost {
                    rig: &mut self.rig,
                    state: &mut self.state,
                    engine: self.engine.as_ref(),
                };
                overlay.key(key, &mut host)
            };
            self.sync_from_store();
            match outcome {
                OverlayOutcome::Keep => self.overlay = Some(overlay),
                OverlayOutcome::Close => {}
                OverlayOutcome::Then(a) => self.perform(a),
            }
            return;
        }
        if self.state.edit.is_some() {
            self.edit_key(key);
            return;
        }
        if let Some(a) = default_binding(key, self.state.focus) {
            self.perform(a);
        }
    }

    fn edit_key(&mut self, key: KeyEvent) {
        let Some(text) = self.state.edit.as_mut() else {
            return;
        };
        match key.code {
            KeyCode::Esc => self.state.edit = None,
            KeyCode::Backspace => {
                text.pop();
            }
            KeyCode::Char(c)
                if (c.is_ascii_digit() || c == '.' || c == '-')
                    && !key.modifiers.contains(KeyModifiers::CONTROL) =>
            {
                text.push(c);
            }
            KeyCode::Enter => {
                let typed = self.state.edit.take().unwrap_or_default();
                self.apply_typed(&typed);
            }
            _ => {}
        }
    }

    /// Does what an action says.
    pub fn perform(&mut self, action: Action) {
        match action {
            Action::Quit => {
                if self.state.unsaved {
                    self.open_overlay(Box::new(ConfirmOverlay::new(Question::Quit)));
                } else {
                    self.quit = true;
                }
            }
            Action::ConfirmQuit => self.quit = true,
            Action::ConfirmSaveQuit => {
                if self.save().is_ok() {
                    self.quit = true;
                }
            }
            Action::Help => self.open_overlay(Box::new(HelpOverlay)),
            Action::FocusNext => self.state.focus = self.state.focus.next(),
            Action::FocusPrevious => self.state.focus = self.state.focus.previous(),
            Action::ToggleMosaicking => self.toggle_mosaicking(),
            Action::Reset => {
                if self.state.unsaved {
                    self.open_overlay(Box::new(ConfirmOverlay::new(Question::Reset)));
                } else {
                    self.reset();
                }
            }
            Action::ConfirmReset => self.reset(),
            Action::Save => {
                let _ = self.save();
            }
            Action::ToggleLiveView => self.state.view.live = !self.state.view.live,
            Action::Fit => self.state.view.fit(),
            Action::ToggleFollow => self.state.view.toggle_follow(),
            Action::ZoomIn => self.state.view.zoom_by(2.0),
            Action::ZoomOut => self.state.view.zoom_by(0.5),
            Action::Pan(dx, dy) => {
                let centre = self.current_view_centre();
                self.state
                    .view
                    .pan_cells(4.0 * dx as f64, 2.0 * dy as f64, centre);
            }
            Action::ToggleHistogramLog => self.state.histogram_log = !self.state.histogram_log,
            Action::TogglePreviewGraphics => match self.state.graphics.toggle() {
                Ok(m) => self.state.info(format!("preview: {}", m.label())),
                Err(why) => self.state.error(why),
            },
            Action::Steer(dx, dy, dt) => {
                if !self.rig.steer(dx, dy, dt) {
                    self.state.error("no simulated scanner to steer");
                }
                self.state.scripted = self.rig.is_scripted();
            }
            Action::ToggleScriptedPath if !self.rig.is_simulated() => self
                .state
                .error("no simulated scanner: the camera is a real one"),
            Action::ToggleScriptedPath => {
                let on = !self.rig.is_scripted();
                self.rig.set_scripted(on);
                self.state.scripted = self.rig.is_scripted();
                self.state.info(if on {
                    "simulated scanner follows its scripted raster path"
                } else {
                    "simulated scanner steered by keys (i j k l, u o)"
                });
            }
            Action::Up | Action::Down => {
                let down = action == Action::Down;
                match self.state.focus {
                    Focus::Camera => {
                        let n = self.state.camera_rows.len().max(1);
                        let s = &mut self.state.camera_selected;
                        *s = if down { (*s + 1) % n } else { (*s + n - 1) % n };
                    }
                    Focus::Light => {
                        let n = SELECTION.len();
                        let s = &mut self.state.light_selected;
                        *s = if down { (*s + 1) % n } else { (*s + n - 1) % n };
                    }
                    Focus::Preview => {}
                }
            }
            Action::Fine(d) => self.step_selected(d as i64, false),
            Action::Coarse(d) => self.step_selected(d as i64, true),
            Action::BeginEdit => {
                if self.state.focus != Focus::Preview {
                    self.state.edit = Some(String::new());
                }
            }
            Action::ToggleAuto => self.toggle_mode(FeatureMode::Auto),
            Action::OnePush => self.toggle_mode(FeatureMode::OnePush),
            Action::LightsOff => {
                let r = self.rig.light.all_off();
                self.light_result(r.map(|_| ()), "all lights off");
            }
            Action::Calibrate => {
                if let Some(engine) = &self.engine {
                    engine.set_mosaicking(false);
                    self.state.mosaicking = false;
                }
                let overlay = super::panels::calibration::CalibrationOverlay::new(&self.state);
                self.open_overlay(Box::new(overlay));
            }
            Action::PickSettings => {
                let items = super::panels::settings::list_items(
                    self.calibration.as_deref(),
                    &self.sessions,
                );
                self.open_overlay(Box::new(super::panels::settings::SettingsPicker::new(
                    items,
                )));
            }
            Action::SavePreset => {
                let mut host = OverlayHost {
                    rig: &mut self.rig,
                    state: &mut self.state,
                    engine: self.engine.as_ref(),
                };
                super::panels::settings::save_preset(&mut host, &self.sessions);
            }
            Action::ToggleRecording => super::record::toggle(
                self.engine.as_ref(),
                &mut self.state,
                &self.sessions,
                &mut self.rig,
            ),
            Action::FocusView => {
                self.open_overlay(Box::new(super::panels::focus::FocusOverlay::new()))
            }
            Action::Reconnect => match self.rig.camera.reconnect() {
                Ok(()) => {
                    self.state.info("camera reconnected");
                    self.refresh_camera();
                }
                Err(e) => self.state.error(format!("reconnect failed: {e}")),
            },
        }
    }

    fn current_view_centre(&self) -> (f64, f64) {
        match (&self.state.overview, self.state.footprint) {
            (Some(ov), fp) => {
                let cam = fp.map_or((0.0, 0.0), |f| {
                    (
                        f.iter().map(|p| p.0).sum::<f64>() / 4.0,
                        f.iter().map(|p| p.1).sum::<f64>() / 4.0,
                    )
                });
                self.state.view.world_center(ov, cam)
            }
            _ => (0.0, 0.0),
        }
    }

    fn toggle_mosaicking(&mut self) {
        let Some(engine) = &self.engine else {
            self.state.error("the engine is not running");
            return;
        };
        let on = !self.state.mosaicking;
        engine.set_mosaicking(on);
        self.state.mosaicking = on;
        self.speed.reset();
        self.state.info(if on { "mosaicking" } else { "paused" });
    }

    fn reset(&mut self) {
        if let Some(engine) = &self.engine {
            engine.reset();
        }
        self.speed.reset();
        self.state.overview = None;
        self.state.mosaic_size = None;
        self.state.unsaved = false;
        self.state.view.fit();
        self.state.info("mosaic reset");
    }

    // ---- camera -----------------------------------------------------------------------------

    /// Reads every present feature back from the camera (one device-thread round trip) into
    /// the store, and the panels from it.
    pub fn refresh_camera(&mut self) {
        if let Err(e) = self.rig.camera.read_back_all() {
            self.state.error(format!("camera features: {e}"));
        }
        self.sync_from_store();
    }

    /// Redraws the panels' device values from the device-state store when it changed: the
    /// panels never keep a setting of their own, whoever changed it (a key, the wizard, a
    /// profile, a reconnect).
    pub fn sync_from_store(&mut self) {
        let revision = self.rig.store.revision();
        if self.synced_revision == Some(revision) {
            return;
        }
        self.synced_revision = Some(revision);
        let snap = self.rig.store.snapshot();
        let errors: std::collections::HashMap<Feature, String> = self
            .state
            .camera_rows
            .iter()
            .filter_map(|r| r.error.clone().map(|e| (r.feature, e)))
            .collect();
        self.state.camera_rows = snap
            .features
            .iter()
            .map(|f| CameraRow {
                feature: f.feature,
                info: f.info,
                claimed: f.claimed,
                raw: f.raw,
                absolute: f.absolute,
                mode: f.mode,
                quirk: f.quirk.clone(),
                error: errors.get(&f.feature).cloned(),
            })
            .collect();
        self.state.camera_selected = self
            .state
            .camera_selected
            .min(self.state.camera_rows.len().saturating_sub(1));
        match snap.light.levels {
            Some(l) => self.state.light.levels = l,
            None => {
                self.state.light.error = Some("levels unknown until the controller reports".into())
            }
        }
        if snap.light.status.is_some() {
            self.state.light.status = snap.light.status;
        }
        self.state.settings_profile = snap.profile.clone();
        self.update_exposure();
    }

    /// The exposure the speed guard uses: the shutter's absolute value, else the simulated
    /// sensor's, else unknown.
    fn update_exposure(&mut self) {
        let shutter = self
            .state
            .camera_rows
            .iter()
            .find(|r| r.feature == Feature::Shutter)
            .and_then(|r| r.absolute);
        self.state.exposure_s =
            shutter.or_else(|| self.rig.mock.as_ref().map(|m| m.sensor_state().exposure_s));
        if let Some(fps) = self
            .state
            .camera_rows
            .iter()
            .find(|r| r.feature == Feature::FrameRate)
            .and_then(|r| r.absolute)
        {
            self.nominal_fps = fps;
        }
    }

    fn step_selected(&mut self, direction: i64, coarse: bool) {
        // A step goes from what the device has now, whoever set it last.
        self.sync_from_store();
        match self.state.focus {
            Focus::Camera => {
                let i = self.state.camera_selected;
                let Some(row) = self.state.camera_rows.get(i) else {
                    return;
                };
                let span = row.info.raw_max.saturating_sub(row.info.raw_min) as i64;
                let step = if coarse {
                    (span / 20).max(1)
                } else {
                    (span / 1000).max(1)
                };
                let current = row.raw.unwrap_or(row.info.raw_min) as i64;
                let target = (current + direction * step)
                    .clamp(row.info.raw_min as i64, row.info.raw_max as i64)
                    as u32;
                self.set_raw(i, target);
            }
            Focus::Light => {
                let s = SELECTION[self.state.light_selected.min(SELECTION.len() - 1)];
                let top = self.state.light.steps.saturating_sub(1) as i64;
                let step = if coarse { 4 } else { 1 };
                let level =
                    (self.state.light.levels[s] as i64 + direction * step).clamp(0, top) as u8;
                self.set_light(s, level);
            }
            Focus::Preview => {}
        }
    }

    /// Sets a feature's raw value and shows what the camera reads back.
    pub fn set_raw(&mut self, index: usize, raw: u32) {
        let Some(feature) = self.state.camera_rows.get(index).map(|r| r.feature) else {
            return;
        };
        let result = self.rig.camera.set_raw(feature, raw);
        self.feature_result(
            index,
            result.map_err(|e| e.to_string()),
            &format!("{feature} = {raw}"),
        );
    }

    fn feature_result(&mut self, index: usize, result: Result<(), String>, what: &str) {
        // The handle read the feature back after the call; the row shows that.
        self.sync_from_store();
        let Some(row) = self.state.camera_rows.get_mut(index) else {
            return;
        };
        match result {
            Ok(()) => {
                row.error = None;
                let back = super::panels::camera::value_text(row);
                self.state.info(format!("{what}: read back {back}"));
            }
            Err(e) => {
                row.error = Some(e.clone());
                self.state.error(e);
            }
        }
    }

    fn toggle_mode(&mut self, mode: FeatureMode) {
        if self.state.focus != Focus::Camera {
            return;
        }
        let i = self.state.camera_selected;
        let Some(row) = self.state.camera_rows.get(i) else {
            return;
        };
        let feature = row.feature;
        let target = if row.mode == Some(mode) && mode == FeatureMode::Auto {
            FeatureMode::Manual
        } else {
            mode
        };
        let result = self.rig.camera.set_feature_mode(feature, target);
        self.feature_result(
            i,
            result.map_err(|e| e.to_string()),
            &format!("{feature} {}", target.name()),
        );
    }

    fn apply_typed(&mut self, typed: &str) {
        match self.state.focus {
            Focus::Camera => {
                let i = self.state.camera_selected;
                let Some(row) = self.state.camera_rows.get(i).cloned() else {
                    return;
                };
                // One meaning for a typed value everywhere (`5` is 5 ms, `raw:5`, `6dB`), and
                // range errors in the unit typed: `device::camera::units`.
                let setting = crate::device::camera::TypedValue::parse(typed)
                    .and_then(|v| v.resolve(row.feature, &row.info));
                let result = match setting {
                    Ok(crate::device::camera::Setting::Absolute(abs)) => self
                        .rig
                        .camera
                        .set_absolute(row.feature, abs)
                        .map_err(|e| e.to_string()),
                    Ok(crate::device::camera::Setting::Raw(raw)) => self
                        .rig
                        .camera
                        .set_raw(row.feature, raw)
                        .map_err(|e| e.to_string()),
                    Err(e) => Err(e.to_string()),
                };
                self.feature_result(i, result, &format!("{} = {typed}", row.feature));
            }
            Focus::Light => {
                let s = SELECTION[self.state.light_selected.min(SELECTION.len() - 1)];
                match typed.trim().parse::<u8>() {
                    Ok(level) => self.set_light(s, level),
                    Err(_) => self.state.error(format!("`{typed}` is not a light level")),
                }
            }
            Focus::Preview => {}
        }
    }

    // ---- light ------------------------------------------------------------------------------

    /// Sets one segment and shows what the controller reports back.
    pub fn set_light(&mut self, segment: Segment, level: u8) {
        let r = self.rig.light.set(segment, level);
        self.light_result(r, &format!("{segment} = {level}"));
    }

    fn light_result(&mut self, r: Result<(), crate::device::light::LightError>, what: &str) {
        match r {
            Ok(()) => {
                self.state.light.error = None;
                self.refresh_light(false);
                let back = self.state.light.levels;
                self.state.info(format!(
                    "{what}: read back N{} E{} S{} W{} R{}",
                    back[Segment::North],
                    back[Segment::East],
                    back[Segment::South],
                    back[Segment::West],
                    back[Segment::Ring]
                ));
            }
            Err(e) => {
                self.state.light.error = Some(e.to_string());
                self.state.error(format!("light: {e}"));
                self.refresh_light(false);
            }
        }
    }

    /// Reads levels (and, with `identify`, the controller's identity) back.
    pub fn refresh_light(&mut self, identify: bool) {
        if identify {
            match self.rig.light.identify() {
                Ok(id) => {
                    self.state.light.steps = id.steps;
                    self.state.light.controller = format!(
                        "{} fw {}.{}.{}",
                        id.model(),
                        id.firmware[0],
                        id.firmware[1],
                        id.firmware[2]
                    );
                }
                Err(e) => self.state.light.error = Some(e.to_string()),
            }
        }
        // The tracked controller publishes both replies to the store.
        if let Err(e) = self.rig.light.get() {
            self.state.light.error = Some(e.to_string());
        }
        if let Err(e) = self.rig.light.status() {
            self.state.light.error = Some(e.to_string());
        }
        self.sync_from_store();
    }

    // ---- engine -----------------------------------------------------------------------------

    /// Folds in what arrived since the last tick: reports, the newest snapshot, camera events,
    /// rates and the light status. Never blocks.
    pub fn tick(&mut self, now: Instant) {
        if let Some(mut overlay) = self.overlay.take() {
            let mut host = OverlayHost {
                rig: &mut self.rig,
                state: &mut self.state,
                engine: self.engine.as_ref(),
            };
            overlay.tick(&mut host);
            self.overlay = Some(overlay);
        }
        self.sync_from_store();
        while let Ok(ev) = self.rig.camera.events().try_recv() {
            use crate::device::camera::CameraEvent;
            match ev {
                CameraEvent::Lost(e) | CameraEvent::Hung(e) => {
                    if let Some(engine) = &self.engine {
                        engine.camera_lost();
                    }
                    self.state.error(format!("{e} (x: reconnect)"))
                }
                CameraEvent::Corrupt(e) => tracing::debug!("{e}"),
                CameraEvent::Reconnected => self.state.info("camera reconnected"),
            }
        }
        if let Some(engine) = &self.engine {
            let radius = {
                let (w, h) = engine.frame_size();
                0.5 * (w as f64).hypot(h as f64)
            };
            let exposure = self.state.exposure_s.unwrap_or(0.0);
            for report in engine.reports() {
                if let Some(m) = report.motion {
                    self.state.telemetry.speed =
                        Some(self.speed.update(m, radius, self.nominal_fps, exposure));
                } else {
                    self.speed.reset();
                }
                if report.pasted {
                    self.state.unsaved = true;
                }
                if report.relocalised {
                    self.state.telemetry.relocalised_at = Some(report.index);
                }
                self.state.telemetry.report = Some(report);
            }
            if let Some(snap) = engine.take_snapshot() {
                self.state.snapshots += 1;
                self.state.mosaic_size = snap.overview.as_ref().map(|o| {
                    (
                        (o.width as f64 * o.scale).round() as u64,
                        (o.height as f64 * o.scale).round() as u64,
                    )
                });
                if snap.overview.is_some() || !self.state.mosaicking {
                    self.state.overview = snap.overview;
                }
                self.state.footprint = Some(snap.footprint);
                self.state.live =
                    snap.live
                        .map(|(width, height, rgb)| LiveImage { width, height, rgb });
                if snap.histogram.is_some() {
                    self.state.histogram = snap.histogram;
                }
                self.state.frame_size = snap.frame_size;
                self.state.mosaicking = !snap.paused;
                if self.state.telemetry.report.is_none() || snap.paused {
                    self.state.telemetry.report = Some(snap.report);
                }
            }
            super::record::refresh(Some(engine), &mut self.state);
            let stats = engine.stats();
            let t = &mut self.state.telemetry;
            t.frames_processed = stats.frames_processed;
            t.frames_lost = stats.frames_lost;
            t.frames_rejected = stats.frames_rejected;
            t.queue_dropped = stats.queue_dropped;
            t.camera_dropped = stats.camera_dropped;
            t.last_frame_us = stats.last_frame_us;
            let mark = RateMark {
                at: now,
                captured: stats.captured,
                processed: stats.frames_processed,
                draws: self.draws,
            };
            match self.mark {
                None => self.mark = Some(mark),
                Some(m) if now.duration_since(m.at) >= RATE_WINDOW => {
                    let dt = now.duration_since(m.at).as_secs_f64();
                    t.capture_fps = (mark.captured - m.captured.min(mark.captured)) as f64 / dt;
                    t.engine_fps = (mark.processed - m.processed.min(mark.processed)) as f64 / dt;
                    t.preview_fps = (mark.draws - m.draws.min(mark.draws)) as f64 / dt;
                    self.mark = Some(mark);
                }
                Some(_) => {}
            }
        }
        if self
            .last_light_poll
            .is_none_or(|t| now.duration_since(t) >= LIGHT_POLL)
        {
            self.last_light_poll = Some(now);
            // Also what feeds the controller's watchdog while the console runs.
            if let Err(e) = self.rig.light.status() {
                self.state.light.error = Some(e.to_string());
            }
        }
        self.sync_from_store();
    }

    /// Tells the engine the preview panel's size (in cells) when it or the zoom changed.
    pub fn preview_area(&mut self, cols: u16, rows: u16) {
        let want = self.state.view.overview_request(cols, rows);
        if self.requested_preview != Some(want) {
            if let Some(engine) = &self.engine {
                engine.preview_size(want.0, want.1);
                self.requested_preview = Some(want);
            }
        }
        // Keep the pan step in step with the view.
        if let Some(ov) = &self.state.overview {
            let cam = self.state.footprint.map_or((0.0, 0.0), |f| {
                (
                    f.iter().map(|p| p.0).sum::<f64>() / 4.0,
                    f.iter().map(|p| p.1).sum::<f64>() / 4.0,
                )
            });
            let _ = self.state.view.viewport(ov, cam, cols, rows);
        }
    }

    // ---- saving -----------------------------------------------------------------------------

    /// The settings in force, for `settings.toml`: what the device-state store holds (the
    /// devices' read-backs), never a panel's copy.
    pub fn settings(&self) -> SessionSettings {
        let id = self.rig.camera.identity();
        let snap = self.rig.store.snapshot();
        let features = snap
            .features
            .iter()
            .map(|r| {
                (
                    r.feature.name().to_string(),
                    FeatureSetting {
                        raw: r.raw,
                        absolute: r.absolute,
                        unit: r
                            .info
                            .absolute
                            .map(|a| a.unit.symbol().to_string())
                            .unwrap_or_default(),
                        mode: r.mode.map_or("unknown", |m| m.name()).to_string(),
                    },
                )
            })
            .collect();
        let levels = snap
            .light
            .levels
            .map(|l| l.iter().map(|(s, l)| (s.name().to_string(), l)).collect())
            .unwrap_or_default();
        let exposure = self.state.exposure_s;
        SessionSettings {
            saved: humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string(),
            devices: self.state.devices.clone(),
            profile: snap.profile.clone(),
            scanner: ScannerSettings {
                px_per_mm: self.rig.px_per_mm,
                dpi: self.rig.px_per_mm * 25.4,
                exposure_s: exposure,
                max_speed_mm_s: exposure
                    .filter(|e| *e > 0.0)
                    .map(|e| blur_delta_px(self.state.format) / e / self.rig.px_per_mm),
            },
            camera: CameraSettings {
                identity: id.to_string(),
                profile: self.rig.camera.profile().name(),
                mode: self.state.frame_size.0.to_string()
                    + "x"
                    + &self.state.frame_size.1.to_string()
                    + " "
                    + self.state.format.name(),
                features,
            },
            light: LightSettings {
                controller: self.state.light.controller.clone(),
                levels,
            },
            engine: self.config.clone(),
        }
    }

    /// Saves the session; the outcome is also shown on the bottom bar.
    pub fn save(&mut self) -> Result<SavedSession, ConsoleError> {
        let result = self.try_save();
        match &result {
            Ok(s) => {
                self.state.unsaved = false;
                self.state.last_save = Some(s.dir.clone());
                self.state.info(format!(
                    "saved {}x{} mosaic, {} poses to {}",
                    s.size.0,
                    s.size.1,
                    s.frames,
                    s.dir.display()
                ));
            }
            Err(e) => self.state.error(format!("save failed: {e}")),
        }
        result
    }

    fn try_save(&mut self) -> Result<SavedSession, ConsoleError> {
        let settings = self.settings();
        let engine = self
            .engine
            .as_ref()
            .ok_or(ConsoleError::EngineTimeout { seconds: 0.0 })?;
        // The scan's session is finished at the saved frame and the files go beside it.
        let export =
            engine
                .export_finishing(EXPORT_TIMEOUT)
                .ok_or(ConsoleError::EngineTimeout {
                    seconds: EXPORT_TIMEOUT.as_secs_f64(),
                })?;
        match &export.session {
            Some(dir) => {
                let saved = super::session::save_session_into(
                    dir,
                    &export.canvas,
                    &export.poses,
                    &settings,
                )?;
                // Finished only now that its files are written: a failed save leaves the scan
                // session unfinished, and the next start offers to restore it.
                crate::session::mark_finished(dir).map_err(|e| ConsoleError::Io {
                    path: dir.clone(),
                    message: e.to_string(),
                })?;
                Ok(saved)
            }
            None => save_session(&self.sessions, &export.canvas, &export.poses, &settings),
        }
    }

    /// After SIGINT / SIGTERM / SIGHUP: saves an unsaved mosaic (there is no one to ask).
    pub fn save_on_signal(&mut self, signal: i32) {
        // Paused first: frames after the save would otherwise open a new session folder.
        if let Some(engine) = &self.engine {
            engine.set_mosaicking(false);
            self.state.mosaicking = false;
        }
        if self.state.unsaved {
            tracing::info!(signal, "saving the unsaved mosaic before exiting");
            let _ = self.save();
        }
    }

    /// Stops the engine and capture (the engine writes the final checkpoint and finishes the
    /// open session) and sets the lights to their safe levels. Safe to call twice.
    pub fn shutdown(&mut self) {
        if let Some(engine) = self.engine.take() {
            engine.stop(&mut self.rig);
        }
        if !self.lights_safe {
            match self.rig.make_lights_safe() {
                Ok(()) => {
                    self.lights_safe = true;
                    tracing::info!("lights set to their safe levels");
                }
                // The watchdog still takes them there once the host stops talking.
                Err(e) => tracing::error!("setting the lights safe: {e}"),
            }
        }
    }
}

impl Drop for App {
    fn drop(&mut self) {
        self.shutdown();
    }
}
