//! Typed requests and replies, and their argument syntax on top of [`Frame`]s.
//!
//! Requests use uppercase command letters; a successful reply echoes the letter in lowercase, a
//! refusal is the letter `N` with the refused command and an error code. Numbers are decimal.

use core::fmt;

use crate::frame::{Frame, FrameKind, Line, MAX_ARGS};
use crate::{MAX_CHANNELS, MAX_PATTERNS};

/// One level per channel, `0` = really off.
#[derive(Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Levels {
    values: [u8; MAX_CHANNELS],
    len: u8,
}

impl Levels {
    /// `None` if there are more than [`MAX_CHANNELS`] values.
    pub fn from_slice(values: &[u8]) -> Option<Levels> {
        if values.len() > MAX_CHANNELS {
            return None;
        }
        let mut l = Levels {
            values: [0; MAX_CHANNELS],
            len: values.len() as u8,
        };
        l.values[..values.len()].copy_from_slice(values);
        Some(l)
    }

    /// All `n` channels at zero (`n` is clamped to [`MAX_CHANNELS`]).
    pub fn zeros(n: usize) -> Levels {
        Levels {
            values: [0; MAX_CHANNELS],
            len: n.min(MAX_CHANNELS) as u8,
        }
    }

    pub fn as_slice(&self) -> &[u8] {
        &self.values[..self.len as usize]
    }

    pub fn as_mut_slice(&mut self) -> &mut [u8] {
        &mut self.values[..self.len as usize]
    }

    pub fn len(&self) -> usize {
        self.len as usize
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn get(&self, channel: usize) -> Option<u8> {
        self.as_slice().get(channel).copied()
    }
}

impl fmt::Debug for Levels {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_list().entries(self.as_slice()).finish()
    }
}

/// A strobe sequence: up to [`MAX_PATTERNS`] level patterns, stepped one per trigger, cyclically.
#[derive(Clone, Copy, PartialEq, Eq, Default)]
pub struct Strobe {
    patterns: [Levels; MAX_PATTERNS],
    len: u8,
}

impl Strobe {
    /// `None` if there are no patterns, more than [`MAX_PATTERNS`], or patterns of unequal length.
    pub fn from_patterns(patterns: &[Levels]) -> Option<Strobe> {
        if patterns.is_empty() || patterns.len() > MAX_PATTERNS {
            return None;
        }
        if patterns
            .iter()
            .any(|p| p.len() != patterns[0].len() || p.is_empty())
        {
            return None;
        }
        let mut s = Strobe {
            patterns: [Levels::default(); MAX_PATTERNS],
            len: patterns.len() as u8,
        };
        s.patterns[..patterns.len()].copy_from_slice(patterns);
        Some(s)
    }

    pub fn patterns(&self) -> &[Levels] {
        &self.patterns[..self.len as usize]
    }
}

impl fmt::Debug for Strobe {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_list().entries(self.patterns()).finish()
    }
}

/// A channel fault as measured by the controller's output stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Fault {
    /// `-` on the wire.
    #[default]
    None,
    /// `O`: no current flows at a non-zero level (light unplugged, broken cable).
    OpenCircuit,
    /// `S`: output shorted.
    Short,
    /// `R`: LED connected backwards (the thesis' home-made pin-header cables allow it).
    ReversePolarity,
    /// `T`: output stage over temperature.
    OverTemperature,
}

impl Fault {
    pub const fn code(self) -> u8 {
        match self {
            Fault::None => b'-',
            Fault::OpenCircuit => b'O',
            Fault::Short => b'S',
            Fault::ReversePolarity => b'R',
            Fault::OverTemperature => b'T',
        }
    }

    pub const fn from_code(c: u8) -> Option<Fault> {
        Some(match c {
            b'-' => Fault::None,
            b'O' => Fault::OpenCircuit,
            b'S' => Fault::Short,
            b'R' => Fault::ReversePolarity,
            b'T' => Fault::OverTemperature,
            _ => return None,
        })
    }

    /// Faults for which the controller refuses to drive the channel.
    pub const fn blocks_output(self) -> bool {
        matches!(self, Fault::Short | Fault::ReversePolarity)
    }
}

/// A request from the host. Letters on the wire in brackets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Request {
    /// `I`: model, firmware and protocol version, channels, steps, per-channel maxima.
    Identify,
    /// `S channel,level`.
    SetLevel { channel: u8, level: u8 },
    /// `A l0,l1,...`: all channels at once, applied only if every level is allowed.
    SetAll(Levels),
    /// `G`: current levels.
    GetLevels,
    /// `O`: every channel to 0.
    AllOff,
    /// `Q`: per-channel level, current and fault, plus flags.
    Status,
    /// `W timeout_ms[,l0,l1,...]`: after `timeout_ms` without a frame from the host the channels fall
    /// to the safe levels (all 0 if omitted). `0` disables the watchdog.
    Watchdog {
        timeout_ms: u32,
        safe: Option<Levels>,
    },
    /// `T p0,p1,...` with each pattern `l0.l1.l2...`: arm a strobe sequence.
    StrobeArm(Strobe),
    /// `X`: disarm the strobe and restore the levels from before it was armed.
    StrobeStop,
    /// `K`: step the strobe as a trigger edge would (for hosts without a trigger wire).
    StrobeStep,
    /// `M channel,max`: set a channel's maximum level (lowering it clamps the current level).
    SetMax { channel: u8, max: u8 },
    /// `D`: save the current levels, maxima and watchdog settings as power-on defaults.
    SaveDefaults,
}

/// What a device reports in `identify`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Identity {
    model: [u8; 16],
    model_len: u8,
    /// Firmware major, minor, patch.
    pub firmware: [u8; 3],
    pub protocol: u8,
    pub steps: u8,
    /// Per-channel maximum level; its length is the channel count.
    pub max: Levels,
}

impl Identity {
    /// `None` if `model` is longer than 16 bytes, empty, or holds bytes other than `A-Z a-z 0-9 - _ .`.
    pub fn new(
        model: &str,
        firmware: [u8; 3],
        protocol: u8,
        steps: u8,
        max: Levels,
    ) -> Option<Identity> {
        let m = model.as_bytes();
        if m.is_empty()
            || m.len() > 16
            || !m
                .iter()
                .all(|&b| b.is_ascii_alphanumeric() || b"-_.".contains(&b))
        {
            return None;
        }
        let mut id = Identity {
            model: [0; 16],
            model_len: m.len() as u8,
            firmware,
            protocol,
            steps,
            max,
        };
        id.model[..m.len()].copy_from_slice(m);
        Some(id)
    }

    pub fn model(&self) -> &str {
        core::str::from_utf8(&self.model[..self.model_len as usize]).unwrap_or("?")
    }

    pub fn channels(&self) -> usize {
        self.max.len()
    }
}

/// One channel in a status reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ChannelStatus {
    pub level: u8,
    pub current_ma: u16,
    pub fault: Fault,
}

/// Status reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Status {
    /// Bits: [`Status::WATCHDOG_TRIPPED`], [`Status::STROBE_ARMED`], [`Status::WATCHDOG_ENABLED`].
    pub flags: u8,
    /// Index of the pattern the next trigger applies (0 when no strobe is armed).
    pub strobe_next: u8,
    /// Frames dropped by the device's decoder (CRC, syntax) since power-on, saturating.
    pub rx_errors: u16,
    channels: [ChannelStatus; MAX_CHANNELS],
    len: u8,
}

impl Status {
    /// The channels are at the watchdog's safe levels because the host went silent.
    pub const WATCHDOG_TRIPPED: u8 = 0x01;
    pub const STROBE_ARMED: u8 = 0x02;
    pub const WATCHDOG_ENABLED: u8 = 0x04;

    pub fn new(
        flags: u8,
        strobe_next: u8,
        rx_errors: u16,
        channels: &[ChannelStatus],
    ) -> Option<Status> {
        if channels.len() > MAX_CHANNELS {
            return None;
        }
        let mut s = Status {
            flags,
            strobe_next,
            rx_errors,
            channels: [ChannelStatus::default(); MAX_CHANNELS],
            len: channels.len() as u8,
        };
        s.channels[..channels.len()].copy_from_slice(channels);
        Some(s)
    }

    pub fn channels(&self) -> &[ChannelStatus] {
        &self.channels[..self.len as usize]
    }

    pub fn watchdog_tripped(&self) -> bool {
        self.flags & Self::WATCHDOG_TRIPPED != 0
    }

    pub fn strobe_armed(&self) -> bool {
        self.flags & Self::STROBE_ARMED != 0
    }
}

/// Why a device refused a request (the `N` reply). The request changed nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeviceError {
    /// `01`: unknown command letter.
    UnknownCommand,
    /// `02`: arguments malformed or of the wrong number.
    BadArguments,
    /// `03 channel`: no such channel.
    NoSuchChannel { channel: u8 },
    /// `04 channel,level,max`: level above the channel's maximum.
    LevelAboveMax { channel: u8, level: u8, max: u8 },
    /// `05 got,expected`: a level list of the wrong length.
    ChannelCount { got: u8, expected: u8 },
    /// `06 channel,fault`: the channel's output stage reports a fault that forbids driving it.
    ChannelFaulted { channel: u8, fault: Fault },
    /// `07`: the defaults could not be written.
    StorageFailed,
    /// `08`: strobe step without an armed strobe.
    StrobeNotArmed,
}

impl DeviceError {
    pub const fn code(&self) -> u8 {
        match self {
            DeviceError::UnknownCommand => 1,
            DeviceError::BadArguments => 2,
            DeviceError::NoSuchChannel { .. } => 3,
            DeviceError::LevelAboveMax { .. } => 4,
            DeviceError::ChannelCount { .. } => 5,
            DeviceError::ChannelFaulted { .. } => 6,
            DeviceError::StorageFailed => 7,
            DeviceError::StrobeNotArmed => 8,
        }
    }
}

impl fmt::Display for DeviceError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DeviceError::UnknownCommand => write!(f, "unknown command"),
            DeviceError::BadArguments => write!(f, "malformed arguments"),
            DeviceError::NoSuchChannel { channel } => write!(f, "no channel {channel}"),
            DeviceError::LevelAboveMax {
                channel,
                level,
                max,
            } => {
                write!(f, "level {level} above channel {channel}'s maximum {max}")
            }
            DeviceError::ChannelCount { got, expected } => {
                write!(f, "{got} levels given, device has {expected} channels")
            }
            DeviceError::ChannelFaulted { channel, fault } => {
                write!(f, "channel {channel} faulted: {fault:?}")
            }
            DeviceError::StorageFailed => write!(f, "saving defaults failed"),
            DeviceError::StrobeNotArmed => write!(f, "no strobe armed"),
        }
    }
}

/// A reply from the device.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reply {
    /// `i`.
    Identity(Identity),
    /// `g`.
    Levels(Levels),
    /// `q`.
    Status(Status),
    /// Lowercase echo, no arguments, of a command that has no data to return.
    Ack { cmd: u8 },
    /// `N cmd,code[,detail...]`.
    Refused { cmd: u8, error: DeviceError },
}

/// Why a CRC-valid frame is not a valid message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParseError {
    /// The frame is of the other direction.
    WrongKind,
    /// Unknown command letter.
    UnknownCommand(u8),
    /// Arguments malformed or of the wrong number.
    BadArguments(u8),
    /// The message would not fit in one frame.
    TooLong,
}

impl fmt::Display for ParseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ParseError::WrongKind => write!(f, "frame of the wrong direction"),
            ParseError::UnknownCommand(c) => write!(f, "unknown command letter 0x{c:02x}"),
            ParseError::BadArguments(c) => write!(f, "bad arguments for command '{}'", *c as char),
            ParseError::TooLong => write!(f, "message too long for one frame"),
        }
    }
}

/// Parses an unsigned decimal with no sign, no leading zeros beyond a single `0`, at most `max`.
fn dec(field: &[u8], max: u32) -> Option<u32> {
    if field.is_empty() || field.len() > 10 || (field.len() > 1 && field[0] == b'0') {
        return None;
    }
    let mut v: u32 = 0;
    for &b in field {
        if !b.is_ascii_digit() {
            return None;
        }
        v = v.checked_mul(10)?.checked_add((b - b'0') as u32)?;
    }
    (v <= max).then_some(v)
}

fn dec8(field: &[u8]) -> Option<u8> {
    dec(field, u8::MAX as u32).map(|v| v as u8)
}

/// Parses `l0<sep>l1<sep>...` into levels.
fn levels_sep(field: &[u8], sep: u8) -> Option<Levels> {
    let mut l = Levels::zeros(0);
    if field.is_empty() {
        return None;
    }
    for part in field.split(|&b| b == sep) {
        if l.len() == MAX_CHANNELS {
            return None;
        }
        l.values[l.len()] = dec8(part)?;
        l.len += 1;
    }
    Some(l)
}

fn levels_fields<'a>(fields: impl Iterator<Item = &'a [u8]>) -> Option<Levels> {
    let mut l = Levels::zeros(0);
    for f in fields {
        if l.len() == MAX_CHANNELS {
            return None;
        }
        l.values[l.len()] = dec8(f)?;
        l.len += 1;
    }
    (!l.is_empty()).then_some(l)
}

fn push_levels(args: &mut Line, levels: &Levels, sep: u8) {
    for (i, &v) in levels.as_slice().iter().enumerate() {
        if i > 0 {
            args.push(sep);
        }
        args.push_dec(v as u32);
    }
}

fn frame(kind: FrameKind, addr: u8, seq: u8, cmd: u8, args: &Line) -> Result<Frame, ParseError> {
    if args.len() > MAX_ARGS {
        return Err(ParseError::TooLong);
    }
    Frame::new(kind, addr, seq, cmd, args.as_bytes()).ok_or(ParseError::TooLong)
}

impl Request {
    /// The command letter.
    pub const fn cmd(&self) -> u8 {
        match self {
            Request::Identify => b'I',
            Request::SetLevel { .. } => b'S',
            Request::SetAll(_) => b'A',
            Request::GetLevels => b'G',
            Request::AllOff => b'O',
            Request::Status => b'Q',
            Request::Watchdog { .. } => b'W',
            Request::StrobeArm(_) => b'T',
            Request::StrobeStop => b'X',
            Request::StrobeStep => b'K',
            Request::SetMax { .. } => b'M',
            Request::SaveDefaults => b'D',
        }
    }

    /// Builds the frame for this request.
    pub fn to_frame(&self, addr: u8, seq: u8) -> Result<Frame, ParseError> {
        let mut a = Line::new();
        match self {
            Request::SetLevel { channel, level }
            | Request::SetMax {
                channel,
                max: level,
            } => {
                a.push_dec(*channel as u32);
                a.push(b',');
                a.push_dec(*level as u32);
            }
            Request::SetAll(l) => push_levels(&mut a, l, b','),
            Request::Watchdog { timeout_ms, safe } => {
                a.push_dec(*timeout_ms);
                if let Some(l) = safe {
                    a.push(b',');
                    push_levels(&mut a, l, b',');
                }
            }
            Request::StrobeArm(s) => {
                for (i, p) in s.patterns().iter().enumerate() {
                    if i > 0 {
                        a.push(b',');
                    }
                    push_levels(&mut a, p, b'.');
                }
            }
            _ => {}
        }
        if a.remaining() == 0 {
            return Err(ParseError::TooLong);
        }
        frame(FrameKind::Request, addr, seq, self.cmd(), &a)
    }

    /// Parses a request frame.
    pub fn from_frame(f: &Frame) -> Result<Request, ParseError> {
        if f.kind != FrameKind::Request {
            return Err(ParseError::WrongKind);
        }
        let bad = ParseError::BadArguments(f.cmd);
        let mut fields = f.fields();
        let no_args = |r: Request| if f.args().is_empty() { Ok(r) } else { Err(bad) };
        match f.cmd {
            b'I' => no_args(Request::Identify),
            b'G' => no_args(Request::GetLevels),
            b'O' => no_args(Request::AllOff),
            b'Q' => no_args(Request::Status),
            b'X' => no_args(Request::StrobeStop),
            b'K' => no_args(Request::StrobeStep),
            b'D' => no_args(Request::SaveDefaults),
            b'S' | b'M' => {
                let channel = fields.next().and_then(dec8).ok_or(bad)?;
                let level = fields.next().and_then(dec8).ok_or(bad)?;
                if fields.next().is_some() {
                    return Err(bad);
                }
                Ok(if f.cmd == b'S' {
                    Request::SetLevel { channel, level }
                } else {
                    Request::SetMax {
                        channel,
                        max: level,
                    }
                })
            }
            b'A' => levels_fields(fields).map(Request::SetAll).ok_or(bad),
            b'W' => {
                let timeout_ms = fields.next().and_then(|x| dec(x, u32::MAX)).ok_or(bad)?;
                let mut rest = fields.peekable();
                let safe = if rest.peek().is_some() {
                    Some(levels_fields(rest).ok_or(bad)?)
                } else {
                    None
                };
                Ok(Request::Watchdog { timeout_ms, safe })
            }
            b'T' => {
                let mut pats = [Levels::default(); MAX_PATTERNS];
                let mut n = 0;
                for field in fields {
                    if n == MAX_PATTERNS {
                        return Err(bad);
                    }
                    pats[n] = levels_sep(field, b'.').ok_or(bad)?;
                    n += 1;
                }
                Strobe::from_patterns(&pats[..n])
                    .map(Request::StrobeArm)
                    .ok_or(bad)
            }
            c => Err(ParseError::UnknownCommand(c)),
        }
    }
}

impl Reply {
    /// Builds the reply frame.
    pub fn to_frame(&self, addr: u8, seq: u8) -> Result<Frame, ParseError> {
        let mut a = Line::new();
        let cmd = match self {
            Reply::Identity(id) => {
                a.extend(id.model.get(..id.model_len as usize).unwrap_or(&[]));
                a.push(b',');
                push_levels(
                    &mut a,
                    &Levels::from_slice(&id.firmware).unwrap_or_default(),
                    b'.',
                );
                for v in [id.protocol, id.steps] {
                    a.push(b',');
                    a.push_dec(v as u32);
                }
                a.push(b',');
                push_levels(&mut a, &id.max, b',');
                b'i'
            }
            Reply::Levels(l) => {
                push_levels(&mut a, l, b',');
                b'g'
            }
            Reply::Status(s) => {
                a.push_hex8(s.flags);
                a.push(b',');
                a.push_dec(s.strobe_next as u32);
                a.push(b',');
                a.push_dec(s.rx_errors as u32);
                for c in s.channels() {
                    a.push(b',');
                    a.push_dec(c.level as u32);
                    a.push(b':');
                    a.push_dec(c.current_ma as u32);
                    a.push(b':');
                    a.push(c.fault.code());
                }
                b'q'
            }
            Reply::Ack { cmd } => cmd.to_ascii_lowercase(),
            Reply::Refused { cmd, error } => {
                a.push(*cmd);
                a.push(b',');
                if error.code() < 10 {
                    a.push(b'0');
                }
                a.push_dec(error.code() as u32);
                let mut detail = |v: u32| {
                    a.push(b',');
                    a.push_dec(v);
                };
                match *error {
                    DeviceError::NoSuchChannel { channel } => detail(channel as u32),
                    DeviceError::LevelAboveMax {
                        channel,
                        level,
                        max,
                    } => {
                        detail(channel as u32);
                        detail(level as u32);
                        detail(max as u32);
                    }
                    DeviceError::ChannelCount { got, expected } => {
                        detail(got as u32);
                        detail(expected as u32);
                    }
                    DeviceError::ChannelFaulted { channel, fault } => {
                        detail(channel as u32);
                        a.push(b',');
                        a.push(fault.code());
                    }
                    _ => {}
                }
                b'N'
            }
        };
        if a.remaining() == 0 {
            return Err(ParseError::TooLong);
        }
        frame(FrameKind::Reply, addr, seq, cmd, &a)
    }

    /// Parses a reply frame.
    pub fn from_frame(f: &Frame) -> Result<Reply, ParseError> {
        if f.kind != FrameKind::Reply {
            return Err(ParseError::WrongKind);
        }
        let bad = ParseError::BadArguments(f.cmd);
        let mut fields = f.fields();
        match f.cmd {
            b'i' => {
                let model = core::str::from_utf8(fields.next().ok_or(bad)?).map_err(|_| bad)?;
                let fw = levels_sep(fields.next().ok_or(bad)?, b'.')
                    .filter(|l| l.len() == 3)
                    .ok_or(bad)?;
                let protocol = fields.next().and_then(dec8).ok_or(bad)?;
                let steps = fields.next().and_then(dec8).ok_or(bad)?;
                let max = levels_fields(fields).ok_or(bad)?;
                let fw = [fw.values[0], fw.values[1], fw.values[2]];
                Identity::new(model, fw, protocol, steps, max)
                    .map(Reply::Identity)
                    .ok_or(bad)
            }
            b'g' => levels_fields(fields).map(Reply::Levels).ok_or(bad),
            b'q' => {
                let flags = fields
                    .next()
                    .filter(|x| x.len() == 2)
                    .and_then(|x| u8::from_str_radix(core::str::from_utf8(x).ok()?, 16).ok())
                    .ok_or(bad)?;
                let strobe_next = fields.next().and_then(dec8).ok_or(bad)?;
                let rx_errors = fields
                    .next()
                    .and_then(|x| dec(x, u16::MAX as u32))
                    .ok_or(bad)? as u16;
                let mut ch = [ChannelStatus::default(); MAX_CHANNELS];
                let mut n = 0;
                for field in fields {
                    if n == MAX_CHANNELS {
                        return Err(bad);
                    }
                    let mut parts = field.split(|&b| b == b':');
                    let level = parts.next().and_then(dec8).ok_or(bad)?;
                    let current_ma = parts
                        .next()
                        .and_then(|x| dec(x, u16::MAX as u32))
                        .ok_or(bad)? as u16;
                    let fault = match parts.next() {
                        Some([c]) => Fault::from_code(*c).ok_or(bad)?,
                        _ => return Err(bad),
                    };
                    if parts.next().is_some() {
                        return Err(bad);
                    }
                    ch[n] = ChannelStatus {
                        level,
                        current_ma,
                        fault,
                    };
                    n += 1;
                }
                Status::new(flags, strobe_next, rx_errors, &ch[..n])
                    .map(Reply::Status)
                    .ok_or(bad)
            }
            b'N' => {
                let cmd = match fields.next() {
                    Some([c]) if c.is_ascii_uppercase() => *c,
                    _ => return Err(bad),
                };
                let code = match fields.next() {
                    Some(x) if x.len() == 2 && x.iter().all(u8::is_ascii_digit) => {
                        (x[0] - b'0') * 10 + (x[1] - b'0')
                    }
                    _ => return Err(bad),
                };
                let mut num = || fields.next().and_then(dec8).ok_or(bad);
                let error = match code {
                    1 => DeviceError::UnknownCommand,
                    2 => DeviceError::BadArguments,
                    3 => DeviceError::NoSuchChannel { channel: num()? },
                    4 => DeviceError::LevelAboveMax {
                        channel: num()?,
                        level: num()?,
                        max: num()?,
                    },
                    5 => DeviceError::ChannelCount {
                        got: num()?,
                        expected: num()?,
                    },
                    6 => {
                        let channel = num()?;
                        let fault = match fields.next() {
                            Some([c]) => Fault::from_code(*c).ok_or(bad)?,
                            _ => return Err(bad),
                        };
                        DeviceError::ChannelFaulted { channel, fault }
                    }
                    7 => DeviceError::StorageFailed,
                    8 => DeviceError::StrobeNotArmed,
                    _ => return Err(bad),
                };
                if fields.next().is_some() {
                    return Err(bad);
                }
                Ok(Reply::Refused { cmd, error })
            }
            c @ (b'a' | b'o' | b'w' | b't' | b'x' | b'k' | b'm' | b'd' | b's') => {
                if f.args().is_empty() {
                    Ok(Reply::Ack {
                        cmd: c.to_ascii_uppercase(),
                    })
                } else {
                    Err(bad)
                }
            }
            c => Err(ParseError::UnknownCommand(c)),
        }
    }
}
