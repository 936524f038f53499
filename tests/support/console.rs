//! The console on the simulated scanner for the tests that drive `App` headless (keys in,
//! screens out): one way to build it, so that every such test runs the same console.

#![allow(dead_code)]

use std::path::PathBuf;

use brushcam::console::app::{App, AppOptions};
use brushcam::console::color::ColorMode;
use brushcam::console::devices::{MockModel, Rig, RigOptions};
use brushcam::console::logging::LogBuffer;
use brushcam::mosaic::EngineConfig;

/// The simulated scanner and the console's options; the default is the webcam, seed 3, steered
/// by keys, unpaced (frames as fast as the engine takes them), no calibration profiles.
pub struct Sim {
    pub model: MockModel,
    pub seed: u64,
    pub scripted: bool,
    pub engine: EngineConfig,
    pub calibration: Option<PathBuf>,
}

impl Default for Sim {
    fn default() -> Self {
        Sim {
            model: MockModel::Webcam,
            seed: 3,
            scripted: false,
            engine: EngineConfig::default(),
            calibration: None,
        }
    }
}

/// A console over the simulated scanner, its sessions in `sessions` (the engine not started).
pub fn console(sessions: PathBuf, sim: Sim) -> App {
    let rig = Rig::simulated(&RigOptions {
        model: sim.model,
        seed: sim.seed,
        paced: false,
        profiles: None,
        scripted: sim.scripted,
    })
    .expect("simulated rig");
    App::new(
        rig,
        AppOptions {
            sessions,
            engine: sim.engine,
            color_mode: ColorMode::TrueColor,
            calibration: sim.calibration,
        },
        LogBuffer::new(),
    )
}
