//! Scripted device tests: a small line-based language (documented in `tests/scripts/README.md`),
//! its parser, the runner that drives the camera, the LED controller, the engine and the
//! simulated scanner step by step, and JUnit XML reports.
//!
//! - [`parse`]: [`Script`], [`Step`], [`Command`] and [`ParseError`] (file:line:column);
//! - [`rig`]: the devices (lockstep mock camera, simulated LED controller behind a pty);
//! - [`run`]: [`Runner`], [`StepOutcome`], [`ScriptReport`];
//! - [`junit`]: JUnit XML for CI;
//! - `calibrate`: the `calibrate white` step on the rig's camera and lights;
//! - `relief`: the `relief white` and `relief capture` steps (directional light, issue 17).

mod calibrate;
mod calibrate_lens;
pub mod junit;
mod linearity;
pub mod modes;
pub mod parse;
mod relief;
pub mod rig;
pub mod run;

use std::path::PathBuf;

pub use parse::{load, parse, Command, ParseError, Script, Step};
pub use run::{fresh_run_dir, RunOptions, Runner, ScriptReport, StepOutcome, StepStatus};

/// Errors of running a script step; each names the device, file or value involved.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ScriptError {
    #[error(transparent)]
    Camera(#[from] crate::device::camera::CameraError),
    #[error(transparent)]
    Light(#[from] crate::device::light::LightError),
    #[error(transparent)]
    Engine(#[from] crate::mosaic::EngineError),
    #[error(transparent)]
    Session(#[from] crate::session::SessionError),
    #[error(transparent)]
    Sequence(#[from] crate::sequence::SequenceError),
    /// The white calibration failed (the error names the step and what it measured).
    #[error("calibration: {0}")]
    Calibration(#[from] crate::calibration::CalibrationError),
    /// A configuration file is unusable for a script.
    #[error("{}: {message}", path.display())]
    Config { path: PathBuf, message: String },
    /// The step needs something this rig or build does not have.
    #[error("{what}")]
    Unsupported { what: String },
    /// The step needs devices and none are connected.
    #[error("no devices connected (add `connect mock` or run with --mock / --config)")]
    NotConnected,
    /// A file could not be written.
    #[error("{}: {message}", path.display())]
    Io { path: PathBuf, message: String },
    /// The camera produced no frame in time.
    #[error("no frame from the camera within {seconds} s")]
    NoFrame { seconds: f64 },
    /// A typed feature value does not fit the feature (unit, range), in the unit typed.
    #[error(transparent)]
    Value(crate::device::camera::ValueError),
    /// A relief capture failed (the camera, the lights, the still detector, the solve, files).
    #[error("relief: {0}")]
    Relief(#[from] crate::scanner::relief::ReliefCaptureError),
    /// The step needs something an earlier step provides (the message says which).
    #[error("{what}")]
    Missing { what: String },
    /// The run was told to stop (SIGINT, SIGTERM) during the step.
    #[error("interrupted by signal {signal}")]
    Interrupted { signal: usize },
}

impl From<crate::scanner::ScannerError> for ScriptError {
    fn from(e: crate::scanner::ScannerError) -> Self {
        use crate::device::config::DeviceConfigError as D;
        use crate::scanner::ScannerError as S;
        match e {
            S::Camera(e) => ScriptError::Camera(e),
            S::Light(e) => ScriptError::Light(e),
            S::Engine(e) => ScriptError::Engine(e),
            S::Session(e) => ScriptError::Session(e),
            S::Devices(D::Light(e)) => ScriptError::Light(e),
            S::Devices(D::Camera(e)) | S::Devices(D::OpenCamera { source: e, .. }) => {
                ScriptError::Camera(e)
            }
            S::Devices(D::NoCamera { path }) => {
                let message = D::NoCamera { path: path.clone() }.to_string();
                ScriptError::Config { path, message }
            }
            S::Config { path, message } => ScriptError::Config { path, message },
            S::Unsupported { what } => ScriptError::Unsupported { what },
            other => ScriptError::Unsupported {
                what: other.to_string(),
            },
        }
    }
}

impl ScriptError {
    /// The error class `expect fail KIND` matches.
    pub fn fail_kind(&self) -> parse::FailKind {
        use crate::calibration::CalibrationError as Cal;
        use parse::FailKind as F;
        match self {
            ScriptError::Camera(e) | ScriptError::Calibration(Cal::Camera(e)) => camera_kind(e),
            ScriptError::Light(e) | ScriptError::Calibration(Cal::Light(e)) => light_kind(e),
            ScriptError::Relief(crate::scanner::relief::ReliefCaptureError::Camera(e)) => {
                camera_kind(e)
            }
            ScriptError::Relief(crate::scanner::relief::ReliefCaptureError::Light(e)) => {
                light_kind(e)
            }
            ScriptError::Missing { .. } => F::Config,
            ScriptError::Config { .. } => F::Config,
            ScriptError::Value(e) if e.is_out_of_range() => F::OutOfRange,
            ScriptError::Value(e) if e.is_not_supported() => F::NotSupported,
            ScriptError::Value(_) => F::Config,
            ScriptError::NotConnected => F::NotConnected,
            ScriptError::NoFrame { .. } => F::Timeout,
            ScriptError::Unsupported { .. } => F::NotSupported,
            _ => F::Device,
        }
    }
}

fn camera_kind(e: &crate::device::camera::CameraError) -> parse::FailKind {
    use crate::device::camera::ErrorKind as C;
    use parse::FailKind as F;
    match e.kind() {
        C::Timeout => F::Timeout,
        C::NotConnected => F::NotConnected,
        C::OutOfRange => F::OutOfRange,
        C::NotSupported => F::NotSupported,
        C::Lost => F::Lost,
        C::Config => F::Config,
        _ => F::Device,
    }
}

fn light_kind(e: &crate::device::light::LightError) -> parse::FailKind {
    use crate::device::light::ErrorKind as L;
    use parse::FailKind as F;
    match e.kind() {
        L::Timeout => F::Timeout,
        L::NotConnected => F::NotConnected,
        L::OutOfRange => F::OutOfRange,
        L::Config => F::Config,
        _ => F::Device,
    }
}
