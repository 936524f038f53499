//! The terminal instrument console (`brushcam console`): the operator's one screen for camera,
//! lights, histogram, the live half-block mosaic preview and tracking feedback.
//!
//! Data flows one way (bottom's collector pattern): camera -> drop-oldest queue -> engine thread
//! -> snapshot slot -> console; the console sends commands back on their own channel and never
//! blocks the engine. The app state ([`app::App`]) is separate from drawing ([`ui`]), so it is
//! tested without a terminal; [`run`] owns the terminal.
//!
//! - [`color`], [`halfblock`], [`view`]: the preview widget and its view state; [`graphics`]: the
//!   sharper kitty / sixel preview where the terminal speaks one;
//! - [`speed`]: the hand-speed guard of thesis Eq. 22 and the tracker search window;
//! - [`action`]: operator actions and their key bindings;
//! - [`component`]: the `Component` trait panels and overlays implement;
//! - [`panels`]: camera, light, histogram, preview, status, log, help, confirm;
//! - [`devices`]: the simulated scanner rig and the device wrappers;
//! - [`session`]: saving the mosaic, poses and settings to a session folder;
//! - [`logging`]: `tracing` into the log pane and a log file;
//! - [`app`], [`ui`], [`run`]: state, layout, and the terminal loop.

pub mod action;
pub mod app;
pub mod color;
pub mod component;
pub mod devices;
pub mod engine_link;
pub mod graphics;
pub mod halfblock;
pub mod logging;
pub mod panels;
pub mod record;
pub mod run;
pub mod session;
pub mod speed;
pub mod state;
pub mod tty;
pub mod ui;
pub mod view;

use std::path::{Path, PathBuf};

/// Errors of the console.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConsoleError {
    /// A file or folder could not be written or read.
    #[error("{path}: {message}")]
    Io { path: PathBuf, message: String },
    /// The camera failed (the error names the device and feature).
    #[error(transparent)]
    Camera(crate::device::camera::CameraError),
    /// The light controller failed (the error names the port and command).
    #[error(transparent)]
    Light(crate::device::light::LightError),
    /// The device configuration file is missing a table, has a bad one, or names a camera that
    /// cannot be opened (the error names the file and the table).
    #[error(transparent)]
    Devices(crate::device::config::DeviceConfigError),
    /// The engine refused its configuration or the frame size.
    #[error(transparent)]
    Engine(crate::mosaic::EngineError),
    /// The mosaic could not be written.
    #[error(transparent)]
    Export(crate::mosaic::export::ExportError),
    /// The mosaic file could not be written (streamed tile by tile).
    #[error(transparent)]
    Output(crate::output::OutputError),
    /// The settings could not be serialised.
    #[error("settings.toml: {message}")]
    Settings { message: String },
    /// The engine did not answer an export request in time.
    #[error("the engine did not hand over the mosaic within {seconds} s")]
    EngineTimeout { seconds: f64 },
    /// The terminal could not be set up or drawn to.
    #[error("terminal: {message}")]
    Terminal { message: String },
}

impl From<crate::scanner::ScannerError> for ConsoleError {
    fn from(e: crate::scanner::ScannerError) -> Self {
        use crate::scanner::ScannerError as S;
        match e {
            S::Camera(e) => ConsoleError::Camera(e),
            S::Light(e) => ConsoleError::Light(e),
            S::Devices(e) => ConsoleError::Devices(e),
            S::Engine(e) => ConsoleError::Engine(e),
            S::Session(e) => ConsoleError::Io {
                path: std::path::PathBuf::from("scan session"),
                message: e.to_string(),
            },
            S::Config { path, message } => ConsoleError::Io { path, message },
            other => ConsoleError::Terminal {
                message: other.to_string(),
            },
        }
    }
}

impl ConsoleError {
    pub fn io(path: &Path, e: std::io::Error) -> Self {
        ConsoleError::Io {
            path: path.to_path_buf(),
            message: e.to_string(),
        }
    }
}
