//! The scanner layer beneath every front-end (the console, scripts and the CLI): what they share
//! of driving the devices and the engine, written once.
//! - [`rig`]: the devices, built from a device configuration file or the simulated scanner;
//! - [`batch`]: a recorded sequence through the scan step, sequential or pipelined on both cores;
//! - [`scan`]: the scan step a frame goes through (gaps, pipeline, engine, re-acquisition,
//!   counters, pose log) and the sinks it hands results to;
//! - [`live`]: the engine on its own thread (the console's), around the scan step;
//! - [`journal`]: the crash-safe session sink of that thread;
//! - [`calibration`]: the calibration's view of the rig (feature control and frame source);
//! - [`lend`]: lending the devices to a worker thread for one job (the console never waits);
//! - [`lens`]: frames of the lens calibration target (the simulated checkerboard on the mock);
//! - [`relief`]: the directional-light capture (stop and go, strobed) and the relief maps.
//!
//! Layering: front-ends -> `scanner` -> `device`, `mosaic`, `imaging`, `session`, `sequence`.

pub mod batch;
pub mod calibration;
pub mod journal;
pub mod lend;
pub mod lens;
pub mod linearity;
pub mod live;
mod preview;
pub mod relief;
pub mod rig;
pub mod scan;

pub use rig::{MockModel, MockSheet, Rig, RigOptions};
pub use scan::{ScanCounters, ScanSink, ScanStep, Scanned, StepOutcome};

use std::path::PathBuf;

/// Errors of the scanner layer.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ScannerError {
    /// The camera failed (the error names the device and feature).
    #[error(transparent)]
    Camera(#[from] crate::device::camera::CameraError),
    /// The light controller failed (the error names the port and command).
    #[error(transparent)]
    Light(#[from] crate::device::light::LightError),
    /// The device configuration file is unusable (the error names the file and the table).
    #[error(transparent)]
    Devices(#[from] crate::device::config::DeviceConfigError),
    #[error(transparent)]
    Engine(#[from] crate::mosaic::EngineError),
    /// A scan session could not be written.
    #[error(transparent)]
    Session(#[from] crate::session::SessionError),
    /// A configuration names something the rig cannot build.
    #[error("{}: {message}", path.display())]
    Config { path: PathBuf, message: String },
    /// The rig or this build lacks what was asked for.
    #[error("{what}")]
    Unsupported { what: String },
    /// A sink failed (a refiner, a recorder): what it says.
    #[error("{message}")]
    Sink { message: String },
}

/// Gray frames of a smooth random texture seen through a window moving `step` px per frame
/// (sequence numbers from 0), for the tests of the scan step and the engine thread.
#[cfg(test)]
pub(crate) fn test_frames(count: usize, step: i64) -> Vec<crate::imaging::Frame> {
    use crate::imaging::{Frame, PixelFormat};
    use std::time::Duration;
    let (tw, th) = (600usize, 200usize);
    let mut state = 7u32;
    let noise: Vec<f32> = (0..tw * th)
        .map(|_| {
            state = state.wrapping_mul(1664525).wrapping_add(1013904223);
            (state >> 24) as f32
        })
        .collect();
    // Box-blur the noise so that it is trackable texture, not pixel noise.
    let tex: Vec<u8> = (0..tw * th)
        .map(|i| {
            let (x, y) = ((i % tw) as i64, (i / tw) as i64);
            let mut s = 0.0;
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let (xx, yy) = (
                        (x + dx).clamp(0, tw as i64 - 1),
                        (y + dy).clamp(0, th as i64 - 1),
                    );
                    s += noise[yy as usize * tw + xx as usize];
                }
            }
            (s / 9.0) as u8
        })
        .collect();
    let (w, h) = (160usize, 120usize);
    (0..count)
        .map(|k| {
            let x0 = 20 + k as i64 * step;
            let data: Vec<u8> = (0..w * h)
                .map(|i| tex[(40 + i / w) * tw + (x0 as usize + i % w)])
                .collect();
            Frame::new(PixelFormat::Gray8, w as u32, h as u32, data)
                .unwrap()
                .with_meta(k as u64, Duration::from_millis(33 * k as u64))
        })
        .collect()
}
