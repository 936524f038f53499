//! Wire protocol of the brushcam LED power controller, and the controller's reference firmware logic.
//!
//! `no_std` and allocation-free so that the same code runs in the controller firmware and in the host:
//! - [`frame`]: ASCII line framing with CRC-16, the incremental [`frame::Decoder`] and the encoder;
//! - [`message`]: typed requests and replies ([`Request`], [`Reply`]) on top of frames;
//! - [`device`]: the reference device, a byte-in/byte-out state machine over a [`device::Channels`]
//!   trait, with watchdog, strobe and saved defaults.
//!
//! The wire format is specified in `PROTOCOL.md` beside this crate.
#![cfg_attr(not(feature = "std"), no_std)]
#![forbid(unsafe_code)]

pub mod device;
pub mod frame;
pub mod message;

pub use device::{Channels, Defaults, Device, DeviceConfig, Storage};
pub use frame::{DecodeError, Decoder, Frame, FrameKind, Line};
pub use message::{
    ChannelStatus, DeviceError, Fault, Identity, Levels, ParseError, Reply, Request, Status, Strobe,
};

/// Protocol version spoken by this crate; reported by `identify`, checked by hosts.
pub const PROTOCOL_VERSION: u8 = 1;
/// Most channels a controller can have (the wire format and the fixed buffers are sized for this).
pub const MAX_CHANNELS: usize = 8;
/// Most patterns in one strobe sequence.
pub const MAX_PATTERNS: usize = 8;
/// Default number of steps per channel (levels `0..=15`), as on the CCS PD-3024-4's rotary switches.
pub const DEFAULT_STEPS: u8 = 16;
