//! The console's devices: a camera behind a [`CameraHandle`] and a light controller, either the
//! simulated scanner (mock camera rendering the built-in surface under the mock LEDs, steerable by
//! keys or following a scripted raster path) or the ones named in a device configuration file.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::device::camera::mock::{controller_lights, fixed_lights};
use crate::device::camera::{
    Camera, CameraError, CameraHandle, HandleOptions, MockControl, MockSpec, ProfileChoice,
    ProfileLibrary,
};
use crate::device::config::{DeviceConfig, DeviceConfigError};
use crate::device::light::{
    LightController, LightError, LightState, MockLightController, SegmentLevels,
    SerialLightController, TrackedLight, SAFE_LEVELS, WATCHDOG_TIMEOUT,
};
use crate::device::state::DeviceStore;
use crate::geometry::Pose;
use crate::sim::{CameraModel, LightLevels, SensorModel, Surface};

use super::ConsoleError;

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
}

/// How to build the simulated scanner.
#[derive(Debug, Clone)]
pub struct RigOptions {
    pub model: MockModel,
    pub seed: u64,
    /// Deliver frames at the frame rate in wall-clock time (the console) or as fast as asked (tests).
    pub paced: bool,
    /// Folder of camera quirk profiles (`configs/cameras`); `None`: the shipped folder if present.
    pub profiles: Option<PathBuf>,
    /// Start on the scripted path instead of key steering.
    pub scripted: bool,
}

impl Default for RigOptions {
    fn default() -> Self {
        RigOptions {
            model: MockModel::Fo323c,
            seed: 1,
            paced: true,
            profiles: None,
            scripted: false,
        }
    }
}

/// The light controller as the console holds it.
pub type Light = Box<dyn LightController + Send>;

/// Camera, light, and the simulated scanner's steering when there is one.
pub struct Rig {
    pub camera: CameraHandle,
    /// The controller behind a [`TrackedLight`]: every change it reports lands in `store`, and
    /// its watchdog is armed.
    pub light: Light,
    /// What the devices reported: the one state every view renders from.
    pub store: DeviceStore,
    /// Steering and fault injection of the simulated camera.
    pub mock: Option<MockControl>,
    /// What the simulated LEDs really emit.
    pub light_state: Option<LightState>,
    /// Camera pixels per millimetre on the surface.
    pub px_per_mm: f64,
    /// Where key steering starts (the surface's centre for the mock).
    pub home: Pose,
    /// The scripted raster path of the mock, in world poses.
    path: Arc<Vec<Pose>>,
    scripted: bool,
    /// What the console says the devices are.
    pub description: String,
    /// The simulated scanner's surface (the calibration wizard puts a paper stack under the
    /// simulated camera meanwhile, and this back afterwards).
    pub surface: Option<Arc<Surface>>,
    /// The device configuration file the rig came from, if any.
    pub config: Option<PathBuf>,
}

/// The shipped quirk profiles, if this is a source checkout.
fn default_profiles() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/cameras");
    dir.is_dir().then_some(dir)
}

/// `dir` first, then the profile search path (`ProfileLibrary::search`): an installed console
/// run from any folder still finds the shipped profiles.
fn profile_choice(dir: Option<&Path>) -> Result<ProfileChoice, ConsoleError> {
    Ok(ProfileChoice::Library(
        ProfileLibrary::search(dir).map_err(ConsoleError::Camera)?,
    ))
}

impl Rig {
    /// The simulated scanner: mock camera and mock light controller, no hardware.
    pub fn simulated(options: &RigOptions) -> Result<Rig, ConsoleError> {
        let light = MockLightController::default();
        let light_state = light.light_state();
        Self::simulated_with_light(options, Box::new(light), Some(light_state))
    }

    fn simulated_with_light(
        options: &RigOptions,
        light: Light,
        light_state: Option<LightState>,
    ) -> Result<Rig, ConsoleError> {
        let profiles = options.profiles.clone().or_else(default_profiles);
        let profile = profile_choice(profiles.as_deref())?;
        Self::simulated_camera(options, profile, 4, light, light_state)
    }

    /// The simulated camera (steerable) with `light`.
    fn simulated_camera(
        options: &RigOptions,
        profile: ProfileChoice,
        queue_capacity: usize,
        light: Light,
        light_state: Option<LightState>,
    ) -> Result<Rig, ConsoleError> {
        let (mut spec, model) = match options.model {
            MockModel::Fo323c => (MockSpec::fo323c(), CameraModel::fo323c()),
            MockModel::Webcam => (MockSpec::webcam(), CameraModel::webcam()),
        };
        spec.paced = options.paced;
        let surface = Arc::new(Surface::builtin(options.seed));
        let (cx, cy) = surface.world_centre();
        let home = Pose::new(cx, cy, 0.0);
        let px_per_mm = model.px_per_mm;
        let (w, h) = (model.width, model.height);
        let lights = match &light_state {
            Some(l) => controller_lights(l.clone()),
            // A real controller's light cannot reach the simulated camera: a fixed square light.
            None => fixed_lights(LightLevels::default()),
        };
        let control = MockControl::simulated(
            spec,
            surface.clone(),
            SensorModel::default(),
            options.seed,
            lights,
        );
        control.set_pose(home);
        let path = Arc::new(crate::sim::path::raster(&crate::sim::path::Raster {
            // An endless back-and-forth sweep: the raster, then the same poses backwards.
            frames: 900,
            view: (w, h),
            centre: (cx, cy),
            seed: options.seed,
            ..Default::default()
        }));
        let cam_control = control.clone();
        let opener: crate::device::camera::Opener =
            Arc::new(move || Ok(Box::new(cam_control.camera()) as Box<dyn Camera>));
        let camera = CameraHandle::open(
            opener,
            HandleOptions {
                label: "simulated camera".into(),
                profile,
                queue_capacity,
            },
        )
        .map_err(ConsoleError::Camera)?;
        let description = format!("simulated: {}", camera.identity());
        let (camera, light, store) = Self::connect(camera, light)?;
        let mut rig = Rig {
            camera,
            light,
            store,
            mock: Some(control),
            light_state,
            px_per_mm,
            home,
            path,
            scripted: false,
            description,
            surface: Some(surface),
            config: None,
        };
        rig.neutral_start()?;
        if options.scripted {
            rig.set_scripted(true);
        }
        Ok(rig)
    }

    /// From a device configuration file: its `[light]` table picks the controller (`port =
    /// "mock"` is the simulated one, anything else a serial port), its `[camera]` table the
    /// camera. A `mock:MODEL` camera is the steerable simulated scanner (seed and quirk profiles
    /// from the table; lit by the simulated controller when the light is `mock` too, else by a
    /// fixed square light); any other camera is opened for real and the steering keys are off.
    /// Errors name the file and the table.
    pub fn from_config(path: &Path, options: &RigOptions) -> Result<Rig, ConsoleError> {
        let config = DeviceConfig::load(path).map_err(ConsoleError::Devices)?;
        let (light, state): (Light, Option<LightState>) = if config.light.is_mock() {
            let l = MockLightController::from_config(&config.light);
            let s = l.light_state();
            (Box::new(l), Some(s))
        } else {
            let l = SerialLightController::open(&config.light).map_err(ConsoleError::Light)?;
            (Box::new(l), None)
        };
        let mut rig = match config.mock_model() {
            Some(name) => {
                let model = MockModel::from_name(name).ok_or_else(|| {
                    ConsoleError::Devices(DeviceConfigError::Camera(CameraError::Config {
                        path: path.display().to_string(),
                        line: 0,
                        message: format!("mock model `{name}`: expected fo323c or webcam"),
                    }))
                })?;
                let opts = RigOptions {
                    model,
                    seed: config.camera.seed,
                    ..options.clone()
                };
                let profile = config.profile_choice().map_err(ConsoleError::Devices)?;
                let mut rig =
                    Self::simulated_camera(&opts, profile, config.camera.queue, light, state)?;
                rig.description = format!("{} (config {})", rig.description, path.display());
                rig
            }
            None => Self::real(&config, light)?,
        };
        rig.config = Some(path.to_path_buf());
        Ok(rig)
    }

    /// A real camera from `config`'s `[camera]` table: no steering, no simulated surface; the
    /// camera keeps its own settings, the square light starts at half power.
    fn real(config: &DeviceConfig, light: Light) -> Result<Rig, ConsoleError> {
        let camera = config.open_camera().map_err(ConsoleError::Devices)?;
        let description = format!("{} (config {})", camera.identity(), config.path.display());
        let (camera, light, store) = Self::connect(camera, light)?;
        let mut rig = Rig {
            camera,
            light,
            store,
            mock: None,
            light_state: None,
            // Nothing in the table says; the thesis scanner's optics (FO323C, ~18 px/mm).
            px_per_mm: CameraModel::fo323c().px_per_mm,
            home: Pose::default(),
            path: Arc::new(Vec::new()),
            scripted: false,
            description,
            surface: None,
            config: None,
        };
        rig.light
            .set_all(SegmentLevels::new(8, 8, 8, 8, 0))
            .map_err(ConsoleError::Light)?;
        Ok(rig)
    }

    /// One store for both devices; the light's watchdog armed ([`WATCHDOG_TIMEOUT`], falling to
    /// [`SAFE_LEVELS`]) so that the lights go safe if this process dies.
    fn connect(
        mut camera: CameraHandle,
        light: Light,
    ) -> Result<(CameraHandle, Light, DeviceStore), ConsoleError> {
        let store = DeviceStore::new();
        camera.set_store(store.clone());
        let light = TrackedLight::connect(light, store.clone(), WATCHDOG_TIMEOUT)
            .map_err(ConsoleError::Light)?;
        Ok((camera, Box::new(light), store))
    }

    /// Sets the lights to their safe levels (a clean exit, a signal); the watchdog does it if
    /// the process is killed.
    pub fn make_lights_safe(&mut self) -> Result<(), LightError> {
        self.light.set_all(SAFE_LEVELS)
    }

    /// Reads every camera feature and the light levels back into the store.
    pub fn read_back_all(&mut self) -> Result<(), ConsoleError> {
        let cam = self.camera.read_back_all().map(|_| ());
        let light = self.light.get().map(|_| ());
        cam.map_err(ConsoleError::Camera)?;
        light.map_err(ConsoleError::Light)
    }

    /// The camera is the simulated one (steering keys and the scripted path work).
    pub fn is_simulated(&self) -> bool {
        self.mock.is_some()
    }

    /// Settings that give a well-exposed simulated frame: 1 ms shutter and the square light at
    /// about half power, ring off.
    fn neutral_start(&mut self) -> Result<(), ConsoleError> {
        use crate::device::camera::Feature;
        let info = self
            .camera
            .feature_info(Feature::Shutter)
            .map_err(ConsoleError::Camera)?;
        if info.absolute.is_some() {
            if let Err(e) = self.camera.set_absolute(Feature::Shutter, 0.001) {
                tracing::warn!("initial shutter: {e}");
            }
        } else if let Err(e) = self.camera.set_raw(Feature::Shutter, 1000) {
            tracing::warn!("initial shutter: {e}");
        }
        self.light
            .set_all(SegmentLevels::new(8, 8, 8, 8, 0))
            .map_err(ConsoleError::Light)?;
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
}
