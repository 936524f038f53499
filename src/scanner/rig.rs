//! The one rig every front-end drives: a camera behind a [`CameraHandle`], the light controller
//! behind a [`TrackedLight`] (every change it reports lands in the rig's [`DeviceStore`]), and for
//! the simulated scanner its steering, scripted path and fault hooks.
//!
//! Built from a device configuration file or from a mock spec, in one of two drives:
//! - live (the console): the simulated camera free-runs at its frame rate (or as fast as asked),
//!   the simulated controller runs in-process, its watchdog is armed so the lights go safe if the
//!   process dies;
//! - lockstep (scripts, `brushcam calibrate`): the simulated camera renders a frame only when the
//!   caller grants one (a credit), so a run is reproducible frame for frame, and the simulated
//!   controller sits behind a pseudo-terminal, so line faults go through the real serial driver.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use crossbeam_channel::{Receiver, Sender};

use crate::device::camera::mock::{
    controller_lights, fixed_lights, HangGate, LightSource, RenderFn,
};
use crate::device::camera::open::CameraSpec;
use crate::device::camera::{
    Camera, CameraError, CameraHandle, CameraIdentity, Feature, FeatureInfo, FeatureMode,
    HandleOptions, MockCamera, MockControl, MockSpec, Operation, ProfileChoice, ProfileLibrary,
    VideoMode,
};
use crate::device::config::{DeviceConfig, DeviceConfigError};
use crate::device::light::{
    FaultPlan, LightConfig, LightController, LightError, LightState, MockLightController, Reply,
    Request, SegmentLevels, SegmentMap, SerialLightController, TrackedLight, SAFE_LEVELS,
    WATCHDOG_TIMEOUT,
};
use crate::device::state::DeviceStore;
use crate::geometry::Pose;
use crate::imaging::Frame;
use crate::sim::relief::{ReliefRenderer, ReliefSurface, ReliefTruth};
use crate::sim::{CameraModel, LightLevels, SensorModel, Surface};

/// The simulated relief sheet, camera pixels (about 130 x 100 mm at the FO323C's 18 px/mm).
pub const RELIEF_SHEET: (u32, u32) = (2400, 1800);

use super::ScannerError;

/// Which simulated camera the rig builds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MockModel {
    /// The thesis' FO323C: 1024x768 Bayer at 30 fr/s, 18 px/mm, with its quirks.
    Fo323c,
    /// A 320x240 YUV420P webcam, 5.6 px/mm: light enough for small machines.
    Webcam,
}

impl MockModel {
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "fo323c" => Some(MockModel::Fo323c),
            "webcam" => Some(MockModel::Webcam),
            _ => None,
        }
    }

    /// The model, or the camera layer's error naming the models there are.
    fn parse(name: &str) -> Result<Self, CameraError> {
        CameraSpec::mock_spec(name)?;
        Self::from_name(name).ok_or_else(|| {
            CameraError::not_supported("mock", format!("mock model `{name}` (fo323c, webcam)"))
        })
    }

    fn spec_and_model(self) -> (MockSpec, CameraModel) {
        match self {
            MockModel::Fo323c => (MockSpec::fo323c(), CameraModel::fo323c()),
            MockModel::Webcam => (MockSpec::webcam(), CameraModel::webcam()),
        }
    }

    fn name(self) -> &'static str {
        match self {
            MockModel::Fo323c => "fo323c",
            MockModel::Webcam => "webcam",
        }
    }
}

/// How to build the simulated scanner.
#[derive(Debug, Clone)]
pub struct RigOptions {
    pub model: MockModel,
    pub seed: u64,
    /// Deliver frames at the frame rate in wall-clock time (the console) or as fast as asked
    /// (tests). Lockstep rigs are never paced: the caller's credits are the clock.
    pub paced: bool,
    /// Folder of camera quirk profiles (`configs/cameras`), searched first; then the profile
    /// search path ([`ProfileLibrary::search`]).
    pub profiles: Option<PathBuf>,
    /// Start on the scripted path instead of key steering.
    pub scripted: bool,
    /// What lies under the simulated camera.
    pub sheet: MockSheet,
}

/// The simulated scanner's sheet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MockSheet {
    /// The built-in printed page (flat): mosaicking.
    #[default]
    Document,
    /// A sheet with relief (embossed text, fibres, a cockle, inked strokes: [`ReliefSurface::paper_sheet`]),
    /// drawn under each segment with the grazing-light model: directional light work (issue 17).
    Relief,
}

/// The relief sheet under a simulated camera, and what it takes to draw something else in its
/// place under the same lights (the white target of a relief calibration) and to know the truth
/// of what the camera sees.
#[derive(Clone)]
pub struct ReliefSheet {
    pub sheet: Arc<ReliefSurface>,
    camera: CameraModel,
    seed: u64,
    /// The controller's levels, its trigger wired to the exposure (the sheet's own).
    lights: LightSource,
}

impl ReliefSheet {
    /// The true albedo, normals and heights of the frame the camera takes at `pose`.
    pub fn truth(&self, pose: Pose) -> ReliefTruth {
        ReliefRenderer::new(
            self.sheet.clone(),
            self.camera.clone(),
            SensorModel::default(),
            self.seed,
        )
        .truth(pose)
    }

    /// A renderer of the relief capture's white target (flat, reflectance
    /// [`WHITE_ALBEDO`](crate::scanner::relief::WHITE_ALBEDO)) under the sheet's lights.
    /// The surface is a few texels: sampling clamps at its edges, so it is white everywhere.
    pub fn white_renderer(&self) -> Result<RenderFn, ScannerError> {
        let n = 16usize;
        let white = ReliefSurface::from_heights(
            4,
            4,
            vec![0.0; n],
            vec![crate::scanner::relief::WHITE_ALBEDO; n],
        )
        .map_err(|e| ScannerError::Unsupported {
            what: format!("the simulated white target: {e}"),
        })?;
        Ok(crate::device::camera::mock::relief_renderer(
            ReliefRenderer::new(
                Arc::new(white),
                self.camera.clone(),
                SensorModel::default(),
                self.seed,
            ),
            self.lights.clone(),
        ))
    }
}

impl MockSheet {
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "document" => Some(MockSheet::Document),
            "relief" => Some(MockSheet::Relief),
            _ => None,
        }
    }
}

impl Default for RigOptions {
    fn default() -> Self {
        RigOptions {
            model: MockModel::Fo323c,
            seed: 1,
            paced: true,
            profiles: None,
            scripted: false,
            sheet: MockSheet::Document,
        }
    }
}

/// What a lockstep rig adds: the simulated surface and where its simulated controller runs.
#[derive(Debug, Clone, Default)]
pub struct LockstepOptions {
    /// A white target (calibration) instead of the built-in document page.
    pub white: bool,
    /// `Some`: the simulated controller behind a pseudo-terminal with these settings (timeouts,
    /// retries, the first sequence number), so faults go through the serial driver (scripts);
    /// `None`: in-process (`brushcam calibrate`).
    pub pty_light: Option<LightConfig>,
}

/// How the rig runs its devices.
#[derive(Debug, Clone)]
enum Drive {
    Live,
    Lockstep(LockstepOptions),
}

impl Drive {
    fn lockstep(&self) -> bool {
        matches!(self, Drive::Lockstep(_))
    }
}

/// A mock camera that renders a frame only when the caller grants one: the handle's device
/// thread asks for frames continuously, and without lockstep an unpaced mock would free-run and
/// drop frames at random.
struct Lockstep {
    inner: MockCamera,
    credits: Receiver<()>,
}

/// How long the device thread waits for a credit before it checks its commands again.
const CREDIT_POLL: Duration = Duration::from_millis(5);

impl Camera for Lockstep {
    fn identify(&mut self) -> Result<CameraIdentity, CameraError> {
        self.inner.identify()
    }
    fn modes(&mut self) -> Result<Vec<VideoMode>, CameraError> {
        self.inner.modes()
    }
    fn set_mode(&mut self, mode: &VideoMode, frame_rate: Option<f64>) -> Result<(), CameraError> {
        self.inner.set_mode(mode, frame_rate)
    }
    fn current_mode(&mut self) -> Result<VideoMode, CameraError> {
        self.inner.current_mode()
    }
    fn feature_info(&mut self, feature: Feature) -> Result<FeatureInfo, CameraError> {
        self.inner.feature_info(feature)
    }
    fn get_raw(&mut self, feature: Feature) -> Result<u32, CameraError> {
        self.inner.get_raw(feature)
    }
    fn set_raw(&mut self, feature: Feature, raw: u32) -> Result<(), CameraError> {
        self.inner.set_raw(feature, raw)
    }
    fn get_absolute(&mut self, feature: Feature) -> Result<f64, CameraError> {
        self.inner.get_absolute(feature)
    }
    fn set_absolute(&mut self, feature: Feature, value: f64) -> Result<(), CameraError> {
        self.inner.set_absolute(feature, value)
    }
    fn get_mode(&mut self, feature: Feature) -> Result<FeatureMode, CameraError> {
        self.inner.get_mode(feature)
    }
    fn set_feature_mode(&mut self, feature: Feature, mode: FeatureMode) -> Result<(), CameraError> {
        self.inner.set_feature_mode(feature, mode)
    }
    fn roi_limits(&mut self) -> Result<Option<crate::device::camera::RoiLimits>, CameraError> {
        self.inner.roi_limits()
    }
    fn roi(&mut self) -> Result<crate::device::camera::Roi, CameraError> {
        self.inner.roi()
    }
    fn set_roi(&mut self, roi: crate::device::camera::Roi) -> Result<(), CameraError> {
        self.inner.set_roi(roi)
    }
    fn trigger_caps(&mut self) -> Result<crate::device::camera::TriggerCaps, CameraError> {
        self.inner.trigger_caps()
    }
    fn trigger(&mut self) -> Result<crate::device::camera::TriggerSetting, CameraError> {
        self.inner.trigger()
    }
    fn set_trigger(
        &mut self,
        setting: crate::device::camera::TriggerSetting,
    ) -> Result<(), CameraError> {
        self.inner.set_trigger(setting)
    }
    fn fire_trigger(&mut self) -> Result<(), CameraError> {
        self.inner.fire_trigger()
    }
    fn start(&mut self) -> Result<(), CameraError> {
        self.inner.start()
    }
    fn stop(&mut self) -> Result<(), CameraError> {
        self.inner.stop()
    }
    fn next_frame(&mut self, timeout: Duration) -> Result<Frame, CameraError> {
        if self.inner.control().awaiting_trigger() {
            // A credit is for a frame; a camera waiting for its trigger makes none, so keep it.
            std::thread::sleep(CREDIT_POLL);
            return Err(CameraError::Timeout {
                device: "mock".into(),
                operation: Operation::Frame,
                timeout: CREDIT_POLL,
            });
        }
        match self.credits.recv_timeout(timeout.min(CREDIT_POLL)) {
            Ok(()) => self.inner.next_frame(timeout),
            Err(_) => Err(CameraError::Timeout {
                device: "mock".into(),
                operation: Operation::Frame,
                timeout: timeout.min(CREDIT_POLL),
            }),
        }
    }
    fn frame_wait(&mut self) -> Option<Duration> {
        // Unpaced in lockstep: only a camera waiting for its trigger has a wait to tell.
        self.inner.frame_wait()
    }
    fn reconnect(&mut self) -> Result<(), CameraError> {
        self.inner.reconnect()
    }
    fn use_buffer_pool(&mut self, pool: crate::stream::BufferPool) {
        self.inner.use_buffer_pool(pool)
    }
}

/// The light controller of a rig.
// One per rig, built once and never moved in a loop: boxing the large variant buys nothing.
#[allow(clippy::large_enum_variant)]
pub enum LightLink {
    /// The simulated controller in-process (the console's simulated scanner).
    Mock(MockLightController),
    /// The simulated controller behind a pseudo-terminal, with line faults (scripts).
    #[cfg(unix)]
    Pty {
        mock: crate::device::light::PtyMock,
        controller: SerialLightController<serialport::TTYPort>,
        plan: FaultPlan,
    },
    /// A real controller on a serial port.
    Serial(Box<SerialLightController>),
}

impl LightLink {
    /// What the host believes each channel is at; `None` when any is unknown.
    pub fn believed(&self) -> Option<firmware_protocol::Levels> {
        match self {
            LightLink::Mock(c) => c.believed_levels(),
            #[cfg(unix)]
            LightLink::Pty { controller, .. } => controller.believed_levels(),
            LightLink::Serial(c) => c.believed_levels(),
        }
    }

    pub fn retries(&self) -> u64 {
        match self {
            LightLink::Mock(c) => c.stats().retries,
            #[cfg(unix)]
            LightLink::Pty { controller, .. } => controller.stats().retries,
            LightLink::Serial(c) => c.stats().retries,
        }
    }

    /// The simulated device's real levels, when there is one (tests compare them with belief).
    pub fn device_levels(&self) -> Option<firmware_protocol::Levels> {
        match self {
            LightLink::Mock(c) => Some(c.device().levels()),
            #[cfg(unix)]
            LightLink::Pty { mock, .. } => Some(mock.device().levels()),
            LightLink::Serial(_) => None,
        }
    }

    /// What the simulated LEDs really emit (`None` for a real controller).
    /// The simulated controller itself (its trigger input), when it is one.
    fn mock_device(&self) -> Option<crate::device::light::MockDevice> {
        match self {
            LightLink::Mock(c) => Some(c.device()),
            #[cfg(unix)]
            LightLink::Pty { mock, .. } => Some(mock.device().clone()),
            LightLink::Serial(_) => None,
        }
    }

    fn light_state(&self) -> Option<LightState> {
        match self {
            LightLink::Mock(c) => Some(c.light_state()),
            #[cfg(unix)]
            LightLink::Pty { mock, .. } => Some(mock.device().light_state()),
            LightLink::Serial(_) => None,
        }
    }
}

impl LightController for LightLink {
    fn transact(&mut self, request: &Request) -> Result<Reply, LightError> {
        match self {
            LightLink::Mock(c) => c.transact(request),
            #[cfg(unix)]
            LightLink::Pty { controller, .. } => controller.transact(request),
            LightLink::Serial(c) => c.transact(request),
        }
    }
    fn segments(&self) -> SegmentMap {
        match self {
            LightLink::Mock(c) => c.segments(),
            #[cfg(unix)]
            LightLink::Pty { controller, .. } => controller.segments(),
            LightLink::Serial(c) => c.segments(),
        }
    }
}

/// The light as the rig holds it: every report lands in the store.
pub type Light = TrackedLight<LightLink>;

/// Camera, light, the store of what they report, and the simulated scanner's controls.
pub struct Rig {
    pub camera: CameraHandle,
    /// The controller behind a [`TrackedLight`]: every change it reports lands in `store`
    /// (its watchdog armed on a live rig).
    pub light: Light,
    /// What the devices reported: the one state every view renders from.
    pub store: DeviceStore,
    /// Steering, truth and fault injection of the simulated camera.
    pub mock: Option<MockControl>,
    /// What the simulated LEDs really emit.
    pub light_state: Option<LightState>,
    /// Frame credits of the lockstep mock (sender, and a receiver to drain unused ones).
    pub credits: Option<(Sender<()>, Receiver<()>)>,
    /// The camera's video mode when the rig was built.
    pub mode: VideoMode,
    /// Camera pixels per millimetre on the surface.
    pub px_per_mm: f64,
    /// The surface's centre for the mock (where key steering starts); the origin otherwise.
    pub home: Pose,
    /// The scripted raster path of the mock, in world poses.
    path: Arc<Vec<Pose>>,
    scripted: bool,
    /// What the front-ends say the devices are.
    pub description: String,
    /// The simulated scanner's surface (the calibration wizard puts a paper stack under the
    /// simulated camera meanwhile, and this back afterwards).
    pub surface: Option<Arc<Surface>>,
    /// The simulated relief sheet, when it is under the camera ([`MockSheet::Relief`]).
    pub relief: Option<ReliefSheet>,
    /// The device configuration file the rig came from, if any.
    pub config: Option<PathBuf>,
    /// Hang gates a script holds (released on drop, so the device thread can end).
    pub hangs: Vec<HangGate>,
    lockstep: bool,
}

/// `dir` first (an error if it is not there: the operator named it), then the profile search
/// path ([`ProfileLibrary::search`]): a rig built from any folder finds the shipped profiles.
fn profile_choice(dir: Option<&Path>) -> Result<ProfileChoice, ScannerError> {
    Ok(ProfileChoice::Library(ProfileLibrary::search(dir)?))
}

#[cfg(unix)]
fn pty_light(config: &LightConfig, seed: u64) -> Result<LightLink, ScannerError> {
    let plan = FaultPlan {
        seed,
        ..FaultPlan::default()
    };
    let (mock, port) = crate::device::light::PtyMock::spawn(
        crate::device::light::mock::MockOptions::from_config(config),
        plan,
    )?;
    let name = mock.port_name().to_string();
    let controller = SerialLightController::new(port, &name, config)?;
    Ok(LightLink::Pty {
        mock,
        controller,
        plan,
    })
}

#[cfg(not(unix))]
fn pty_light(_config: &LightConfig, _seed: u64) -> Result<LightLink, ScannerError> {
    Err(ScannerError::Unsupported {
        what: "the simulated light controller needs pseudo-terminals (Unix)".into(),
    })
}

impl Rig {
    /// The simulated scanner, live (the console): mock camera over the built-in page, lit by the
    /// in-process simulated controller.
    pub fn simulated(options: &RigOptions) -> Result<Rig, ScannerError> {
        let light = LightLink::Mock(MockLightController::default());
        let profile = profile_choice(options.profiles.as_deref())?;
        Self::simulated_camera(options, &Drive::Live, profile, 4, light)
    }

    /// The simulated scanner in lockstep (scripts, headless calibration): frames on credit, the
    /// simulated controller behind a pty, streaming from the start.
    pub fn simulated_lockstep(
        options: &RigOptions,
        lockstep: &LockstepOptions,
    ) -> Result<Rig, ScannerError> {
        let light = match &lockstep.pty_light {
            Some(config) => pty_light(config, options.seed)?,
            None => LightLink::Mock(MockLightController::default()),
        };
        let profile = profile_choice(options.profiles.as_deref())?;
        let drive = Drive::Lockstep(lockstep.clone());
        Self::simulated_camera(options, &drive, profile, 8, light)
    }

    /// As [`Rig::simulated_lockstep`], the model by name (`fo323c`, `webcam`).
    pub fn lockstep_by_name(
        model: &str,
        seed: u64,
        lockstep: &LockstepOptions,
        profiles: Option<&Path>,
    ) -> Result<Rig, ScannerError> {
        Self::lockstep_on_sheet(model, seed, lockstep, profiles, MockSheet::Document)
    }

    /// As [`Rig::lockstep_by_name`], over `sheet` (the relief sheet for directional-light work;
    /// a white `lockstep` target wins over it).
    pub fn lockstep_on_sheet(
        model: &str,
        seed: u64,
        lockstep: &LockstepOptions,
        profiles: Option<&Path>,
        sheet: MockSheet,
    ) -> Result<Rig, ScannerError> {
        let options = RigOptions {
            model: MockModel::parse(model)?,
            seed,
            paced: false,
            profiles: profiles.map(Path::to_path_buf),
            scripted: false,
            sheet,
        };
        Self::simulated_lockstep(&options, lockstep)
    }

    /// The devices of a configuration file, live: its `[light]` table picks the controller
    /// (`port = "mock"` is the simulated one, anything else a serial port), its `[camera]` table
    /// the camera. A `mock:MODEL` camera is the steerable simulated scanner (seed and quirk
    /// profiles from the table; lit by the simulated controller when the light is `mock` too,
    /// else by a fixed square light); any other camera is opened for real and the steering keys
    /// are off. Errors name the file and the table.
    pub fn from_config(path: &Path, options: &RigOptions) -> Result<Rig, ScannerError> {
        Self::from_config_drive(path, options, &Drive::Live)
    }

    /// The devices of a configuration file in lockstep: a `mock` light is the simulated
    /// controller, behind a pty (with `[light]`'s settings) if `pty`, else in-process; a `white`
    /// rig's simulated camera looks at a white target; a real camera streams from the start.
    pub fn from_config_lockstep(path: &Path, pty: bool, white: bool) -> Result<Rig, ScannerError> {
        let config = DeviceConfig::load(path)?;
        let lockstep = LockstepOptions {
            white,
            pty_light: pty.then(|| config.light.clone()),
        };
        Self::from_config_drive(path, &RigOptions::default(), &Drive::Lockstep(lockstep))
    }

    fn from_config_drive(
        path: &Path,
        options: &RigOptions,
        drive: &Drive,
    ) -> Result<Rig, ScannerError> {
        let config = DeviceConfig::load(path)?;
        let light = match drive {
            _ if !config.light.is_mock() => {
                LightLink::Serial(Box::new(SerialLightController::open(&config.light)?))
            }
            Drive::Lockstep(LockstepOptions {
                pty_light: Some(_), ..
            }) => pty_light(&config.light, config.camera.seed)?,
            _ => LightLink::Mock(MockLightController::from_config(&config.light)),
        };
        let mut rig = match config.mock_model() {
            Some(name) => {
                let model = MockModel::from_name(name).ok_or_else(|| {
                    DeviceConfigError::Camera(CameraError::Config {
                        path: path.display().to_string(),
                        line: 0,
                        message: format!("mock model `{name}`: expected fo323c or webcam"),
                    })
                })?;
                let opts = RigOptions {
                    model,
                    seed: config.camera.seed,
                    ..options.clone()
                };
                let profile = config.profile_choice()?;
                let queue = if drive.lockstep() {
                    8
                } else {
                    config.camera.queue
                };
                let mut rig = Self::simulated_camera(&opts, drive, profile, queue, light)?;
                rig.description = format!("{} (config {})", rig.description, path.display());
                rig
            }
            None => Self::real(&config, drive, light)?,
        };
        rig.config = Some(path.to_path_buf());
        Ok(rig)
    }

    /// The simulated camera (steerable) with `light`.
    fn simulated_camera(
        options: &RigOptions,
        drive: &Drive,
        profile: ProfileChoice,
        queue_capacity: usize,
        light: LightLink,
    ) -> Result<Rig, ScannerError> {
        let (mut spec, model) = options.model.spec_and_model();
        let white = matches!(drive, Drive::Lockstep(l) if l.white);
        spec.paced = options.paced && !drive.lockstep();
        let mode = spec.mode.clone();
        let surface = Arc::new(if white {
            Surface::white_paper(options.seed)
        } else {
            Surface::builtin(options.seed)
        });
        let light_state = light.light_state();
        let lights = match (light.mock_device(), &light_state) {
            // The controller's trigger input wired to the camera's strobe output, as on the
            // real head: an armed strobe steps with the exposures (nothing happens unarmed).
            (Some(d), _) => crate::device::camera::mock::strobed_lights(d),
            (None, Some(l)) => controller_lights(l.clone()),
            // A real controller's light cannot reach the simulated camera: a fixed square light.
            (None, None) => fixed_lights(LightLevels::default()),
        };
        let mut relief = None;
        let (control, (cx, cy)) = match options.sheet {
            MockSheet::Relief if !white => {
                let sheet = Arc::new(ReliefSurface::paper_sheet(
                    RELIEF_SHEET.0,
                    RELIEF_SHEET.1,
                    options.seed,
                ));
                let centre = sheet.world_centre();
                let control = MockControl::new(spec);
                relief = Some(ReliefSheet {
                    sheet: sheet.clone(),
                    camera: model.clone(),
                    seed: options.seed,
                    lights: lights.clone(),
                });
                control.set_renderer(crate::device::camera::mock::relief_renderer(
                    ReliefRenderer::new(sheet, model.clone(), SensorModel::default(), options.seed),
                    lights,
                ));
                (control, centre)
            }
            _ => {
                let centre = surface.world_centre();
                let control = MockControl::simulated(
                    spec,
                    surface.clone(),
                    SensorModel::default(),
                    options.seed,
                    lights,
                );
                (control, centre)
            }
        };
        let home = Pose::new(cx, cy, 0.0);
        control.set_pose(home);
        let path = Arc::new(crate::sim::path::raster(&crate::sim::path::Raster {
            // An endless back-and-forth sweep: the raster, then the same poses backwards.
            frames: 900,
            view: (model.width, model.height),
            centre: (cx, cy),
            seed: options.seed,
            ..Default::default()
        }));
        let (opener, credits): (crate::device::camera::Opener, _) = if drive.lockstep() {
            let (tx, rx) = crossbeam_channel::unbounded::<()>();
            let (cam_control, cam_rx) = (control.clone(), rx.clone());
            let opener: crate::device::camera::Opener = Arc::new(move || {
                Ok(Box::new(Lockstep {
                    inner: cam_control.camera(),
                    credits: cam_rx.clone(),
                }) as Box<dyn Camera>)
            });
            (opener, Some((tx, rx)))
        } else {
            let cam_control = control.clone();
            let opener: crate::device::camera::Opener =
                Arc::new(move || Ok(Box::new(cam_control.camera()) as Box<dyn Camera>));
            (opener, None)
        };
        let label = if drive.lockstep() {
            format!("mock:{}", options.model.name())
        } else {
            "simulated camera".into()
        };
        let camera = CameraHandle::open(
            opener,
            HandleOptions {
                label,
                profile,
                queue_capacity,
            },
        )?;
        let description = if drive.lockstep() {
            format!("simulated {} (seed {})", options.model.name(), options.seed)
        } else {
            format!("simulated: {}", camera.identity())
        };
        let (camera, light, store) = Self::connect(camera, light, drive)?;
        let mut rig = Rig {
            camera,
            light,
            store,
            mock: Some(control),
            light_state,
            credits,
            mode,
            px_per_mm: model.px_per_mm,
            home,
            path,
            scripted: false,
            description,
            surface: Some(surface),
            relief,
            config: None,
            hangs: Vec::new(),
            lockstep: drive.lockstep(),
        };
        rig.neutral_start()?;
        if drive.lockstep() {
            rig.camera.start()?;
        }
        if options.scripted {
            rig.set_scripted(true);
        }
        Ok(rig)
    }

    /// A real camera from `config`'s `[camera]` table: no steering, no simulated surface; the
    /// camera keeps its own settings. Live, the square light starts at half power; in lockstep
    /// the camera streams from the start.
    fn real(config: &DeviceConfig, drive: &Drive, light: LightLink) -> Result<Rig, ScannerError> {
        let camera = config.open_camera()?;
        let description = format!("{} (config {})", camera.identity(), config.path.display());
        let (mut camera, light, store) = Self::connect(camera, light, drive)?;
        let mode = camera.current_mode()?;
        let light_state = None;
        if drive.lockstep() {
            camera.start()?;
        }
        let mut rig = Rig {
            camera,
            light,
            store,
            mock: None,
            light_state,
            credits: None,
            mode,
            // Nothing in the table says; the thesis scanner's optics (FO323C, ~18 px/mm).
            px_per_mm: CameraModel::fo323c().px_per_mm,
            home: Pose::default(),
            path: Arc::new(Vec::new()),
            scripted: false,
            description,
            surface: None,
            relief: None,
            config: None,
            hangs: Vec::new(),
            lockstep: drive.lockstep(),
        };
        if !drive.lockstep() {
            rig.light.set_all(SegmentLevels::new(8, 8, 8, 8, 0))?;
        }
        Ok(rig)
    }

    /// One store for both devices. Live, the light's watchdog is armed ([`WATCHDOG_TIMEOUT`],
    /// falling to [`SAFE_LEVELS`]) so that the lights go safe if this process dies; a lockstep
    /// run may go longer than that between light requests, so its watchdog stays off.
    fn connect(
        mut camera: CameraHandle,
        light: LightLink,
        drive: &Drive,
    ) -> Result<(CameraHandle, Light, DeviceStore), ScannerError> {
        let store = DeviceStore::new();
        camera.set_store(store.clone());
        let light = match drive {
            Drive::Live => TrackedLight::connect(light, store.clone(), WATCHDOG_TIMEOUT)?,
            Drive::Lockstep(_) => TrackedLight::new(light, store.clone()),
        };
        Ok((camera, light, store))
    }

    /// Sets the lights to their safe levels (a clean exit, a signal); the watchdog does it if
    /// the process is killed.
    pub fn make_lights_safe(&mut self) -> Result<(), LightError> {
        self.light.set_all(SAFE_LEVELS)
    }

    /// Reads every camera feature and the light levels back into the store.
    pub fn read_back_all(&mut self) -> Result<(), ScannerError> {
        let cam = self.camera.read_back_all().map(|_| ());
        let light = self.light.get().map(|_| ());
        cam?;
        light?;
        Ok(())
    }

    /// The camera is the simulated one (steering keys and the scripted path work).
    pub fn is_simulated(&self) -> bool {
        self.mock.is_some()
    }

    /// Settings that give a well-exposed simulated frame: 1 ms shutter and the square light at
    /// about half power, ring off.
    fn neutral_start(&mut self) -> Result<(), ScannerError> {
        let info = self.camera.feature_info(Feature::Shutter)?;
        let r = if info.absolute.is_some() {
            self.camera.set_absolute(Feature::Shutter, 0.001)
        } else {
            self.camera.set_raw(Feature::Shutter, 1000)
        };
        if let Err(e) = r {
            tracing::warn!("initial shutter: {e}");
        }
        self.light.set_all(SegmentLevels::new(8, 8, 8, 8, 0))?;
        Ok(())
    }

    pub fn is_scripted(&self) -> bool {
        self.scripted
    }

    /// Scripted path on or off (mock only); key steering resumes where the path left the camera.
    pub fn set_scripted(&mut self, on: bool) {
        let Some(control) = &self.mock else {
            return;
        };
        self.scripted = on;
        if on {
            let path = self.path.clone();
            let mut start: Option<u64> = None;
            control.set_path(Box::new(move |tick| {
                let t0 = *start.get_or_insert(tick);
                let n = path.len().max(1) as u64;
                // Ping-pong over the path so it never jumps.
                let k = (tick - t0) % (2 * n);
                let i = if k < n { k } else { 2 * n - 1 - k };
                path.get(i as usize).copied().unwrap_or_default()
            }));
        } else {
            // Steering from the current position.
            control.steer(0.0, 0.0, 0.0);
        }
    }

    /// Moves the simulated scanner; false when there is none.
    pub fn steer(&mut self, dx: f64, dy: f64, dtheta: f64) -> bool {
        match &self.mock {
            Some(c) => {
                self.scripted = false;
                c.steer(dx, dy, dtheta);
                true
            }
            None => false,
        }
    }

    /// Levels of every segment as the controller reports them.
    pub fn light_levels(&mut self) -> Result<SegmentLevels, LightError> {
        self.light.get()
    }

    pub fn camera_error_text(e: &CameraError) -> String {
        e.to_string()
    }

    /// Grants the lockstep camera one frame (nothing on a free-running camera).
    pub fn grant_frame(&self) {
        if let Some((tx, _)) = &self.credits {
            let _ = tx.send(());
        }
    }

    /// Takes back the credits granted and not used (before a device change, after a loss).
    pub fn drain_credits(&self) {
        if let Some((_, rx)) = &self.credits {
            while rx.try_recv().is_ok() {}
        }
    }

    /// Changes the simulated line's faults.
    pub fn set_light_plan(&mut self, f: impl FnOnce(&mut FaultPlan)) -> Result<(), ScannerError> {
        match self.light.inner_mut() {
            #[cfg(unix)]
            LightLink::Pty { mock, plan, .. } => {
                f(plan);
                mock.set_plan(*plan);
                Ok(())
            }
            _ => Err(ScannerError::Unsupported {
                what: "line faults need the simulated light controller".into(),
            }),
        }
    }
}

impl Drop for Rig {
    fn drop(&mut self) {
        // Release any hang so the device thread can end. A lockstep run leaves the lights off;
        // a live rig's front-end sets the safe levels on every exit path itself (and the
        // watchdog does when it cannot).
        self.hangs.clear();
        if self.lockstep {
            let _ = self.light.all_off();
        }
    }
}
