//! The reference controller: the firmware's whole logic as a state machine that eats bytes and
//! emits reply bytes, driving the output stage through the [`Channels`] trait.
//!
//! No clock inside: the caller passes a millisecond tick (`now_ms`, wrapping `u32`) to
//! [`Device::feed`] and [`Device::poll`]. The same code runs on a microcontroller (UART ISR feeds
//! bytes, main loop polls) and in the host's mock controller.

use crate::frame::{Decoder, Frame, FrameKind, Line};
use crate::message::{
    ChannelStatus, DeviceError, Fault, Identity, Levels, ParseError, Reply, Request, Status, Strobe,
};
use crate::{DEFAULT_STEPS, MAX_CHANNELS, PROTOCOL_VERSION};

/// The output stage: one constant-current driver per channel.
pub trait Channels {
    /// Number of channels, `1..=MAX_CHANNELS` (more are ignored).
    fn count(&self) -> u8;
    /// Drives `channel` at `level` (`0` = off, no current at all). Called once per applied level.
    fn apply(&mut self, channel: u8, level: u8);
    /// Measured output current in mA.
    fn current_ma(&mut self, channel: u8) -> u16;
    /// Fault detected by the output stage.
    fn fault(&mut self, channel: u8) -> Fault;
}

/// Power-on defaults, saved by the `D` command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Defaults {
    pub levels: Levels,
    pub max: Levels,
    pub watchdog_ms: u32,
    pub safe: Levels,
}

/// Non-volatile storage for [`Defaults`] (flash page, EEPROM, a file in the mock).
pub trait Storage {
    fn load(&mut self) -> Option<Defaults>;
    /// `Err(())` when the write failed; the device answers `N D,07`.
    #[allow(clippy::result_unit_err)]
    fn save(&mut self, defaults: &Defaults) -> Result<(), ()>;
}

/// Storage that holds nothing and refuses to save.
#[derive(Debug, Default, Clone, Copy)]
pub struct NoStorage;

impl Storage for NoStorage {
    fn load(&mut self) -> Option<Defaults> {
        None
    }
    fn save(&mut self, _: &Defaults) -> Result<(), ()> {
        Err(())
    }
}

/// Storage in RAM (for the mock and tests); `Some` after a save.
#[derive(Debug, Default, Clone, Copy)]
pub struct RamStorage(pub Option<Defaults>);

impl Storage for RamStorage {
    fn load(&mut self) -> Option<Defaults> {
        self.0
    }
    fn save(&mut self, d: &Defaults) -> Result<(), ()> {
        self.0 = Some(*d);
        Ok(())
    }
}

/// Fixed facts about a controller.
#[derive(Debug, Clone, Copy)]
pub struct DeviceConfig {
    /// Bus address the device answers to.
    pub address: u8,
    /// Model name, `A-Z a-z 0-9 - _ .`, at most 16 bytes.
    pub model: &'static str,
    pub firmware: [u8; 3],
    /// Steps per channel: levels are `0..steps`.
    pub steps: u8,
}

impl Default for DeviceConfig {
    fn default() -> Self {
        DeviceConfig {
            address: 0,
            model: "BRUSHCAM-LED",
            firmware: [1, 0, 0],
            steps: DEFAULT_STEPS,
        }
    }
}

#[derive(Clone, Copy)]
struct Armed {
    strobe: Strobe,
    next: u8,
    /// Levels to restore when the strobe is stopped.
    before: Levels,
}

/// The reference device.
pub struct Device<C: Channels, S: Storage = NoStorage> {
    config: DeviceConfig,
    channels: C,
    storage: S,
    decoder: Decoder,
    n: usize,
    levels: Levels,
    max: Levels,
    watchdog_ms: u32,
    safe: Levels,
    last_heard: u32,
    tripped: bool,
    strobe: Option<Armed>,
    rx_errors: u16,
    /// Last request answered (seq, CRC) and its reply, resent verbatim for a retransmission.
    last: Option<(u8, u16)>,
    reply: Line,
}

impl<C: Channels, S: Storage> Device<C, S> {
    /// Powers the device on: loads the defaults from `storage` if there are valid ones and applies the
    /// power-on levels (all off without defaults).
    pub fn new(config: DeviceConfig, mut channels: C, mut storage: S, now_ms: u32) -> Self {
        let n = (channels.count() as usize).clamp(1, MAX_CHANNELS);
        let top = config.steps.saturating_sub(1);
        let mut levels = Levels::zeros(n);
        let mut max = Levels::zeros(n);
        max.as_mut_slice().fill(top);
        let mut watchdog_ms = 0;
        let mut safe = Levels::zeros(n);
        if let Some(d) = storage.load() {
            let fits = |l: &Levels, m: &Levels| {
                l.len() == n && l.as_slice().iter().zip(m.as_slice()).all(|(a, b)| a <= b)
            };
            let mut all_top = Levels::zeros(n);
            all_top.as_mut_slice().fill(top);
            // Corrupt or foreign defaults are ignored rather than trusted.
            if fits(&d.max, &all_top) && fits(&d.levels, &d.max) && fits(&d.safe, &d.max) {
                levels = d.levels;
                max = d.max;
                watchdog_ms = d.watchdog_ms;
                safe = d.safe;
            }
        }
        for (ch, &l) in levels.as_slice().iter().enumerate() {
            channels.apply(ch as u8, l);
        }
        Device {
            config,
            channels,
            storage,
            decoder: Decoder::new(),
            n,
            levels,
            max,
            watchdog_ms,
            safe,
            last_heard: now_ms,
            tripped: false,
            strobe: None,
            rx_errors: 0,
            last: None,
            reply: Line::new(),
        }
    }

    pub fn channels(&self) -> &C {
        &self.channels
    }

    pub fn channels_mut(&mut self) -> &mut C {
        &mut self.channels
    }

    pub fn storage(&self) -> &S {
        &self.storage
    }

    /// The levels currently applied.
    pub fn levels(&self) -> Levels {
        self.levels
    }

    pub fn max(&self) -> Levels {
        self.max
    }

    /// Eats one received byte; returns the reply to transmit when the byte completed a request for
    /// this device. Also runs the watchdog check with `now_ms` before acting on a request.
    pub fn feed(&mut self, byte: u8, now_ms: u32) -> Option<&[u8]> {
        let frame = match self.decoder.push(byte)? {
            Ok(f) => f,
            Err(_) => {
                self.rx_errors = self.rx_errors.saturating_add(1);
                return None;
            }
        };
        if frame.kind != FrameKind::Request || frame.addr != self.config.address {
            return None;
        }
        self.poll(now_ms);
        self.last_heard = now_ms;
        if self.last == Some((frame.seq, frame.crc)) {
            // A retransmission: the host missed our reply. Do not act twice.
            return Some(self.reply.as_bytes());
        }
        let reply = match Request::from_frame(&frame) {
            Ok(req) => match self.execute(&req) {
                Ok(r) => r,
                Err(error) => Reply::Refused {
                    cmd: req.cmd(),
                    error,
                },
            },
            Err(ParseError::UnknownCommand(_)) => Reply::Refused {
                cmd: safe_cmd(&frame),
                error: DeviceError::UnknownCommand,
            },
            Err(_) => Reply::Refused {
                cmd: safe_cmd(&frame),
                error: DeviceError::BadArguments,
            },
        };
        self.reply = match reply.to_frame(self.config.address, frame.seq) {
            Ok(f) => f.encode(),
            // Cannot happen for replies this device builds; answer something well-formed anyway.
            Err(_) => Reply::Refused {
                cmd: safe_cmd(&frame),
                error: DeviceError::BadArguments,
            }
            .to_frame(self.config.address, frame.seq)
            .map(|f| f.encode())
            .unwrap_or_default(),
        };
        self.last = Some((frame.seq, frame.crc));
        Some(self.reply.as_bytes())
    }

    /// Runs the watchdog: if it is enabled and nothing was heard from the host for longer than its
    /// timeout, the channels fall to the safe levels. Call it at least every few milliseconds.
    pub fn poll(&mut self, now_ms: u32) {
        if self.watchdog_ms == 0 || self.tripped {
            return;
        }
        if now_ms.wrapping_sub(self.last_heard) > self.watchdog_ms {
            self.strobe = None;
            let safe = self.safe;
            self.apply(&safe);
            self.tripped = true;
        }
    }

    /// A trigger edge on the strobe input: applies the next pattern of an armed strobe. Returns
    /// whether a pattern was applied.
    pub fn trigger(&mut self) -> bool {
        let Some(mut armed) = self.strobe else {
            return false;
        };
        let pats = armed.strobe.patterns();
        let p = pats[armed.next as usize % pats.len()];
        armed.next = ((armed.next as usize + 1) % pats.len()) as u8;
        self.strobe = Some(armed);
        self.apply(&p);
        true
    }

    /// The status the device would report now.
    pub fn status(&mut self) -> Status {
        let mut ch = [ChannelStatus::default(); MAX_CHANNELS];
        for (i, c) in ch.iter_mut().enumerate().take(self.n) {
            *c = ChannelStatus {
                level: self.levels.as_slice()[i],
                current_ma: self.channels.current_ma(i as u8),
                fault: self.channels.fault(i as u8),
            };
        }
        let mut flags = 0;
        if self.tripped {
            flags |= Status::WATCHDOG_TRIPPED;
        }
        if self.strobe.is_some() {
            flags |= Status::STROBE_ARMED;
        }
        if self.watchdog_ms > 0 {
            flags |= Status::WATCHDOG_ENABLED;
        }
        let next = self.strobe.map_or(0, |a| a.next);
        Status::new(flags, next, self.rx_errors, &ch[..self.n]).unwrap_or_default()
    }

    fn identity(&self) -> Reply {
        match Identity::new(
            self.config.model,
            self.config.firmware,
            PROTOCOL_VERSION,
            self.config.steps,
            self.max,
        ) {
            Some(id) => Reply::Identity(id),
            None => Reply::Refused {
                cmd: b'I',
                error: DeviceError::BadArguments,
            },
        }
    }

    fn apply(&mut self, levels: &Levels) {
        for (ch, &l) in levels.as_slice().iter().enumerate() {
            self.channels.apply(ch as u8, l);
        }
        self.levels = *levels;
    }

    /// Checks a full level list against the channel count, maxima and faults.
    fn check(&mut self, levels: &Levels) -> Result<(), DeviceError> {
        if levels.len() != self.n {
            return Err(DeviceError::ChannelCount {
                got: levels.len() as u8,
                expected: self.n as u8,
            });
        }
        for (ch, &l) in levels.as_slice().iter().enumerate() {
            self.check_one(ch as u8, l)?;
        }
        Ok(())
    }

    fn check_one(&mut self, channel: u8, level: u8) -> Result<(), DeviceError> {
        let max = self
            .max
            .get(channel as usize)
            .ok_or(DeviceError::NoSuchChannel { channel })?;
        if level > max {
            return Err(DeviceError::LevelAboveMax {
                channel,
                level,
                max,
            });
        }
        let fault = self.channels.fault(channel);
        if level > 0 && fault.blocks_output() {
            return Err(DeviceError::ChannelFaulted { channel, fault });
        }
        Ok(())
    }

    /// A new level setting from the host ends a strobe and clears a watchdog trip.
    fn take_over(&mut self) {
        self.strobe = None;
        self.tripped = false;
    }

    fn execute(&mut self, req: &Request) -> Result<Reply, DeviceError> {
        let ack = Reply::Ack { cmd: req.cmd() };
        match *req {
            Request::Identify => Ok(self.identity()),
            Request::SetLevel { channel, level } => {
                self.check_one(channel, level)?;
                self.take_over();
                let mut l = self.levels;
                l.as_mut_slice()[channel as usize] = level;
                self.channels.apply(channel, level);
                self.levels = l;
                Ok(ack)
            }
            Request::SetAll(levels) => {
                self.check(&levels)?;
                self.take_over();
                self.apply(&levels);
                Ok(ack)
            }
            Request::GetLevels => Ok(Reply::Levels(self.levels)),
            Request::AllOff => {
                self.take_over();
                let z = Levels::zeros(self.n);
                self.apply(&z);
                Ok(ack)
            }
            Request::Status => Ok(Reply::Status(self.status())),
            Request::Watchdog { timeout_ms, safe } => {
                let safe = safe.unwrap_or(Levels::zeros(self.n));
                if safe.len() != self.n {
                    return Err(DeviceError::ChannelCount {
                        got: safe.len() as u8,
                        expected: self.n as u8,
                    });
                }
                for (ch, &l) in safe.as_slice().iter().enumerate() {
                    let max = self.max.as_slice()[ch];
                    if l > max {
                        return Err(DeviceError::LevelAboveMax {
                            channel: ch as u8,
                            level: l,
                            max,
                        });
                    }
                }
                self.watchdog_ms = timeout_ms;
                self.safe = safe;
                self.tripped = false;
                Ok(ack)
            }
            Request::StrobeArm(strobe) => {
                for p in strobe.patterns() {
                    self.check(p)?;
                }
                let before = match self.strobe {
                    Some(a) => a.before,
                    None => self.levels,
                };
                self.tripped = false;
                self.strobe = Some(Armed {
                    strobe,
                    next: 0,
                    before,
                });
                Ok(ack)
            }
            Request::StrobeStop => {
                if let Some(a) = self.strobe.take() {
                    // The maxima may have changed while armed; restore only what is still allowed.
                    let mut l = a.before;
                    for (v, m) in l.as_mut_slice().iter_mut().zip(self.max.as_slice()) {
                        *v = (*v).min(*m);
                    }
                    self.apply(&l);
                }
                Ok(ack)
            }
            Request::StrobeStep => {
                if self.trigger() {
                    Ok(ack)
                } else {
                    Err(DeviceError::StrobeNotArmed)
                }
            }
            Request::SetMax { channel, max } => {
                if channel as usize >= self.n {
                    return Err(DeviceError::NoSuchChannel { channel });
                }
                let top = self.config.steps.saturating_sub(1);
                if max > top {
                    return Err(DeviceError::LevelAboveMax {
                        channel,
                        level: max,
                        max: top,
                    });
                }
                self.max.as_mut_slice()[channel as usize] = max;
                let ch = channel as usize;
                if self.levels.as_slice()[ch] > max {
                    self.levels.as_mut_slice()[ch] = max;
                    self.channels.apply(channel, max);
                }
                let s = &mut self.safe.as_mut_slice()[ch];
                *s = (*s).min(max);
                Ok(ack)
            }
            Request::SaveDefaults => {
                let d = Defaults {
                    levels: self.levels,
                    max: self.max,
                    watchdog_ms: self.watchdog_ms,
                    safe: self.safe,
                };
                self.storage
                    .save(&d)
                    .map_err(|()| DeviceError::StorageFailed)?;
                Ok(ack)
            }
        }
    }
}

/// The command letter to name in a refusal: the request's if it is an uppercase letter, else `?`
/// would be invalid on the wire, so `N` itself.
fn safe_cmd(f: &Frame) -> u8 {
    if f.cmd.is_ascii_uppercase() {
        f.cmd
    } else {
        b'N'
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Output stage that records every applied level.
    struct Log {
        n: u8,
        applied: [(u8, u8); 64],
        count: usize,
        faults: [Fault; MAX_CHANNELS],
    }

    impl Log {
        fn new(n: u8) -> Log {
            Log {
                n,
                applied: [(0, 0); 64],
                count: 0,
                faults: [Fault::None; MAX_CHANNELS],
            }
        }
    }

    impl Channels for Log {
        fn count(&self) -> u8 {
            self.n
        }
        fn apply(&mut self, channel: u8, level: u8) {
            if self.count < 64 {
                self.applied[self.count] = (channel, level);
            }
            self.count += 1;
        }
        fn current_ma(&mut self, _: u8) -> u16 {
            0
        }
        fn fault(&mut self, channel: u8) -> Fault {
            self.faults[channel as usize]
        }
    }

    fn send<C: Channels, S: Storage>(
        d: &mut Device<C, S>,
        req: Request,
        seq: u8,
        now: u32,
    ) -> Reply {
        let line = req.to_frame(0, seq).unwrap().encode();
        let mut reply = None;
        for &b in line.as_bytes() {
            if let Some(r) = d.feed(b, now) {
                let mut dec = Decoder::new();
                for &rb in r {
                    if let Some(Ok(f)) = dec.push(rb) {
                        reply = Some(Reply::from_frame(&f).unwrap());
                    }
                }
            }
        }
        reply.expect("device answered")
    }

    #[test]
    fn set_get_and_refuse_above_max() {
        let mut d = Device::new(DeviceConfig::default(), Log::new(5), NoStorage, 0);
        assert_eq!(
            send(
                &mut d,
                Request::SetLevel {
                    channel: 2,
                    level: 9
                },
                1,
                0
            ),
            Reply::Ack { cmd: b'S' }
        );
        assert_eq!(
            send(&mut d, Request::SetMax { channel: 2, max: 7 }, 2, 0),
            Reply::Ack { cmd: b'M' }
        );
        // Lowering the maximum clamped the level.
        assert_eq!(d.levels().as_slice(), &[0, 0, 7, 0, 0]);
        let r = send(
            &mut d,
            Request::SetLevel {
                channel: 2,
                level: 8,
            },
            3,
            0,
        );
        assert_eq!(
            r,
            Reply::Refused {
                cmd: b'S',
                error: DeviceError::LevelAboveMax {
                    channel: 2,
                    level: 8,
                    max: 7
                }
            }
        );
        assert_eq!(d.levels().as_slice(), &[0, 0, 7, 0, 0]);
    }

    #[test]
    fn a_retransmission_is_answered_but_not_executed_twice() {
        let mut d = Device::new(DeviceConfig::default(), Log::new(5), NoStorage, 0);
        let before = d.channels().count;
        send(
            &mut d,
            Request::SetLevel {
                channel: 0,
                level: 3,
            },
            9,
            0,
        );
        send(
            &mut d,
            Request::SetLevel {
                channel: 0,
                level: 3,
            },
            9,
            0,
        );
        assert_eq!(d.channels().count, before + 1);
    }

    #[test]
    fn set_all_is_atomic() {
        let mut d = Device::new(DeviceConfig::default(), Log::new(3), NoStorage, 0);
        d.channels_mut().faults[1] = Fault::Short;
        let r = send(
            &mut d,
            Request::SetAll(Levels::from_slice(&[1, 2, 3]).unwrap()),
            1,
            0,
        );
        assert_eq!(
            r,
            Reply::Refused {
                cmd: b'A',
                error: DeviceError::ChannelFaulted {
                    channel: 1,
                    fault: Fault::Short
                }
            }
        );
        assert_eq!(d.levels().as_slice(), &[0, 0, 0]);
        // Power-on applied three zeros, nothing else.
        assert_eq!(d.channels().count, 3);
    }

    #[test]
    fn watchdog_fires_after_timeout_and_wraps() {
        let start = u32::MAX - 50;
        let mut d = Device::new(DeviceConfig::default(), Log::new(2), NoStorage, start);
        let safe = Levels::from_slice(&[1, 0]).unwrap();
        send(
            &mut d,
            Request::Watchdog {
                timeout_ms: 100,
                safe: Some(safe),
            },
            1,
            start,
        );
        send(
            &mut d,
            Request::SetAll(Levels::from_slice(&[9, 9]).unwrap()),
            2,
            start,
        );
        d.poll(start.wrapping_add(100));
        assert_eq!(d.levels().as_slice(), &[9, 9]);
        d.poll(start.wrapping_add(101));
        assert_eq!(d.levels().as_slice(), &[1, 0]);
        assert!(d.status().watchdog_tripped());
    }

    #[test]
    fn defaults_are_saved_and_loaded_at_power_on() {
        let mut d = Device::new(
            DeviceConfig::default(),
            Log::new(2),
            RamStorage::default(),
            0,
        );
        send(
            &mut d,
            Request::SetAll(Levels::from_slice(&[4, 5]).unwrap()),
            1,
            0,
        );
        assert_eq!(
            send(&mut d, Request::SaveDefaults, 2, 0),
            Reply::Ack { cmd: b'D' }
        );
        let storage = *d.storage();
        let d2 = Device::new(DeviceConfig::default(), Log::new(2), storage, 0);
        assert_eq!(d2.levels().as_slice(), &[4, 5]);
        let mut d3 = Device::new(DeviceConfig::default(), Log::new(2), NoStorage, 0);
        assert_eq!(
            send(&mut d3, Request::SaveDefaults, 1, 0),
            Reply::Refused {
                cmd: b'D',
                error: DeviceError::StorageFailed
            }
        );
    }
}
