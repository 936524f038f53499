//! The protocol client shared by every light controller: framing requests with sequence numbers,
//! matching replies, retrying lost or corrupt ones, and keeping the host's belief of the levels.
//!
//! A retry resends the same frame with the same sequence number; the device recognises it and resends
//! its reply without acting twice, so retrying `set` or a strobe step is safe.

use std::io;
use std::time::{Duration, Instant};

use firmware_protocol::frame::{Decoder, FrameKind};
use firmware_protocol::{Levels, Reply, Request, MAX_CHANNELS, PROTOCOL_VERSION};

use super::{LightError, SegmentMap};

/// A byte link to a controller: a serial port, or the in-process reference device.
pub trait Link: Send {
    /// The port name for messages.
    fn name(&self) -> &str;
    fn send(&mut self, bytes: &[u8]) -> io::Result<()>;
    /// Reads what is available, waiting at most `wait`; `Ok(0)` when nothing came.
    fn recv(&mut self, buf: &mut [u8], wait: Duration) -> io::Result<usize>;
}

/// Link settings.
#[derive(Debug, Clone, Copy)]
pub struct ClientOptions {
    pub address: u8,
    /// Wait for one reply.
    pub timeout: Duration,
    /// Resends after the first attempt.
    pub retries: u32,
    /// First sequence number.
    pub first_seq: u8,
}

impl Default for ClientOptions {
    fn default() -> Self {
        ClientOptions {
            address: 0,
            timeout: Duration::from_millis(100),
            retries: 3,
            first_seq: 0,
        }
    }
}

/// Counters of the link's health.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkStats {
    pub requests: u64,
    /// Resends after a missing or corrupt reply.
    pub retries: u64,
    /// Frames from the device dropped by the decoder.
    pub corrupt_replies: u64,
    /// Requests that failed after every attempt.
    pub failures: u64,
}

/// The protocol client over a [`Link`].
pub struct Client<L: Link> {
    link: L,
    options: ClientOptions,
    seq: u8,
    decoder: Decoder,
    segments: SegmentMap,
    believed: [Option<u8>; MAX_CHANNELS],
    stats: LinkStats,
}

fn command_name(r: &Request) -> &'static str {
    match r {
        Request::Identify => "identify",
        Request::SetLevel { .. } => "set",
        Request::SetAll(_) => "set all",
        Request::GetLevels => "get",
        Request::AllOff => "all off",
        Request::Status => "status",
        Request::Watchdog { .. } => "watchdog",
        Request::StrobeArm(_) => "strobe",
        Request::StrobeStop => "strobe stop",
        Request::StrobeStep => "strobe step",
        Request::SetMax { .. } => "set max",
        Request::SaveDefaults => "save defaults",
    }
}

/// Printable rendering of raw bytes for error messages.
pub(crate) fn printable(bytes: &[u8]) -> String {
    bytes.escape_ascii().to_string()
}

impl<L: Link> Client<L> {
    pub fn new(link: L, options: ClientOptions, segments: SegmentMap) -> Self {
        Client {
            link,
            options,
            seq: options.first_seq,
            decoder: Decoder::new(),
            segments,
            believed: [None; MAX_CHANNELS],
            stats: LinkStats::default(),
        }
    }

    pub fn segments(&self) -> SegmentMap {
        self.segments
    }

    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    pub fn link(&self) -> &L {
        &self.link
    }

    pub fn link_mut(&mut self) -> &mut L {
        &mut self.link
    }

    /// What the host believes every channel is at, if it knows all of them (it does not after a request
    /// that may or may not have been applied, nor while a strobe runs).
    pub fn believed_levels(&self) -> Option<Levels> {
        let n = self.segments.channels() as usize;
        let mut l = Levels::zeros(n);
        for (v, b) in l.as_mut_slice().iter_mut().zip(&self.believed) {
            *v = (*b)?;
        }
        Some(l)
    }

    /// Identifies the device and checks its protocol version and channel count.
    pub fn handshake(&mut self) -> Result<firmware_protocol::Identity, LightError> {
        let raw_before = self.seq;
        let reply = self.transact(&Request::Identify)?;
        let Reply::Identity(id) = reply else {
            return Err(LightError::UnexpectedReply {
                command: "identify",
                reply: format!("{reply:?}"),
            });
        };
        let raw = Reply::Identity(id)
            .to_frame(self.options.address, raw_before)
            .map(|f| printable(f.encode().as_bytes()))
            .unwrap_or_default();
        if id.protocol != PROTOCOL_VERSION {
            return Err(LightError::ProtocolVersion {
                port: self.link.name().to_string(),
                found: id.protocol,
                expected: PROTOCOL_VERSION,
                raw,
            });
        }
        if id.channels() < self.segments.channels() as usize {
            return Err(LightError::ChannelCount {
                port: self.link.name().to_string(),
                found: id.channels(),
                needed: self.segments.channels(),
            });
        }
        Ok(id)
    }

    /// Sends one request and waits for its reply, retrying on loss or corruption.
    pub fn transact(&mut self, request: &Request) -> Result<Reply, LightError> {
        let command = command_name(request);
        let seq = self.seq;
        self.seq = self.seq.wrapping_add(1);
        let frame =
            request
                .to_frame(self.options.address, seq)
                .map_err(|e| LightError::OutOfRange {
                    what: format!("{command} request ({e})"),
                    value: 0,
                    max: 0,
                })?;
        let line = frame.encode();
        self.stats.requests += 1;
        let mut received = Vec::new();
        let attempts = self.options.retries + 1;
        let mut result = None;
        for attempt in 0..attempts {
            if attempt > 0 {
                self.stats.retries += 1;
                tracing::debug!(port = self.link.name(), command, seq, attempt, "retrying");
            }
            if let Err(source) = self.link.send(line.as_bytes()) {
                result = Some(Err(LightError::Disconnected {
                    port: self.link.name().to_string(),
                    command,
                    source,
                }));
                break;
            }
            match self.await_reply(seq, &mut received) {
                Ok(Some(reply)) => {
                    result = Some(self.interpret(command, request, seq, reply));
                    break;
                }
                Ok(None) => {}
                Err(source) => {
                    result = Some(Err(LightError::Disconnected {
                        port: self.link.name().to_string(),
                        command,
                        source,
                    }));
                    break;
                }
            }
        }
        let result = result.unwrap_or_else(|| {
            self.stats.failures += 1;
            Err(LightError::Timeout {
                port: self.link.name().to_string(),
                command,
                attempts,
                timeout_ms: self.options.timeout.as_millis() as u64,
                received: printable(&received[received.len().saturating_sub(96)..]),
            })
        });
        self.update_belief(request, &result);
        result
    }

    /// Waits up to the timeout for the reply with `seq`. `Ok(None)`: nothing usable came (timeout, or a
    /// corrupt frame, after which retrying at once beats waiting).
    fn await_reply(&mut self, seq: u8, received: &mut Vec<u8>) -> io::Result<Option<Reply>> {
        let deadline = Instant::now() + self.options.timeout;
        let mut buf = [0u8; 64];
        loop {
            // At least one read even with a zero timeout: the in-process link has its reply queued.
            let n = self
                .link
                .recv(&mut buf, deadline.saturating_duration_since(Instant::now()))?;
            if n == 0 {
                if Instant::now() >= deadline {
                    return Ok(None);
                }
                continue;
            }
            received.extend_from_slice(&buf[..n]);
            for &b in &buf[..n] {
                match self.decoder.push(b) {
                    Some(Ok(f))
                        if f.kind == FrameKind::Reply
                            && f.addr == self.options.address
                            && f.seq == seq =>
                    {
                        self.decoder.reset();
                        return match Reply::from_frame(&f) {
                            Ok(r) => Ok(Some(r)),
                            Err(e) => {
                                // A CRC-valid frame that we cannot read: another protocol dialect.
                                tracing::warn!(port = self.link.name(), error = %e, frame = ?f, "unreadable reply");
                                self.stats.corrupt_replies += 1;
                                Ok(None)
                            }
                        };
                    }
                    // A late reply to an earlier attempt or request, or another device's traffic.
                    Some(Ok(_)) => {}
                    Some(Err(e)) => {
                        self.stats.corrupt_replies += 1;
                        tracing::debug!(port = self.link.name(), error = %e, "corrupt reply");
                        if !self.decoder.in_frame() {
                            return Ok(None);
                        }
                    }
                    None => {}
                }
            }
        }
    }

    fn interpret(
        &mut self,
        command: &'static str,
        request: &Request,
        seq: u8,
        reply: Reply,
    ) -> Result<Reply, LightError> {
        match reply {
            Reply::Refused { error, .. } => {
                let raw = reply
                    .to_frame(self.options.address, seq)
                    .map(|f| printable(f.encode().as_bytes()))
                    .unwrap_or_default();
                Err(LightError::Refused {
                    port: self.link.name().to_string(),
                    command,
                    error,
                    raw,
                })
            }
            Reply::Ack { cmd } if cmd != request.cmd() => Err(LightError::UnexpectedReply {
                command,
                reply: format!("{reply:?}"),
            }),
            r => Ok(r),
        }
    }

    fn update_belief(&mut self, request: &Request, result: &Result<Reply, LightError>) {
        let n = self.segments.channels() as usize;
        match result {
            Ok(Reply::Levels(l)) => {
                for (i, b) in self.believed.iter_mut().enumerate() {
                    *b = l.get(i);
                }
            }
            Ok(Reply::Status(s)) => {
                for (i, b) in self.believed.iter_mut().enumerate() {
                    *b = s.channels().get(i).map(|c| c.level);
                }
            }
            Ok(_) => match request {
                Request::SetLevel { channel, level } => {
                    if let Some(b) = self.believed.get_mut(*channel as usize) {
                        *b = Some(*level);
                    }
                }
                Request::SetAll(l) => {
                    for (i, b) in self.believed.iter_mut().enumerate() {
                        *b = l.get(i);
                    }
                }
                Request::AllOff => {
                    for (i, b) in self.believed.iter_mut().enumerate() {
                        *b = (i < n).then_some(0);
                    }
                }
                Request::SetMax { channel, max } => {
                    if let Some(Some(b)) = self.believed.get_mut(*channel as usize) {
                        *b = (*b).min(*max);
                    }
                }
                // Triggers drive the levels while a strobe runs; stopping restores what the device kept.
                Request::StrobeArm(_) | Request::StrobeStep | Request::StrobeStop => {
                    self.believed = [None; MAX_CHANNELS]
                }
                _ => {}
            },
            // A refusal changed nothing.
            Err(LightError::Refused { .. }) => {}
            // Applied or not: unknown.
            Err(_) => match request {
                Request::SetLevel { channel, .. } | Request::SetMax { channel, .. } => {
                    if let Some(b) = self.believed.get_mut(*channel as usize) {
                        *b = None;
                    }
                }
                Request::SetAll(_)
                | Request::AllOff
                | Request::StrobeArm(_)
                | Request::StrobeStep
                | Request::StrobeStop => self.believed = [None; MAX_CHANNELS],
                _ => {}
            },
        }
    }
}
