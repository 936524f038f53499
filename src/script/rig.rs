//! The devices a script drives: a camera behind a [`CameraHandle`] (the simulated one in lockstep,
//! so a script run is reproducible frame for frame) and the LED controller (the simulated one
//! behind a pseudo-terminal, so faults go through the real serial driver).

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use crossbeam_channel::{Receiver, Sender};

use crate::device::camera::mock::controller_lights;
use crate::device::camera::open::CameraSpec;
use crate::device::camera::{
    Camera, CameraError, CameraHandle, CameraIdentity, Feature, FeatureInfo, FeatureMode,
    HandleOptions, MockCamera, MockControl, Operation, ProfileChoice, ProfileLibrary, VideoMode,
};
use crate::device::light::mock::MockOptions;
use crate::device::light::{
    FaultPlan, LightConfig, LightController, LightError, Reply, Request, SegmentMap,
    SerialLightController,
};
use crate::geometry::Pose;
use crate::imaging::Frame;
use crate::sim::{CameraModel, SensorModel, Surface};

use super::ScriptError;

/// A mock camera that renders a frame only when the script grants one: the handle's device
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
    fn start(&mut self) -> Result<(), CameraError> {
        self.inner.start()
    }
    fn stop(&mut self) -> Result<(), CameraError> {
        self.inner.stop()
    }
    fn next_frame(&mut self, timeout: Duration) -> Result<Frame, CameraError> {
        match self.credits.recv_timeout(timeout.min(CREDIT_POLL)) {
            Ok(()) => self.inner.next_frame(timeout),
            Err(_) => Err(CameraError::Timeout {
                device: "mock".into(),
                operation: Operation::Frame,
                timeout: timeout.min(CREDIT_POLL),
            }),
        }
    }
    fn reconnect(&mut self) -> Result<(), CameraError> {
        self.inner.reconnect()
    }
}

/// The light controller of a rig.
// One per rig, built once and never moved in a loop: boxing the large variant buys nothing.
#[allow(clippy::large_enum_variant)]
pub enum LightLink {
    /// The simulated controller behind a pseudo-terminal, with line faults.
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
            #[cfg(unix)]
            LightLink::Pty { controller, .. } => controller.believed_levels(),
            LightLink::Serial(c) => c.believed_levels(),
        }
    }

    pub fn retries(&self) -> u64 {
        match self {
            #[cfg(unix)]
            LightLink::Pty { controller, .. } => controller.stats().retries,
            LightLink::Serial(c) => c.stats().retries,
        }
    }

    /// The simulated device's real levels, when there is one (tests compare them with belief).
    pub fn device_levels(&self) -> Option<firmware_protocol::Levels> {
        match self {
            #[cfg(unix)]
            LightLink::Pty { mock, .. } => Some(mock.device().levels()),
            LightLink::Serial(_) => None,
        }
    }
}

impl LightController for LightLink {
    fn transact(&mut self, request: &Request) -> Result<Reply, LightError> {
        match self {
            #[cfg(unix)]
            LightLink::Pty { controller, .. } => controller.transact(request),
            LightLink::Serial(c) => c.transact(request),
        }
    }
    fn segments(&self) -> SegmentMap {
        match self {
            #[cfg(unix)]
            LightLink::Pty { controller, .. } => controller.segments(),
            LightLink::Serial(c) => c.segments(),
        }
    }
}

/// Camera, light and the simulated scanner's controls.
pub struct Rig {
    pub camera: CameraHandle,
    pub light: LightLink,
    /// Steering, truth and fault injection of the simulated camera.
    pub mock: Option<MockControl>,
    /// Frame credits of the lockstep mock (sender, and a receiver to drain unused ones).
    pub credits: Option<(Sender<()>, Receiver<()>)>,
    pub mode: VideoMode,
    pub px_per_mm: f64,
    /// Centre of the simulated surface, world pixels.
    pub centre: (f64, f64),
    pub description: String,
    /// Hang gates the script holds.
    pub hangs: Vec<crate::device::camera::mock::HangGate>,
}

/// The quirk profiles: `dir` first when it exists, then the search path
/// ([`ProfileLibrary::search`]).
fn profile_choice(dir: Option<&Path>) -> Result<ProfileChoice, ScriptError> {
    let dir = dir.filter(|d| {
        let there = d.is_dir();
        if !there {
            tracing::warn!(
                "profile folder {} not found; using the profile search path",
                d.display()
            );
        }
        there
    });
    Ok(ProfileChoice::Library(ProfileLibrary::search(dir)?))
}

#[cfg(unix)]
fn pty_light(config: &LightConfig, seed: u64) -> Result<LightLink, ScriptError> {
    let plan = FaultPlan {
        seed,
        ..FaultPlan::default()
    };
    let (mock, port) =
        crate::device::light::PtyMock::spawn(MockOptions::from_config(config), plan)?;
    let name = mock.port_name().to_string();
    let controller = SerialLightController::new(port, &name, config)?;
    Ok(LightLink::Pty {
        mock,
        controller,
        plan,
    })
}

#[cfg(not(unix))]
fn pty_light(_config: &LightConfig, _seed: u64) -> Result<LightLink, ScriptError> {
    Err(ScriptError::Unsupported {
        what: "the simulated light controller needs pseudo-terminals (Unix)".into(),
    })
}

impl Rig {
    /// The simulated scanner: lockstep mock camera over the built-in page (or a white target),
    /// lit by the simulated LED controller through a pty.
    pub fn simulated(
        model: &str,
        seed: u64,
        white: bool,
        light: &LightConfig,
        profiles: Option<&Path>,
    ) -> Result<Rig, ScriptError> {
        let mut spec = CameraSpec::mock_spec(model)?;
        spec.paced = false;
        let camera_model = match model {
            "webcam" => CameraModel::webcam(),
            _ => CameraModel::fo323c(),
        };
        let surface = Arc::new(if white {
            Surface::white_paper(seed)
        } else {
            Surface::builtin(seed)
        });
        let centre = surface.world_centre();
        let light = pty_light(light, seed)?;
        let state = match &light {
            #[cfg(unix)]
            LightLink::Pty { mock, .. } => mock.device().light_state(),
            LightLink::Serial(_) => unreachable!("pty_light builds the simulated controller"),
        };
        let mode = spec.mode.clone();
        let control = MockControl::simulated(
            spec,
            surface,
            SensorModel::default(),
            seed,
            controller_lights(state),
        );
        control.set_pose(Pose::new(centre.0, centre.1, 0.0));
        let (tx, rx) = crossbeam_channel::unbounded::<()>();
        let (cam_control, cam_rx) = (control.clone(), rx.clone());
        let opener: crate::device::camera::Opener = Arc::new(move || {
            Ok(Box::new(Lockstep {
                inner: cam_control.camera(),
                credits: cam_rx.clone(),
            }) as Box<dyn Camera>)
        });
        let camera = CameraHandle::open(
            opener,
            HandleOptions {
                label: format!("mock:{model}"),
                profile: profile_choice(profiles)?,
                queue_capacity: 8,
            },
        )?;
        let description = format!("simulated {model} (seed {seed})");
        let mut rig = Rig {
            camera,
            light,
            mock: Some(control),
            credits: Some((tx, rx)),
            mode,
            px_per_mm: camera_model.px_per_mm,
            centre,
            description,
            hangs: Vec::new(),
        };
        rig.neutral_start()?;
        rig.camera.start()?;
        Ok(rig)
    }

    /// The devices of a configuration file: its `[light]` and `[camera]` tables (read and the
    /// real camera opened by the loader the console shares, `device::config`).
    pub fn from_config(path: &Path) -> Result<Rig, ScriptError> {
        use crate::device::config::{DeviceConfig, DeviceConfigError as E};
        let config = DeviceConfig::load(path).map_err(|e| match e {
            E::Light(e) => ScriptError::Light(e),
            E::Camera(e) => ScriptError::Camera(e),
            other => ScriptError::Config {
                path: path.to_path_buf(),
                message: other.to_string(),
            },
        })?;
        let (light, camera) = (&config.light, &config.camera);
        match &camera.camera {
            CameraSpec::Mock { model } if light.is_mock() => {
                let mut rig =
                    Rig::simulated(model, camera.seed, false, light, Some(&camera.profiles))?;
                rig.description = format!("{} (config {})", rig.description, path.display());
                Ok(rig)
            }
            _ => {
                let link = if light.is_mock() {
                    pty_light(light, camera.seed)?
                } else {
                    LightLink::Serial(Box::new(SerialLightController::open(light)?))
                };
                let mut handle = config.open_camera().map_err(|e| match e {
                    E::OpenCamera { source, .. } | E::Camera(source) => ScriptError::Camera(source),
                    other => ScriptError::Config {
                        path: path.to_path_buf(),
                        message: other.to_string(),
                    },
                })?;
                let mode = handle.current_mode()?;
                handle.start()?;
                Ok(Rig {
                    description: format!("{} (config {})", handle.identity(), path.display()),
                    camera: handle,
                    light: link,
                    mock: None,
                    credits: None,
                    mode,
                    px_per_mm: CameraModel::fo323c().px_per_mm,
                    centre: (0.0, 0.0),
                    hangs: Vec::new(),
                })
            }
        }
    }

    /// A well-exposed start: 1 ms shutter, the square light at half power, ring off.
    fn neutral_start(&mut self) -> Result<(), ScriptError> {
        let info = self.camera.feature_info(Feature::Shutter)?;
        let r = if info.absolute.is_some() {
            self.camera.set_absolute(Feature::Shutter, 0.001)
        } else {
            self.camera.set_raw(Feature::Shutter, 1000)
        };
        if let Err(e) = r {
            tracing::warn!("initial shutter: {e}");
        }
        self.light
            .set_all(crate::device::light::SegmentLevels::new(8, 8, 8, 8, 0))?;
        Ok(())
    }

    /// Changes the simulated line's faults.
    pub fn set_light_plan(&mut self, f: impl FnOnce(&mut FaultPlan)) -> Result<(), ScriptError> {
        match &mut self.light {
            #[cfg(unix)]
            LightLink::Pty { mock, plan, .. } => {
                f(plan);
                mock.set_plan(*plan);
                Ok(())
            }
            LightLink::Serial(_) => Err(ScriptError::Unsupported {
                what: "line faults need the simulated light controller".into(),
            }),
        }
    }
}

impl Drop for Rig {
    fn drop(&mut self) {
        // Release any hang so the device thread can end, and leave the lights off.
        self.hangs.clear();
        let _ = self.light.all_off();
    }
}
