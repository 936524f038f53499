//! The console application: owns the devices, the engine link and the state; turns keys into
//! actions and actions into device and engine calls; folds engine snapshots and reports into the
//! state on every tick. No terminal here: tests drive it with key events.
//!
//! One `App`, its methods split by section: keys and actions here, the camera and light
//! panels' device calls in `devices`, the engine thread and the per-tick fold in `engine`,
//! `settings.toml` and saving in `saving`, and the device jobs in `jobs`: every device call runs
//! on a worker thread with the rig lent to it ([`crate::scanner::lend`]), so the screen keeps
//! drawing while a profile applies or a wizard step measures; keys wait, in order, until the
//! devices are home again.

mod devices;
mod engine;
mod jobs;
mod modes;
mod saving;

pub use jobs::{DeviceJob, Done};

use std::collections::VecDeque;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};

use crate::device::camera::FeatureMode;
use crate::device::light::LightController;
use crate::mosaic::EngineConfig;
use crate::scanner::lend::Lender;

use super::action::{default_binding, Action, Focus};
use super::color::ColorMode;
use super::component::{Overlay, OverlayHost, OverlayOutcome};
use super::devices::Rig;
use super::engine_link::EngineLink;
use super::logging::LogBuffer;
use super::panels::confirm::{ConfirmOverlay, Question};
use super::panels::help::HelpOverlay;
use super::panels::light::SELECTION;
use super::speed::SpeedGuard;
use super::state::ConsoleState;

/// How long a save waits for the engine to hand over the mosaic.
pub const EXPORT_TIMEOUT: Duration = Duration::from_secs(10);
/// Light controller status is polled this often.
pub const LIGHT_POLL: Duration = Duration::from_secs(1);
/// Rates are averaged over windows of this length.
pub const RATE_WINDOW: Duration = Duration::from_millis(1000);
/// Keys held while the devices are out on a job; an operator hammering a key past this many
/// is told that the devices are busy.
pub const KEY_QUEUE: usize = 64;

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
    /// The devices: home, or lent to the one device job out ([`App::rig`] waits for them).
    rig: Lender<Rig, Done>,
    /// Device jobs waiting for the devices to come home (run in order, as one job).
    jobs: VecDeque<(String, DeviceJob)>,
    /// Keys waiting for the devices (in order: each acts on the devices as they then are).
    keys: VecDeque<KeyEvent>,
    /// What the devices reported (shared with the rig): the panels render from it even while
    /// the devices are lent out.
    store: crate::device::state::DeviceStore,
    /// The simulated scanner's controls, when it is one (its sensor's exposure, while lent out).
    mock: Option<crate::device::camera::mock::MockControl>,
    /// The camera's events (lost, hung, reconnected), read while the devices are lent out too.
    events: crossbeam_channel::Receiver<crate::device::camera::CameraEvent>,
    /// `vendor model (id)` of the camera, for `settings.toml`.
    identity: String,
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
        let store = rig.store.clone();
        let mock = rig.mock.clone();
        let events = rig.camera.events().clone();
        let identity = rig.camera.identity().to_string();
        let mut app = App {
            state,
            rig: Lender::new(rig),
            jobs: VecDeque::new(),
            keys: VecDeque::new(),
            store,
            mock,
            events,
            identity,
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

    /// Whether the screen is to be redrawn at the full rate: while mosaicking (the operator
    /// watches the mosaic grow), with an overlay open (the wizard, the relief capture: they
    /// step on every tick) and while device work is out or queued (its outcome shows at once).
    /// Otherwise the console is idle and the terminal loop draws less often.
    pub fn needs_full_rate(&self) -> bool {
        self.state.mosaicking
            || self.overlay.is_some()
            || self.rig.busy().is_some()
            || !self.jobs.is_empty()
            || !self.keys.is_empty()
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

    /// A key from the terminal: queued while the devices are out on a job (bounded: beyond
    /// [`KEY_QUEUE`] keys are dropped, and said so), else to the overlay, to the text being
    /// typed, or through the key map.
    pub fn handle_key(&mut self, key: KeyEvent) {
        if self.keys.len() >= KEY_QUEUE {
            self.state.error(format!(
                "devices busy ({}): key dropped",
                self.rig.busy().unwrap_or("a device job")
            ));
            return;
        }
        self.keys.push_back(key);
        self.replay_keys();
    }

    /// A key, with the devices home.
    fn key_now(&mut self, key: KeyEvent) {
        if let Some(mut overlay) = self.overlay.take() {
            let outcome = {
                let Some(rig) = self.rig.home_mut() else {
                    // Cannot happen: keys run only with the devices home.
                    self.overlay = Some(overlay);
                    return;
                };
                let mut host = OverlayHost {
                    rig,
                    state: &mut self.state,
                    engine: self.engine.as_ref(),
                    jobs: &mut self.jobs,
                };
                overlay.key(key, &mut host)
            };
            self.start_jobs();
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
                if !self.home().steer(dx, dy, dt) {
                    self.state.error("no simulated scanner to steer");
                }
                self.state.scripted = self.home().is_scripted();
            }
            Action::ToggleScriptedPath if !self.home().is_simulated() => self
                .state
                .error("no simulated scanner: the camera is a real one"),
            Action::ToggleScriptedPath => {
                let on = !self.home().is_scripted();
                self.home().set_scripted(on);
                self.state.scripted = self.home().is_scripted();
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
                self.light_job("all lights off".into(), |light| light.all_off().map(|_| ()))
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
                // From the device store alone: no device call.
                super::panels::settings::save_preset(&self.store, &mut self.state, &self.sessions);
            }
            Action::ToggleRecording => {
                self.home();
                if let Some(rig) = self.rig.home_mut() {
                    super::record::toggle(
                        self.engine.as_ref(),
                        &mut self.state,
                        &self.sessions,
                        rig,
                    );
                }
            }
            Action::FocusView => {
                self.open_overlay(Box::new(super::panels::focus::FocusOverlay::new()))
            }
            Action::CameraModes => {
                self.open_overlay(Box::new(super::panels::modes::ModesOverlay::new()))
            }
            Action::Linearity => self.open_overlay(Box::new(
                super::panels::linearity::LinearityOverlay::new(&self.sessions),
            )),
            Action::Relief => {
                self.open_overlay(Box::new(super::panels::relief::ReliefOverlay::new(
                    &self.sessions,
                    self.calibration.as_deref(),
                )))
            }
            Action::Reconnect => self.device(
                "reconnecting the camera",
                Box::new(|rig: &mut Rig| -> Done {
                    let result = rig.camera.reconnect().map_err(|e| e.to_string());
                    let read = match &result {
                        Ok(()) => rig.camera.read_back_all().err().map(|e| e.to_string()),
                        Err(_) => None,
                    };
                    Box::new(move |app: &mut App| {
                        match result {
                            Ok(()) => app.state.info("camera reconnected"),
                            Err(e) => app.state.error(format!("reconnect failed: {e}")),
                        }
                        if let Some(e) = read {
                            app.state.error(format!("camera features: {e}"));
                        }
                        app.sync_from_store();
                    })
                }),
            ),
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
}

impl Drop for App {
    fn drop(&mut self) {
        self.shutdown();
    }
}
