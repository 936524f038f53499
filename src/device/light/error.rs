//! Errors of the light controller layer, and the small [`ErrorKind`] callers react to.

use std::path::PathBuf;

use firmware_protocol::DeviceError;

/// What kind of failure, independent of the controller (embedded-hal style).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorKind {
    /// The device did not answer in time, even after retries.
    Timeout,
    /// The port could not be opened, or went away (unplugged).
    NotConnected,
    /// A level, channel or value outside what the device or the wire allows.
    OutOfRange,
    /// The device speaks another protocol (version), or answered nonsense.
    Protocol,
    /// The device refused the request for another reason (fault, storage, state).
    Refused,
    /// A configuration file or argument is wrong.
    Config,
    Other,
}

/// Errors of the LED light controller.
#[derive(Debug, thiserror::Error)]
pub enum LightError {
    /// The serial port could not be opened.
    #[error("cannot open LED controller port {port}")]
    Open {
        port: String,
        #[source]
        source: serialport::Error,
    },
    /// Reading or writing the port failed; the device is unplugged or the port closed.
    #[error("LED controller on {port} disconnected during {command}")]
    Disconnected {
        port: String,
        command: &'static str,
        #[source]
        source: std::io::Error,
    },
    /// No valid reply after every attempt. `received` is what came back, if anything (raw bytes).
    #[error("LED controller on {port} did not answer {command} after {attempts} attempts ({timeout_ms} ms each){}", received_note(.received))]
    Timeout {
        port: String,
        command: &'static str,
        attempts: u32,
        timeout_ms: u64,
        received: String,
    },
    /// The device refused the request and changed nothing.
    #[error("LED controller on {port} refused {command}: {error} (reply {raw})")]
    Refused {
        port: String,
        command: &'static str,
        error: DeviceError,
        raw: String,
    },
    /// The device answers with another protocol version.
    #[error("LED controller on {port} speaks protocol version {found}, brushcam speaks {expected} (identify reply {raw})")]
    ProtocolVersion {
        port: String,
        found: u8,
        expected: u8,
        raw: String,
    },
    /// The device has fewer channels than the segment map uses.
    #[error("LED controller on {port} has {found} channels, the segment map needs {needed}")]
    ChannelCount {
        port: String,
        found: usize,
        needed: u8,
    },
    /// A CRC-valid reply that is not the expected answer.
    #[error("unexpected reply to {command}: {reply}")]
    UnexpectedReply {
        command: &'static str,
        reply: String,
    },
    /// A value the wire cannot carry.
    #[error("{what} {value} out of range (max {max})")]
    OutOfRange { what: String, value: u64, max: u64 },
    #[error("unknown light segment {name:?} (north, east, south, west, ring)")]
    UnknownSegment { name: String },
    #[error("bad segment map: {reason}")]
    BadSegmentMap { reason: String },
    /// A configuration file is unreadable or wrong; `line` is 1-based, 0 when unknown.
    #[error("{}:{line}: {message}", file.display())]
    Config {
        file: PathBuf,
        line: usize,
        message: String,
    },
}

fn received_note(received: &str) -> String {
    if received.is_empty() {
        String::from("; nothing received: device absent or silent")
    } else {
        format!("; received {received}")
    }
}

impl LightError {
    pub fn kind(&self) -> ErrorKind {
        match self {
            LightError::Open { .. } | LightError::Disconnected { .. } => ErrorKind::NotConnected,
            LightError::Timeout { .. } => ErrorKind::Timeout,
            LightError::Refused { error, .. } => match error {
                DeviceError::LevelAboveMax { .. }
                | DeviceError::NoSuchChannel { .. }
                | DeviceError::ChannelCount { .. } => ErrorKind::OutOfRange,
                _ => ErrorKind::Refused,
            },
            LightError::ProtocolVersion { .. }
            | LightError::UnexpectedReply { .. }
            | LightError::ChannelCount { .. } => ErrorKind::Protocol,
            LightError::OutOfRange { .. } => ErrorKind::OutOfRange,
            LightError::UnknownSegment { .. }
            | LightError::BadSegmentMap { .. }
            | LightError::Config { .. } => ErrorKind::Config,
        }
    }
}
