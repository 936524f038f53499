//! The LED light controller: the [`LightController`] trait over named [`Segment`]s, the serial
//! driver, the simulated controllers and the `[light]` table of a device configuration file.
//!
//! - [`error`]: [`LightError`] and its [`ErrorKind`];
//! - [`config`]: [`LightConfig`], the `[light]` table (port, baud, timeouts, segment -> channel map);
//! - [`client`]: the protocol client shared by every controller (sequence numbers, retries, belief);
//! - [`serial`]: [`SerialLightController`] over the `serialport` crate;
//! - [`tracked`]: [`TrackedLight`], any controller publishing what it reports to the device-state
//!   store, with the watchdog armed on connect;
//! - [`mock`]: the reference device from `firmware-protocol` in-process ([`MockLightController`]) or
//!   behind a pseudo-terminal ([`PtyMock`]), with fault injection, and [`LightState`], the handle the
//!   simulated camera samples to see what the LEDs actually emit.
//!
//! The wire protocol lives in the `firmware-protocol` crate (see its `PROTOCOL.md`).

pub mod client;
pub mod config;
pub mod error;
pub mod mock;
pub mod serial;
pub mod tracked;

use std::fmt;
use std::str::FromStr;
use std::time::Duration;

pub use config::LightConfig;
pub use error::{ErrorKind, LightError};
pub use firmware_protocol::{
    ChannelStatus, DeviceError, Fault, Identity, Levels, Reply, Request, Status,
};
pub use mock::{FaultPlan, LightState, MockDevice, MockLightController, PtyMock};
pub use serial::{Port, SerialLightController};
pub use tracked::{TrackedLight, SAFE_LEVELS, WATCHDOG_TIMEOUT};

/// One light of the scanner: the four grazing segments of the square light and the ring light.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum Segment {
    North,
    East,
    South,
    West,
    Ring,
}

impl Segment {
    pub const ALL: [Segment; 5] = [
        Segment::North,
        Segment::East,
        Segment::South,
        Segment::West,
        Segment::Ring,
    ];
    /// The four grazing-angle segments of the square light, clockwise from north.
    pub const SQUARE: [Segment; 4] = [Segment::North, Segment::East, Segment::South, Segment::West];

    pub const fn index(self) -> usize {
        self as usize
    }

    pub const fn name(self) -> &'static str {
        match self {
            Segment::North => "north",
            Segment::East => "east",
            Segment::South => "south",
            Segment::West => "west",
            Segment::Ring => "ring",
        }
    }
}

impl fmt::Display for Segment {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Segment {
    type Err = LightError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "north" | "n" => Ok(Segment::North),
            "east" | "e" => Ok(Segment::East),
            "south" | "s" => Ok(Segment::South),
            "west" | "w" => Ok(Segment::West),
            "ring" | "r" => Ok(Segment::Ring),
            _ => Err(LightError::UnknownSegment {
                name: s.to_string(),
            }),
        }
    }
}

/// One level per segment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct SegmentLevels(pub [u8; 5]);

impl SegmentLevels {
    pub const OFF: SegmentLevels = SegmentLevels([0; 5]);

    pub const fn new(north: u8, east: u8, south: u8, west: u8, ring: u8) -> Self {
        SegmentLevels([north, east, south, west, ring])
    }

    /// `level` on `segment`, everything else off.
    pub fn only(segment: Segment, level: u8) -> Self {
        let mut l = Self::OFF;
        l[segment] = level;
        l
    }

    pub fn iter(&self) -> impl Iterator<Item = (Segment, u8)> + '_ {
        Segment::ALL.iter().map(move |&s| (s, self[s]))
    }
}

impl std::ops::Index<Segment> for SegmentLevels {
    type Output = u8;
    fn index(&self, s: Segment) -> &u8 {
        &self.0[s.index()]
    }
}

impl std::ops::IndexMut<Segment> for SegmentLevels {
    fn index_mut(&mut self, s: Segment) -> &mut u8 {
        &mut self.0[s.index()]
    }
}

/// Which controller channel drives each segment, and how many channels the controller has.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SegmentMap {
    channel: [u8; 5],
    channels: u8,
}

impl Default for SegmentMap {
    /// north 0, east 1, south 2, west 3, ring 4 on a five-channel controller.
    fn default() -> Self {
        SegmentMap {
            channel: [0, 1, 2, 3, 4],
            channels: 5,
        }
    }
}

impl SegmentMap {
    /// `channel[segment.index()]` drives `segment`; the controller has `channels` channels. Fails if two
    /// segments share a channel or a channel is out of range.
    pub fn new(channel: [u8; 5], channels: u8) -> Result<SegmentMap, LightError> {
        if channels == 0 || channels as usize > firmware_protocol::MAX_CHANNELS {
            return Err(LightError::BadSegmentMap {
                reason: format!("{channels} channels (1..=8 supported)"),
            });
        }
        for (i, &c) in channel.iter().enumerate() {
            if c >= channels {
                return Err(LightError::BadSegmentMap {
                    reason: format!(
                        "{} on channel {c}, controller has {channels}",
                        Segment::ALL[i]
                    ),
                });
            }
            if let Some(j) = channel[..i].iter().position(|&d| d == c) {
                return Err(LightError::BadSegmentMap {
                    reason: format!(
                        "{} and {} both on channel {c}",
                        Segment::ALL[j],
                        Segment::ALL[i]
                    ),
                });
            }
        }
        Ok(SegmentMap { channel, channels })
    }

    pub fn channel(&self, s: Segment) -> u8 {
        self.channel[s.index()]
    }

    pub fn channels(&self) -> u8 {
        self.channels
    }

    /// The segment on `channel`, if any.
    pub fn segment(&self, channel: u8) -> Option<Segment> {
        Segment::ALL
            .into_iter()
            .find(|&s| self.channel(s) == channel)
    }

    /// Per-channel levels for these segment levels (unmapped channels off).
    pub fn to_channels(&self, levels: &SegmentLevels) -> Levels {
        let mut l = Levels::zeros(self.channels as usize);
        for (s, v) in levels.iter() {
            l.as_mut_slice()[self.channel(s) as usize] = v;
        }
        l
    }

    /// Segment levels from per-channel levels (a missing channel reads as 0).
    pub fn to_segments(&self, levels: &Levels) -> SegmentLevels {
        let mut out = SegmentLevels::OFF;
        for s in Segment::ALL {
            out[s] = levels.get(self.channel(s) as usize).unwrap_or(0);
        }
        out
    }
}

/// An LED power controller.
///
/// One required method, [`transact`](LightController::transact), which sends one request and returns
/// the device's reply (a refusal is an `Err`); everything else is a default method on top of it, so a
/// controller only has to move protocol messages.
pub trait LightController {
    /// Sends `request`, waits for the matching reply (retrying when the link loses or corrupts it) and
    /// returns it; a device refusal is [`LightError::Refused`].
    fn transact(&mut self, request: &Request) -> Result<Reply, LightError>;

    /// The segment -> channel map.
    fn segments(&self) -> SegmentMap;

    /// Model, firmware, protocol version, channels, steps and per-channel maxima.
    fn identify(&mut self) -> Result<Identity, LightError> {
        match self.transact(&Request::Identify)? {
            Reply::Identity(id) => Ok(id),
            other => Err(unexpected("identify", other)),
        }
    }

    /// Sets one segment's level (`0` = off).
    fn set(&mut self, segment: Segment, level: u8) -> Result<(), LightError> {
        self.set_channel(self.segments().channel(segment), level)
    }

    /// Sets one channel's level.
    fn set_channel(&mut self, channel: u8, level: u8) -> Result<(), LightError> {
        ack(
            self.transact(&Request::SetLevel { channel, level })?,
            b'S',
            "set",
        )
    }

    /// Sets every segment at once; the device applies all levels or none.
    fn set_all(&mut self, levels: SegmentLevels) -> Result<(), LightError> {
        let l = self.segments().to_channels(&levels);
        ack(self.transact(&Request::SetAll(l))?, b'A', "set all")
    }

    /// The levels the device reports, per segment.
    fn get(&mut self) -> Result<SegmentLevels, LightError> {
        let l = self.get_channels()?;
        Ok(self.segments().to_segments(&l))
    }

    /// The levels the device reports, per channel.
    fn get_channels(&mut self) -> Result<Levels, LightError> {
        match self.transact(&Request::GetLevels)? {
            Reply::Levels(l) => Ok(l),
            other => Err(unexpected("get", other)),
        }
    }

    fn all_off(&mut self) -> Result<(), LightError> {
        ack(self.transact(&Request::AllOff)?, b'O', "all off")
    }

    /// Per-channel level, measured current and fault, watchdog and strobe flags.
    fn status(&mut self) -> Result<Status, LightError> {
        match self.transact(&Request::Status)? {
            Reply::Status(s) => Ok(s),
            other => Err(unexpected("status", other)),
        }
    }

    /// Arms the watchdog: after `timeout` without a request the device falls to `safe`.
    /// A zero `timeout` disables it.
    fn watchdog(&mut self, timeout: Duration, safe: SegmentLevels) -> Result<(), LightError> {
        let timeout_ms =
            u32::try_from(timeout.as_millis()).map_err(|_| LightError::OutOfRange {
                what: "watchdog timeout (ms)".into(),
                value: timeout.as_millis() as u64,
                max: u32::MAX as u64,
            })?;
        let safe = Some(self.segments().to_channels(&safe));
        ack(
            self.transact(&Request::Watchdog { timeout_ms, safe })?,
            b'W',
            "watchdog",
        )
    }

    /// Arms a strobe: each trigger edge (or [`strobe_step`](LightController::strobe_step)) applies the
    /// next pattern, cyclically, one per camera frame.
    fn strobe(&mut self, patterns: &[SegmentLevels]) -> Result<(), LightError> {
        let map = self.segments();
        let pats: Vec<Levels> = patterns.iter().map(|p| map.to_channels(p)).collect();
        let strobe = firmware_protocol::Strobe::from_patterns(&pats).ok_or_else(|| {
            LightError::OutOfRange {
                what: "strobe patterns".into(),
                value: patterns.len() as u64,
                max: firmware_protocol::MAX_PATTERNS as u64,
            }
        })?;
        ack(self.transact(&Request::StrobeArm(strobe))?, b'T', "strobe")
    }

    /// Software trigger: applies the strobe's next pattern.
    fn strobe_step(&mut self) -> Result<(), LightError> {
        ack(self.transact(&Request::StrobeStep)?, b'K', "strobe step")
    }

    /// Disarms the strobe, restoring the levels from before it was armed.
    fn strobe_stop(&mut self) -> Result<(), LightError> {
        ack(self.transact(&Request::StrobeStop)?, b'X', "strobe stop")
    }

    /// Sets a segment's maximum level on the device.
    fn set_max(&mut self, segment: Segment, max: u8) -> Result<(), LightError> {
        let channel = self.segments().channel(segment);
        ack(
            self.transact(&Request::SetMax { channel, max })?,
            b'M',
            "set max",
        )
    }

    /// Saves the current levels, maxima and watchdog as power-on defaults.
    fn save_defaults(&mut self) -> Result<(), LightError> {
        ack(
            self.transact(&Request::SaveDefaults)?,
            b'D',
            "save defaults",
        )
    }
}

impl<T: LightController + ?Sized> LightController for &mut T {
    fn transact(&mut self, request: &Request) -> Result<Reply, LightError> {
        (**self).transact(request)
    }
    fn segments(&self) -> SegmentMap {
        (**self).segments()
    }
}

impl<T: LightController + ?Sized> LightController for Box<T> {
    fn transact(&mut self, request: &Request) -> Result<Reply, LightError> {
        (**self).transact(request)
    }
    fn segments(&self) -> SegmentMap {
        (**self).segments()
    }
}

fn ack(reply: Reply, cmd: u8, what: &'static str) -> Result<(), LightError> {
    match reply {
        Reply::Ack { cmd: c } if c == cmd => Ok(()),
        other => Err(unexpected(what, other)),
    }
}

fn unexpected(command: &'static str, reply: Reply) -> LightError {
    LightError::UnexpectedReply {
        command,
        reply: format!("{reply:?}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_names_round_trip() {
        for s in Segment::ALL {
            assert_eq!(s.name().parse::<Segment>().unwrap(), s);
        }
        assert_eq!("W".parse::<Segment>().unwrap(), Segment::West);
        assert!("up".parse::<Segment>().is_err());
    }

    #[test]
    fn segment_map_converts_both_ways_and_refuses_shared_channels() {
        let map = SegmentMap::new([4, 3, 2, 1, 0], 6).unwrap();
        let s = SegmentLevels::new(1, 2, 3, 4, 5);
        let ch = map.to_channels(&s);
        assert_eq!(ch.as_slice(), &[5, 4, 3, 2, 1, 0]);
        assert_eq!(map.to_segments(&ch), s);
        assert!(SegmentMap::new([0, 0, 1, 2, 3], 5).is_err());
        assert!(SegmentMap::new([0, 1, 2, 3, 5], 5).is_err());
    }
}
