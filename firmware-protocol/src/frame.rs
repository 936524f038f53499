//! Line framing: `S AA SS C args * CCCC CR LF`, its CRC-16, the encoder and the incremental decoder.
//!
//! `S` is `@` (host to device) or `#` (device to host), `AA` the device address and `SS` the sequence
//! number as two uppercase hex digits each, `C` one command letter, `args` comma-separated fields of
//! printable characters, `CCCC` the CRC-16/CCITT-FALSE of every byte from `S` up to (not including)
//! `*`, in uppercase hex. See `PROTOCOL.md` for the full specification.

use core::fmt;

/// Start character of a frame sent by the host.
pub const START_REQUEST: u8 = b'@';
/// Start character of a frame sent by the device.
pub const START_REPLY: u8 = b'#';
/// Separator between the checked part of a frame and its CRC.
pub const CRC_MARK: u8 = b'*';
/// Longest frame on the wire, start character to LF included.
pub const MAX_FRAME: usize = 160;
/// Bytes of a frame that are not arguments: `S AA SS C * CCCC CR LF`.
const OVERHEAD: usize = 1 + 2 + 2 + 1 + 1 + 4 + 2;
/// Longest argument field.
pub const MAX_ARGS: usize = MAX_FRAME - OVERHEAD;

const CRC16: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_IBM_3740);

/// CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor) of `bytes`.
pub fn crc16(bytes: &[u8]) -> u16 {
    CRC16.checksum(bytes)
}

/// Who sent a frame, told by its start character.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FrameKind {
    /// `@`: a request from the host.
    Request,
    /// `#`: a reply from the device.
    Reply,
}

impl FrameKind {
    /// The start character of this kind of frame.
    pub const fn start(self) -> u8 {
        match self {
            FrameKind::Request => START_REQUEST,
            FrameKind::Reply => START_REPLY,
        }
    }
}

/// Characters allowed in the argument field (besides nothing else: no spaces, no start characters).
pub const fn is_arg_byte(b: u8) -> bool {
    matches!(b, b'0'..=b'9' | b'A'..=b'Z' | b'a'..=b'z' | b',' | b'.' | b':' | b'-' | b'_')
}

/// One frame that passed its CRC and syntax checks.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Frame {
    pub kind: FrameKind,
    pub addr: u8,
    pub seq: u8,
    /// The command letter (`A`..=`Z`, or `a`..=`z` in replies).
    pub cmd: u8,
    /// The CRC carried by the frame; with `seq` it identifies a retransmission.
    pub crc: u16,
    args: [u8; MAX_ARGS],
    args_len: u8,
}

impl Frame {
    /// Builds a frame; `None` if `args` is too long, holds a byte outside [`is_arg_byte`] or `cmd` is
    /// not an ASCII letter. The CRC is computed.
    pub fn new(kind: FrameKind, addr: u8, seq: u8, cmd: u8, args: &[u8]) -> Option<Frame> {
        if args.len() > MAX_ARGS
            || !cmd.is_ascii_alphabetic()
            || !args.iter().all(|&b| is_arg_byte(b))
        {
            return None;
        }
        let mut f = Frame {
            kind,
            addr,
            seq,
            cmd,
            crc: 0,
            args: [0; MAX_ARGS],
            args_len: args.len() as u8,
        };
        f.args[..args.len()].copy_from_slice(args);
        let line = f.encode();
        f.crc = line.crc();
        Some(f)
    }

    /// The argument field (without the command letter).
    pub fn args(&self) -> &[u8] {
        &self.args[..self.args_len as usize]
    }

    /// The comma-separated argument fields; an empty argument field yields no fields.
    pub fn fields(&self) -> impl Iterator<Item = &[u8]> {
        let a = self.args();
        let mut it = a.split(|&b| b == b',');
        let empty = a.is_empty();
        core::iter::from_fn(move || if empty { None } else { it.next() })
    }

    /// Encodes this frame, start character to CRLF.
    pub fn encode(&self) -> Line {
        let mut line = Line::new();
        line.push(self.kind.start());
        line.push_hex8(self.addr);
        line.push_hex8(self.seq);
        line.push(self.cmd);
        line.extend(self.args());
        let crc = crc16(line.as_bytes());
        line.push(CRC_MARK);
        line.push_hex8((crc >> 8) as u8);
        line.push_hex8(crc as u8);
        line.push(b'\r');
        line.push(b'\n');
        line
    }
}

impl fmt::Debug for Frame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let line = self.encode();
        write!(f, "Frame({:?})", line)
    }
}

/// A fixed-capacity encoded frame (or any short ASCII line). Writing past the capacity is
/// silently truncated; encoders check lengths before writing, so it never happens for valid frames.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Line {
    buf: [u8; MAX_FRAME],
    len: u8,
}

impl Default for Line {
    fn default() -> Self {
        Self::new()
    }
}

impl Line {
    pub const fn new() -> Line {
        Line {
            buf: [0; MAX_FRAME],
            len: 0,
        }
    }

    pub fn as_bytes(&self) -> &[u8] {
        &self.buf[..self.len as usize]
    }

    pub fn len(&self) -> usize {
        self.len as usize
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Room left, in bytes.
    pub fn remaining(&self) -> usize {
        MAX_FRAME - self.len as usize
    }

    pub fn push(&mut self, b: u8) {
        if (self.len as usize) < MAX_FRAME {
            self.buf[self.len as usize] = b;
            self.len += 1;
        }
    }

    pub fn extend(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.push(b);
        }
    }

    pub fn push_hex8(&mut self, v: u8) {
        const HEX: &[u8; 16] = b"0123456789ABCDEF";
        self.push(HEX[(v >> 4) as usize]);
        self.push(HEX[(v & 15) as usize]);
    }

    /// Appends `v` in decimal without leading zeros.
    pub fn push_dec(&mut self, v: u32) {
        let mut digits = [0u8; 10];
        let mut n = 0;
        let mut v = v;
        loop {
            digits[n] = b'0' + (v % 10) as u8;
            n += 1;
            v /= 10;
            if v == 0 {
                break;
            }
        }
        for i in (0..n).rev() {
            self.push(digits[i]);
        }
    }

    /// The CRC field of an encoded frame (the four hex digits before CRLF); 0 if malformed.
    fn crc(&self) -> u16 {
        let b = self.as_bytes();
        if b.len() < 6 {
            return 0;
        }
        parse_hex16(&b[b.len() - 6..b.len() - 2]).unwrap_or(0)
    }
}

impl fmt::Debug for Line {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "\"")?;
        for &b in self.as_bytes() {
            match b {
                b'\r' => write!(f, "\\r")?,
                b'\n' => write!(f, "\\n")?,
                0x20..=0x7e => write!(f, "{}", b as char)?,
                _ => write!(f, "\\x{b:02x}")?,
            }
        }
        write!(f, "\"")
    }
}

/// Why bytes on the line did not make a frame. None of these ever reach the command layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DecodeError {
    /// A start character arrived inside a frame; the partial frame was dropped and a new one begun.
    Abandoned,
    /// The frame grew past [`MAX_FRAME`] bytes without a CRLF.
    TooLong,
    /// A byte that may not appear in a frame (control character, space, 8-bit byte...).
    BadByte(u8),
    /// CR not followed by LF, or LF without CR.
    BadLineEnd,
    /// Wrong layout: short frame, no `*` four hex digits before CRLF, bad address/sequence digits or
    /// command letter.
    Syntax,
    /// The CRC does not match the contents.
    Crc { expected: u16, found: u16 },
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DecodeError::Abandoned => write!(f, "partial frame abandoned at a new start character"),
            DecodeError::TooLong => write!(f, "frame longer than {MAX_FRAME} bytes"),
            DecodeError::BadByte(b) => write!(f, "byte 0x{b:02x} not allowed in a frame"),
            DecodeError::BadLineEnd => write!(f, "frame not terminated by CR LF"),
            DecodeError::Syntax => write!(f, "malformed frame"),
            DecodeError::Crc { expected, found } => {
                write!(
                    f,
                    "CRC mismatch: computed {expected:04X}, frame carries {found:04X}"
                )
            }
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    /// Between frames: everything but a start character is line noise and is skipped.
    Idle,
    /// Inside a frame, after its start character.
    Body,
    /// Got CR, waiting for LF.
    Cr,
}

/// Incremental frame decoder with a fixed buffer.
///
/// Feed it every received byte; it never panics, resynchronises on every start character and yields
/// a [`Frame`] only for a complete line whose syntax and CRC are correct.
#[derive(Clone)]
pub struct Decoder {
    buf: [u8; MAX_FRAME],
    len: usize,
    state: State,
}

impl Default for Decoder {
    fn default() -> Self {
        Self::new()
    }
}

impl Decoder {
    pub const fn new() -> Decoder {
        Decoder {
            buf: [0; MAX_FRAME],
            len: 0,
            state: State::Idle,
        }
    }

    /// Drops any partial frame.
    pub fn reset(&mut self) {
        self.state = State::Idle;
        self.len = 0;
    }

    /// True while a frame has started and not yet ended.
    pub fn in_frame(&self) -> bool {
        self.state != State::Idle
    }

    /// Eats one byte. Returns `Some(Ok(frame))` at the LF of a good frame, `Some(Err(_))` when a
    /// started frame is dropped, `None` otherwise (including for noise between frames).
    pub fn push(&mut self, byte: u8) -> Option<Result<Frame, DecodeError>> {
        if byte == START_REQUEST || byte == START_REPLY {
            let abandoned = self.state != State::Idle;
            self.buf[0] = byte;
            self.len = 1;
            self.state = State::Body;
            return if abandoned {
                Some(Err(DecodeError::Abandoned))
            } else {
                None
            };
        }
        match self.state {
            State::Idle => None,
            State::Body => match byte {
                b'\r' => {
                    self.state = State::Cr;
                    None
                }
                b'\n' => self.fail(DecodeError::BadLineEnd),
                b if is_arg_byte(b) || b == CRC_MARK => {
                    // Room must stay for CR LF.
                    if self.len + 2 >= MAX_FRAME {
                        return self.fail(DecodeError::TooLong);
                    }
                    self.buf[self.len] = b;
                    self.len += 1;
                    None
                }
                b => self.fail(DecodeError::BadByte(b)),
            },
            State::Cr => {
                if byte != b'\n' {
                    return self.fail(DecodeError::BadLineEnd);
                }
                self.state = State::Idle;
                let len = self.len;
                self.len = 0;
                Some(parse_line(&self.buf[..len]))
            }
        }
    }

    fn fail(&mut self, e: DecodeError) -> Option<Result<Frame, DecodeError>> {
        self.reset();
        Some(Err(e))
    }
}

fn hex_digit(b: u8) -> Option<u8> {
    match b {
        b'0'..=b'9' => Some(b - b'0'),
        b'A'..=b'F' => Some(b - b'A' + 10),
        _ => None,
    }
}

fn parse_hex8(b: &[u8]) -> Option<u8> {
    match b {
        [h, l] => Some(hex_digit(*h)? << 4 | hex_digit(*l)?),
        _ => None,
    }
}

fn parse_hex16(b: &[u8]) -> Option<u16> {
    match b {
        [a, b2, c, d] => Some(
            (hex_digit(*a)? as u16) << 12
                | (hex_digit(*b2)? as u16) << 8
                | (hex_digit(*c)? as u16) << 4
                | hex_digit(*d)? as u16,
        ),
        _ => None,
    }
}

/// Parses one line without its CRLF: `S AA SS C args * CCCC`.
fn parse_line(line: &[u8]) -> Result<Frame, DecodeError> {
    if line.len() < OVERHEAD - 2 {
        return Err(DecodeError::Syntax);
    }
    let star = line.len() - 5;
    if line[star] != CRC_MARK {
        return Err(DecodeError::Syntax);
    }
    let checked = &line[..star];
    if checked.contains(&CRC_MARK) {
        return Err(DecodeError::Syntax);
    }
    let found = parse_hex16(&line[star + 1..]).ok_or(DecodeError::Syntax)?;
    let expected = crc16(checked);
    if expected != found {
        return Err(DecodeError::Crc { expected, found });
    }
    let kind = match line[0] {
        START_REQUEST => FrameKind::Request,
        START_REPLY => FrameKind::Reply,
        _ => return Err(DecodeError::Syntax),
    };
    let addr = parse_hex8(&line[1..3]).ok_or(DecodeError::Syntax)?;
    let seq = parse_hex8(&line[3..5]).ok_or(DecodeError::Syntax)?;
    let cmd = line[5];
    if !cmd.is_ascii_alphabetic() {
        return Err(DecodeError::Syntax);
    }
    let args = &checked[6..];
    let mut f = Frame {
        kind,
        addr,
        seq,
        cmd,
        crc: found,
        args: [0; MAX_ARGS],
        args_len: args.len() as u8,
    };
    f.args[..args.len()].copy_from_slice(args);
    Ok(f)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode_all(bytes: &[u8]) -> (Option<Frame>, usize) {
        let mut d = Decoder::new();
        let mut frame = None;
        let mut errors = 0;
        for &b in bytes {
            match d.push(b) {
                Some(Ok(f)) => frame = Some(f),
                Some(Err(_)) => errors += 1,
                None => {}
            }
        }
        (frame, errors)
    }

    #[test]
    fn crc_check_value_of_the_catalogue() {
        // CRC-16/CCITT-FALSE check value from the CRC catalogue.
        assert_eq!(crc16(b"123456789"), 0x29B1);
    }

    #[test]
    fn bitwise_crc_reference_agrees() {
        // A second, bit-by-bit implementation straight from the definition.
        fn reference(data: &[u8]) -> u16 {
            let mut crc: u16 = 0xFFFF;
            for &byte in data {
                crc ^= (byte as u16) << 8;
                for _ in 0..8 {
                    crc = if crc & 0x8000 != 0 {
                        (crc << 1) ^ 0x1021
                    } else {
                        crc << 1
                    };
                }
            }
            crc
        }
        for line in [&b"@0001I"[..], b"@0A2FS2,15", b"#0001i", b""] {
            assert_eq!(crc16(line), reference(line));
        }
    }

    #[test]
    fn encode_then_decode_gives_the_frame_back() {
        let f = Frame::new(FrameKind::Request, 0x0A, 0x2F, b'S', b"2,15").unwrap();
        let line = f.encode();
        assert!(line.as_bytes().starts_with(b"@0A2FS2,15*"));
        assert!(line.as_bytes().ends_with(b"\r\n"));
        let (got, errors) = decode_all(line.as_bytes());
        assert_eq!(errors, 0);
        assert_eq!(got, Some(f));
    }

    #[test]
    fn garbage_before_a_frame_is_skipped() {
        let f = Frame::new(FrameKind::Reply, 1, 2, b'g', b"0,1,2").unwrap();
        let mut bytes = [0u8; 200];
        let noise = b"\x00\xffxyz\r\n12*";
        bytes[..noise.len()].copy_from_slice(noise);
        let l = f.encode();
        bytes[noise.len()..noise.len() + l.len()].copy_from_slice(l.as_bytes());
        let (got, errors) = decode_all(&bytes[..noise.len() + l.len()]);
        assert_eq!(got, Some(f));
        assert_eq!(errors, 0);
    }

    #[test]
    fn a_truncated_frame_is_abandoned_at_the_next_start() {
        let f = Frame::new(FrameKind::Request, 0, 7, b'Q', b"").unwrap();
        let l = f.encode();
        let mut bytes = [0u8; 64];
        bytes[..5].copy_from_slice(b"@00S1");
        bytes[5..5 + l.len()].copy_from_slice(l.as_bytes());
        let (got, errors) = decode_all(&bytes[..5 + l.len()]);
        assert_eq!(got, Some(f));
        assert_eq!(errors, 1);
    }

    #[test]
    fn wrong_crc_and_bad_line_ends_are_rejected() {
        let mut d = Decoder::new();
        let mut last = None;
        for &b in b"@0001I*0000\r\n" {
            last = d.push(b);
        }
        assert!(matches!(last, Some(Err(DecodeError::Crc { .. }))));
        let f = Frame::new(FrameKind::Request, 0, 1, b'I', b"")
            .unwrap()
            .encode();
        let bytes = f.as_bytes();
        let mut d = Decoder::new();
        let mut out = None;
        for &b in &bytes[..bytes.len() - 2] {
            out = d.push(b);
        }
        assert!(out.is_none());
        assert_eq!(d.push(b'\n'), Some(Err(DecodeError::BadLineEnd)));
    }

    #[test]
    fn an_overlong_line_is_dropped_without_overflow() {
        let mut d = Decoder::new();
        let mut errs = 0;
        d.push(b'@');
        for _ in 0..1000 {
            if let Some(Err(DecodeError::TooLong)) = d.push(b'1') {
                errs += 1;
            }
        }
        assert_eq!(errs, 1);
        assert!(!d.in_frame());
    }
}
