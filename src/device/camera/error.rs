//! Camera errors: one enum for every backend, with a small [`ErrorKind`] callers can match on
//! without knowing which driver produced the error (embedded-hal's `kind()` pattern).

use std::time::Duration;

use super::feature::Feature;

/// What went wrong, without the details. Callers react to this (retry, reconnect, tell the user).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorKind {
    /// A device call did not return in time.
    Timeout,
    /// No device is open, or the device needs a reconnect before it can be used again.
    NotConnected,
    /// A value outside the feature's range.
    OutOfRange,
    /// The camera (or its quirk profile) does not offer this.
    NotSupported,
    /// The device refused or failed a call.
    Device,
    /// The device vanished (bus jam, unplugged); reconnect to resume.
    Lost,
    /// A frame arrived damaged.
    Corrupt,
    /// A configuration or profile file is wrong.
    Config,
}

/// Operation a timeout or failure refers to, when it is not a feature call.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Operation {
    Feature(Feature),
    Open,
    Identify,
    Modes,
    SetMode,
    Start,
    Stop,
    Frame,
    Reconnect,
}

impl std::fmt::Display for Operation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Operation::Feature(feat) => write!(f, "feature {feat}"),
            Operation::Open => f.write_str("open"),
            Operation::Identify => f.write_str("identify"),
            Operation::Modes => f.write_str("list video modes"),
            Operation::SetMode => f.write_str("set video mode"),
            Operation::Start => f.write_str("start streaming"),
            Operation::Stop => f.write_str("stop streaming"),
            Operation::Frame => f.write_str("next frame"),
            Operation::Reconnect => f.write_str("reconnect"),
        }
    }
}

/// Errors of the camera layer. Each names the device and the feature or operation involved.
#[derive(Debug, Clone, thiserror::Error)]
pub enum CameraError {
    /// A device call did not return within its timeout. The call may still be running on the
    /// device thread, so the camera needs a reconnect before further use.
    #[error("camera {device}: {operation} timed out after {timeout:?}")]
    Timeout {
        device: String,
        operation: Operation,
        timeout: Duration,
    },
    /// The device is not open, or an earlier hang or loss left it needing a reconnect.
    #[error("camera {device}: not connected ({reason})")]
    NotConnected { device: String, reason: String },
    /// A raw or absolute value outside the range the feature reports.
    #[error("camera {device}: {feature} value {value} is out of range [{min}, {max}]")]
    OutOfRange {
        device: String,
        feature: Feature,
        value: f64,
        min: f64,
        max: f64,
    },
    /// The camera, or the quirk profile overriding it, does not offer this.
    #[error("camera {device}: {what} is not supported")]
    NotSupported { device: String, what: String },
    /// The device (or its driver library) refused or failed the call; `reply` is its raw answer.
    #[error("camera {device}: {operation} failed: {reply}")]
    Device {
        device: String,
        operation: Operation,
        reply: String,
    },
    /// The device vanished from the bus; `reconnect()` may bring it back.
    #[error("camera {device}: device lost ({reason})")]
    Lost { device: String, reason: String },
    /// A frame arrived with the wrong size or flagged as damaged by the driver.
    #[error("camera {device}: corrupt frame {sequence}: {reason}")]
    Corrupt {
        device: String,
        sequence: u64,
        reason: String,
    },
    /// A camera profile or device configuration file is malformed.
    #[error("{path}:{line}: {message}")]
    Config {
        path: String,
        line: usize,
        message: String,
    },
}

impl CameraError {
    pub fn kind(&self) -> ErrorKind {
        match self {
            CameraError::Timeout { .. } => ErrorKind::Timeout,
            CameraError::NotConnected { .. } => ErrorKind::NotConnected,
            CameraError::OutOfRange { .. } => ErrorKind::OutOfRange,
            CameraError::NotSupported { .. } => ErrorKind::NotSupported,
            CameraError::Device { .. } => ErrorKind::Device,
            CameraError::Lost { .. } => ErrorKind::Lost,
            CameraError::Corrupt { .. } => ErrorKind::Corrupt,
            CameraError::Config { .. } => ErrorKind::Config,
        }
    }

    /// The feature this error is about, if any.
    pub fn feature(&self) -> Option<Feature> {
        match self {
            CameraError::Timeout {
                operation: Operation::Feature(f),
                ..
            }
            | CameraError::Device {
                operation: Operation::Feature(f),
                ..
            } => Some(*f),
            CameraError::OutOfRange { feature, .. } => Some(*feature),
            _ => None,
        }
    }

    pub fn not_supported(device: &str, what: impl Into<String>) -> Self {
        CameraError::NotSupported {
            device: device.to_string(),
            what: what.into(),
        }
    }

    pub fn device(device: &str, operation: Operation, reply: impl Into<String>) -> Self {
        CameraError::Device {
            device: device.to_string(),
            operation,
            reply: reply.into(),
        }
    }

    pub fn lost(device: &str, reason: impl Into<String>) -> Self {
        CameraError::Lost {
            device: device.to_string(),
            reason: reason.into(),
        }
    }
}
