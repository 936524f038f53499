//! The console on the simulated scanner for the tests that drive `App` headless (keys in,
//! screens out): one way to build it, so that every such test runs the same console.

#![allow(dead_code)]

use std::path::PathBuf;

use brushcam::console::app::{App, AppOptions};
use brushcam::console::color::ColorMode;
use brushcam::console::devices::{MockModel, MockSheet, Rig, RigOptions};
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
    /// Frames at the camera's 30 fr/s, as the real console gets them, instead of as fast as
    /// the engine takes them.
    pub paced: bool,
    /// What lies under the simulated camera.
    pub sheet: MockSheet,
}

impl Default for Sim {
    fn default() -> Self {
        Sim {
            model: MockModel::Webcam,
            seed: 3,
            scripted: false,
            engine: EngineConfig::default(),
            calibration: None,
            paced: false,
            sheet: MockSheet::Document,
        }
    }
}

/// A console over the simulated scanner, its sessions in `sessions` (the engine not started).
pub fn console(sessions: PathBuf, sim: Sim) -> App {
    let rig = Rig::simulated(&RigOptions {
        model: sim.model,
        seed: sim.seed,
        paced: sim.paced,
        profiles: None,
        scripted: sim.scripted,
        sheet: sim.sheet,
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

/// The whole console screen as text, drawn headless at `width` x `height` cells.
pub fn screen(app: &mut App, width: u16, height: u16) -> String {
    let area = ratatui::layout::Rect::new(0, 0, width, height);
    let mut buf = ratatui::buffer::Buffer::empty(area);
    brushcam::console::ui::Ui::new().draw(app, area, &mut buf);
    (0..area.height)
        .map(|y| {
            (0..area.width)
                .map(|x| buf[(x, y)].symbol().to_string())
                .collect::<String>()
                + "\n"
        })
        .collect()
}

/// Ticks the console (device jobs answer on the worker thread; overlays measure tapped frames)
/// until its 200x60 screen shows `want`, at most `tries` ticks about 10 ms apart (a bounded poll
/// of the state: the capture and engine threads get the core meanwhile). The screen that showed
/// it, or `Err` with the last screen.
pub fn until_shown(app: &mut App, want: &str, tries: usize) -> Result<String, String> {
    let mut text = String::new();
    for _ in 0..tries {
        app.tick(std::time::Instant::now());
        app.settle();
        text = screen(app, 200, 60);
        if text.contains(want) {
            return Ok(text);
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    Err(text)
}
