//! The simulated LED controller: the reference device of `firmware-protocol` driving a simulated
//! output stage, reachable in-process ([`MockLightController`], cheap, the console's default) or
//! through a pseudo-terminal pair ([`PtyMock`], so tests go through the real serial driver), with
//! fault injection on the bytes (drop, corrupt, delay, silence, unplug) and on the channels (open
//! circuit, short...). [`LightState`] lets the simulated camera read what the LEDs actually emit.

use std::collections::VecDeque;
use std::io::{self, Read, Write};
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, AtomicU8, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use firmware_protocol::device::RamStorage;
use firmware_protocol::{
    Channels, Device, DeviceConfig, Fault, Levels, Reply, Request, Status, MAX_CHANNELS,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::client::{Client, Link, LinkStats};
use super::{LightConfig, LightController, LightError, Segment, SegmentLevels, SegmentMap};

/// Current per step of the simulated drivers (a 15-step channel tops out at 600 mA).
const MA_PER_STEP: u16 = 40;

/// The levels the simulated LEDs are driven at, shared with whoever renders the light (the simulated
/// camera samples it every frame). Cheap to clone and to read; written only by the device.
#[derive(Clone)]
pub struct LightState {
    inner: Arc<StateInner>,
}

struct StateInner {
    levels: [AtomicU8; MAX_CHANNELS],
    /// Bumped on every applied level, so a reader can tell whether anything changed.
    generation: AtomicU64,
    steps: u8,
    segments: SegmentMap,
}

impl LightState {
    fn new(segments: SegmentMap, steps: u8) -> LightState {
        LightState {
            inner: Arc::new(StateInner {
                levels: Default::default(),
                generation: AtomicU64::new(0),
                steps,
                segments,
            }),
        }
    }

    /// The level of every segment now.
    pub fn levels(&self) -> SegmentLevels {
        let mut out = SegmentLevels::OFF;
        for s in Segment::ALL {
            out[s] = self.channel_level(self.inner.segments.channel(s));
        }
        out
    }

    pub fn channel_level(&self, channel: u8) -> u8 {
        self.inner
            .levels
            .get(channel as usize)
            .map_or(0, |a| a.load(Ordering::Acquire))
    }

    /// `level / (steps - 1)`: 0 off, 1 full power.
    pub fn intensity(&self, segment: Segment) -> f32 {
        let top = self.inner.steps.saturating_sub(1).max(1) as f32;
        self.channel_level(self.inner.segments.channel(segment)) as f32 / top
    }

    /// Steps per channel (levels are `0..steps`).
    pub fn steps(&self) -> u8 {
        self.inner.steps
    }

    /// Count of levels applied so far; unchanged means the light is unchanged.
    pub fn generation(&self) -> u64 {
        self.inner.generation.load(Ordering::Acquire)
    }

    fn store(&self, channel: u8, level: u8) {
        if let Some(a) = self.inner.levels.get(channel as usize) {
            a.store(level, Ordering::Release);
            self.inner.generation.fetch_add(1, Ordering::AcqRel);
        }
    }
}

/// The simulated output stage.
pub struct SimChannels {
    n: u8,
    state: LightState,
    levels: [u8; MAX_CHANNELS],
    faults: [Fault; MAX_CHANNELS],
    /// Every `(channel, level)` applied, in order, when recording.
    applied: Option<Vec<(u8, u8)>>,
}

impl Channels for SimChannels {
    fn count(&self) -> u8 {
        self.n
    }

    fn apply(&mut self, channel: u8, level: u8) {
        if let Some(l) = self.levels.get_mut(channel as usize) {
            *l = level;
        }
        self.state.store(channel, level);
        if let Some(log) = &mut self.applied {
            log.push((channel, level));
        }
    }

    fn current_ma(&mut self, channel: u8) -> u16 {
        let c = channel as usize;
        let level = self.levels.get(c).copied().unwrap_or(0) as u16;
        match self.faults.get(c).copied().unwrap_or_default() {
            Fault::OpenCircuit | Fault::ReversePolarity => 0,
            // A short draws the driver's limit whatever the level.
            Fault::Short => MA_PER_STEP * 15,
            Fault::None | Fault::OverTemperature => level * MA_PER_STEP,
        }
    }

    fn fault(&mut self, channel: u8) -> Fault {
        self.faults
            .get(channel as usize)
            .copied()
            .unwrap_or_default()
    }
}

type SimDevice = Device<SimChannels, RamStorage>;

#[derive(Clone)]
enum Clock {
    Real(Instant),
    /// Milliseconds set by the test.
    Manual(Arc<AtomicU32>),
}

impl Clock {
    fn now_ms(&self) -> u32 {
        match self {
            // Wrapping on purpose: the firmware's tick is a wrapping u32.
            Clock::Real(t0) => t0.elapsed().as_millis() as u32,
            Clock::Manual(ms) => ms.load(Ordering::Acquire),
        }
    }
}

/// Options of a simulated controller.
#[derive(Debug, Clone)]
pub struct MockOptions {
    pub device: DeviceConfig,
    pub segments: SegmentMap,
    /// Time stands still unless [`MockDevice::advance_ms`] moves it (for watchdog tests).
    pub manual_clock: bool,
    /// Keep the log of every applied level ([`MockDevice::applied`]); off for long-running use.
    pub record_applied: bool,
}

impl Default for MockOptions {
    fn default() -> Self {
        MockOptions {
            device: DeviceConfig {
                model: "BRUSHCAM-SIM",
                ..DeviceConfig::default()
            },
            segments: SegmentMap::default(),
            manual_clock: false,
            record_applied: false,
        }
    }
}

impl MockOptions {
    /// Defaults with the address and segment map of `config`.
    pub fn from_config(config: &LightConfig) -> MockOptions {
        let mut o = MockOptions {
            segments: config.segments,
            ..MockOptions::default()
        };
        o.device.address = config.address;
        o
    }
}

/// A handle on the simulated device itself: its clock, channel faults, trigger input, applied levels.
#[derive(Clone)]
pub struct MockDevice {
    device: Arc<Mutex<SimDevice>>,
    clock: Clock,
    state: LightState,
    options: MockOptions,
}

impl MockDevice {
    pub fn new(options: MockOptions) -> MockDevice {
        let clock = if options.manual_clock {
            Clock::Manual(Arc::new(AtomicU32::new(0)))
        } else {
            Clock::Real(Instant::now())
        };
        let state = LightState::new(options.segments, options.device.steps);
        let device = Self::power_on(&options, &state, RamStorage::default(), clock.now_ms());
        MockDevice {
            device: Arc::new(Mutex::new(device)),
            clock,
            state,
            options,
        }
    }

    fn power_on(
        options: &MockOptions,
        state: &LightState,
        storage: RamStorage,
        now: u32,
    ) -> SimDevice {
        let channels = SimChannels {
            n: options.segments.channels(),
            state: state.clone(),
            levels: [0; MAX_CHANNELS],
            faults: [Fault::None; MAX_CHANNELS],
            applied: options.record_applied.then(Vec::new),
        };
        Device::new(options.device, channels, storage, now)
    }

    fn lock(&self) -> MutexGuard<'_, SimDevice> {
        // The device state stays consistent between calls, so a panicked holder leaves nothing half-done.
        self.device.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// The handle the simulated camera samples.
    pub fn light_state(&self) -> LightState {
        self.state.clone()
    }

    /// The levels applied now, per channel.
    pub fn levels(&self) -> Levels {
        self.lock().levels()
    }

    /// Every `(channel, level)` applied since power-on (empty unless recording).
    pub fn applied(&self) -> Vec<(u8, u8)> {
        self.lock().channels().applied.clone().unwrap_or_default()
    }

    /// Injects (or clears, with [`Fault::None`]) a fault on a channel's output stage.
    pub fn set_fault(&self, channel: u8, fault: Fault) {
        if let Some(f) = self.lock().channels_mut().faults.get_mut(channel as usize) {
            *f = fault;
        }
    }

    /// An edge on the strobe trigger input (the camera's strobe output). Returns whether a pattern was
    /// applied.
    pub fn trigger(&self) -> bool {
        self.lock().trigger()
    }

    /// Moves the manual clock forward (no effect with the real clock) and runs the watchdog.
    pub fn advance_ms(&self, ms: u32) {
        if let Clock::Manual(t) = &self.clock {
            t.fetch_add(ms, Ordering::AcqRel);
        }
        self.poll();
    }

    /// Runs the watchdog check now.
    pub fn poll(&self) {
        let now = self.clock.now_ms();
        self.lock().poll(now);
    }

    /// The device's own status, without going through the protocol.
    pub fn status(&self) -> Status {
        self.lock().status()
    }

    /// Switches the device off and on again: the saved defaults apply, the applied log restarts.
    pub fn power_cycle(&self) {
        let mut d = self.lock();
        let storage = *d.storage();
        let faults = d.channels().faults;
        *d = Self::power_on(&self.options, &self.state, storage, self.clock.now_ms());
        d.channels_mut().faults = faults;
    }

    fn feed(&self, bytes: &[u8], out: &mut impl Extend<u8>) {
        let now = self.clock.now_ms();
        let mut d = self.lock();
        for &b in bytes {
            if let Some(reply) = d.feed(b, now) {
                out.extend(reply.iter().copied());
            }
        }
    }
}

/// The in-process link: bytes go straight into the device, replies into a queue.
struct DeviceLink {
    device: MockDevice,
    pending: VecDeque<u8>,
}

impl Link for DeviceLink {
    fn name(&self) -> &str {
        "mock"
    }
    fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.device.feed(bytes, &mut self.pending);
        Ok(())
    }
    fn recv(&mut self, buf: &mut [u8], _wait: Duration) -> io::Result<usize> {
        let n = buf.len().min(self.pending.len());
        for (dst, src) in buf.iter_mut().zip(self.pending.drain(..n)) {
            *dst = src;
        }
        Ok(n)
    }
}

/// The simulated controller in-process: the same protocol client and reference device as the real
/// thing, without a port or a thread. The console and the simulated camera use it by default.
pub struct MockLightController {
    client: Client<DeviceLink>,
}

impl Default for MockLightController {
    fn default() -> Self {
        Self::new(MockOptions::default())
    }
}

impl MockLightController {
    pub fn new(options: MockOptions) -> MockLightController {
        let segments = options.segments;
        let address = options.device.address;
        let device = MockDevice::new(options);
        let link = DeviceLink {
            device,
            pending: VecDeque::new(),
        };
        // Nothing is lost in-process: no retry, and no wait since replies are already queued.
        let opts = super::client::ClientOptions {
            address,
            timeout: Duration::ZERO,
            retries: 0,
            first_seq: 0,
        };
        MockLightController {
            client: Client::new(link, opts, segments),
        }
    }

    /// With the address and segment map of `config`.
    pub fn from_config(config: &LightConfig) -> MockLightController {
        Self::new(MockOptions::from_config(config))
    }

    /// The simulated device behind this controller.
    pub fn device(&self) -> MockDevice {
        self.client.link().device.clone()
    }

    /// The handle the simulated camera samples to see the LEDs' actual levels.
    pub fn light_state(&self) -> LightState {
        self.client.link().device.light_state()
    }

    pub fn believed_levels(&self) -> Option<Levels> {
        self.client.believed_levels()
    }

    pub fn stats(&self) -> LinkStats {
        self.client.stats()
    }
}

impl LightController for MockLightController {
    fn transact(&mut self, request: &Request) -> Result<Reply, LightError> {
        self.client.transact(request)
    }
    fn segments(&self) -> SegmentMap {
        self.client.segments()
    }
}

/// Faults on one direction of the line, as probabilities per byte.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ByteFaults {
    /// Byte lost.
    pub drop: f64,
    /// Byte replaced by a different random byte.
    pub corrupt: f64,
}

/// What goes wrong on the simulated line.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FaultPlan {
    /// Seed of the fault generator (deterministic faults for a given byte stream).
    pub seed: u64,
    pub to_device: ByteFaults,
    pub to_host: ByteFaults,
    /// Every reply is held back this long before it is sent.
    pub reply_delay: Duration,
}

struct LineControl {
    plan: Mutex<FaultPlan>,
    silent: AtomicBool,
    stop: AtomicBool,
    unplug: AtomicBool,
}

/// The reference device on a thread behind the master end of a pseudo-terminal pair; the host gets the
/// slave end, a real `TTYPort`. Dropping it stops the thread.
pub struct PtyMock {
    device: MockDevice,
    control: Arc<LineControl>,
    thread: Option<JoinHandle<()>>,
    slave_name: String,
}

/// `TTYPort::pair()` is not thread-safe (serialport's own tests serialise it).
static PAIR_LOCK: Mutex<()> = Mutex::new(());

impl PtyMock {
    /// Starts the device; returns it and the host's end of the line.
    #[cfg(unix)]
    pub fn spawn(
        options: MockOptions,
        plan: FaultPlan,
    ) -> Result<(PtyMock, serialport::TTYPort), LightError> {
        let (mut master, slave) = {
            let _guard = PAIR_LOCK.lock().unwrap_or_else(PoisonError::into_inner);
            serialport::TTYPort::pair().map_err(|source| LightError::Open {
                port: "pty pair".into(),
                source,
            })?
        };
        let slave_name = serialport::SerialPort::name(&slave).unwrap_or_else(|| "pty".into());
        serialport::SerialPort::set_timeout(&mut master, Duration::from_millis(2)).map_err(
            |source| LightError::Open {
                port: slave_name.clone(),
                source,
            },
        )?;
        let device = MockDevice::new(options);
        let control = Arc::new(LineControl {
            plan: Mutex::new(plan),
            silent: AtomicBool::new(false),
            stop: AtomicBool::new(false),
            unplug: AtomicBool::new(false),
        });
        let thread = {
            let device = device.clone();
            let control = control.clone();
            std::thread::Builder::new()
                .name("mock-led-controller".into())
                .spawn(move || run_line(master, device, control, plan.seed))
                .map_err(|e| LightError::Disconnected {
                    port: slave_name.clone(),
                    command: "spawn",
                    source: e,
                })?
        };
        Ok((
            PtyMock {
                device,
                control,
                thread: Some(thread),
                slave_name: slave_name.clone(),
            },
            slave,
        ))
    }

    pub fn device(&self) -> &MockDevice {
        &self.device
    }

    /// Path of the host's end (for messages).
    pub fn port_name(&self) -> &str {
        &self.slave_name
    }

    /// Changes the line faults (the generator keeps its state).
    pub fn set_plan(&self, plan: FaultPlan) {
        *self
            .control
            .plan
            .lock()
            .unwrap_or_else(PoisonError::into_inner) = plan;
    }

    /// The device keeps acting on requests but stops answering.
    pub fn set_silent(&self, silent: bool) {
        self.control.silent.store(silent, Ordering::Release);
    }

    /// Pulls the cable: the master end closes; the host's port fails from then on.
    pub fn unplug(&mut self) {
        self.control.unplug.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for PtyMock {
    fn drop(&mut self) {
        self.control.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(unix)]
fn run_line(
    mut master: serialport::TTYPort,
    device: MockDevice,
    control: Arc<LineControl>,
    seed: u64,
) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut buf = [0u8; 256];
    let mut inbound = Vec::with_capacity(256);
    let mut reply = Vec::with_capacity(256);
    while !control.stop.load(Ordering::Acquire) && !control.unplug.load(Ordering::Acquire) {
        let n = match master.read(&mut buf) {
            Ok(n) => n,
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::TimedOut
                        | io::ErrorKind::WouldBlock
                        | io::ErrorKind::Interrupted
                ) =>
            {
                0
            }
            Err(e) => {
                // No host holds the port (it exited or was killed): the firmware runs on, its
                // watchdog included, and a host may open the port again. The pause is the
                // firmware's evaluation period (PROTOCOL.md: at least every 10 ms), not timing.
                tracing::trace!(error = %e, "no host on the mock controller's line");
                device.poll();
                std::thread::sleep(std::time::Duration::from_millis(10));
                continue;
            }
        };
        device.poll();
        if n == 0 {
            continue;
        }
        let plan = *control.plan.lock().unwrap_or_else(PoisonError::into_inner);
        inbound.clear();
        for &b in &buf[..n] {
            if let Some(b) = inject(&mut rng, plan.to_device, b) {
                inbound.push(b);
            }
        }
        reply.clear();
        device.feed(&inbound, &mut reply);
        if reply.is_empty() || control.silent.load(Ordering::Acquire) {
            continue;
        }
        if !plan.reply_delay.is_zero() {
            // Simulated latency of a slow controller, not test timing.
            std::thread::sleep(plan.reply_delay);
        }
        let out: Vec<u8> = reply
            .iter()
            .filter_map(|&b| inject(&mut rng, plan.to_host, b))
            .collect();
        if master.write_all(&out).is_err() {
            break;
        }
    }
    // Dropping `master` here closes the line.
}

/// One byte through a faulty line: `None` if dropped.
fn inject(rng: &mut ChaCha8Rng, f: ByteFaults, b: u8) -> Option<u8> {
    if f.drop > 0.0 && rng.gen_bool(f.drop.min(1.0)) {
        return None;
    }
    if f.corrupt > 0.0 && rng.gen_bool(f.corrupt.min(1.0)) {
        return Some(b ^ rng.gen_range(1..=255u8));
    }
    Some(b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn light_state_follows_the_device() {
        let mut c = MockLightController::default();
        let state = c.light_state();
        c.set(Segment::West, 15).unwrap();
        c.set(Segment::Ring, 3).unwrap();
        assert_eq!(state.levels(), SegmentLevels::new(0, 0, 0, 15, 3));
        assert_eq!(state.intensity(Segment::West), 1.0);
        assert_eq!(state.intensity(Segment::North), 0.0);
        c.all_off().unwrap();
        assert_eq!(state.levels(), SegmentLevels::OFF);
    }

    #[test]
    fn in_process_mock_tracks_belief_and_reports_refusals() {
        let mut c = MockLightController::default();
        c.set_all(SegmentLevels::new(1, 2, 3, 4, 5)).unwrap();
        assert_eq!(c.believed_levels().unwrap().as_slice(), &[1, 2, 3, 4, 5]);
        let e = c.set(Segment::North, 16).unwrap_err();
        assert_eq!(e.kind(), super::super::ErrorKind::OutOfRange);
        assert_eq!(c.get().unwrap(), SegmentLevels::new(1, 2, 3, 4, 5));
    }
}
