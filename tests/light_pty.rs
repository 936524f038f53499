//! The LED controller through the real serial driver: the reference device runs behind a
//! pseudo-terminal pair (`PtyMock`), the host drives the other end with `SerialLightController`.
//!
//! Every test holds `PTY` for its whole run: pseudo-terminal pairs are not created thread-safely and
//! the tests' timeouts should not compete for the two cores.
#![cfg(unix)]

use std::io::{Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::Duration;

use brushcam::device::light::mock::{ByteFaults, MockOptions};
use brushcam::device::light::{
    ErrorKind, Fault, FaultPlan, LightConfig, LightController, LightError, PtyMock, Segment,
    SegmentLevels, SerialLightController,
};
use firmware_protocol::frame::Decoder;
use firmware_protocol::{DeviceError, Identity, Levels, Reply, Request};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serialport::TTYPort;

static PTY: Mutex<()> = Mutex::new(());

fn serial() -> MutexGuard<'static, ()> {
    PTY.lock().unwrap_or_else(PoisonError::into_inner)
}

fn config(timeout_ms: u64, retries: u32) -> LightConfig {
    LightConfig {
        timeout: Duration::from_millis(timeout_ms),
        retries,
        first_seq: 0,
        ..LightConfig::default()
    }
}

fn start(
    options: MockOptions,
    plan: FaultPlan,
    cfg: &LightConfig,
) -> (PtyMock, SerialLightController<TTYPort>) {
    let (mock, port) = PtyMock::spawn(options, plan).expect("pty pair");
    let name = mock.port_name().to_string();
    let host = SerialLightController::new(port, &name, cfg).expect("handshake with the mock");
    (mock, host)
}

/// A line between the host and the mock that holds every reply back until the host sends again:
/// the host's next bytes (a retry, or the next request) prove that it has stopped waiting for
/// what came before, so each first attempt's reply arrives after that attempt's timeout however
/// loaded the machine is. An explicit handshake in place of a race between a reply delay and the
/// host's timeout. Bytes are passed on in order and none is lost, only delayed.
struct HoldingRelay {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl HoldingRelay {
    /// Relays between `device` (the mock's host end) and a new pair; returns the host's end.
    fn spawn(mut device: TTYPort) -> (HoldingRelay, TTYPort) {
        let (mut host, host_end) = TTYPort::pair().expect("pty pair");
        // Poll periods of the relay loop, not test timing.
        serialport::SerialPort::set_timeout(&mut host, Duration::from_millis(2)).unwrap();
        serialport::SerialPort::set_timeout(&mut device, Duration::from_millis(2)).unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let stop = stop.clone();
            std::thread::spawn(move || {
                let idle = |e: &std::io::Error| {
                    matches!(
                        e.kind(),
                        std::io::ErrorKind::TimedOut
                            | std::io::ErrorKind::WouldBlock
                            | std::io::ErrorKind::Interrupted
                    )
                };
                let mut held = Vec::new();
                let mut buf = [0u8; 256];
                while !stop.load(Ordering::Acquire) {
                    match host.read(&mut buf) {
                        Ok(n) if n > 0 => {
                            // The host moved on: what the device said before goes out now.
                            if host.write_all(&held).is_err() {
                                return;
                            }
                            held.clear();
                            if device.write_all(&buf[..n]).is_err() {
                                return;
                            }
                        }
                        Ok(_) => {}
                        Err(e) if idle(&e) => {}
                        Err(_) => return,
                    }
                    match device.read(&mut buf) {
                        Ok(n) => held.extend_from_slice(&buf[..n]),
                        Err(e) if idle(&e) => {}
                        Err(_) => return,
                    }
                }
            })
        };
        (
            HoldingRelay {
                stop,
                thread: Some(thread),
            },
            host_end,
        )
    }
}

impl Drop for HoldingRelay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn recording() -> MockOptions {
    MockOptions {
        record_applied: true,
        ..MockOptions::default()
    }
}

#[test]
fn every_command_through_the_pty() {
    let _g = serial();
    let (mock, mut host) = start(recording(), FaultPlan::default(), &config(200, 2));
    let dev = mock.device().clone();

    let id = host.identify().unwrap();
    assert_eq!(id.model(), "BRUSHCAM-SIM");
    assert_eq!(id.protocol, firmware_protocol::PROTOCOL_VERSION);
    assert_eq!((id.channels(), id.steps), (5, 16));
    assert_eq!(id.max.as_slice(), &[15; 5]);

    host.set(Segment::East, 9).unwrap();
    assert_eq!(dev.levels().as_slice(), &[0, 9, 0, 0, 0]);
    host.set_all(SegmentLevels::new(1, 2, 3, 4, 5)).unwrap();
    assert_eq!(dev.levels().as_slice(), &[1, 2, 3, 4, 5]);
    assert_eq!(host.get().unwrap(), SegmentLevels::new(1, 2, 3, 4, 5));

    let status = host.status().unwrap();
    let levels: Vec<u8> = status.channels().iter().map(|c| c.level).collect();
    assert_eq!(levels, [1, 2, 3, 4, 5]);
    // The simulated drivers give 40 mA per step.
    assert_eq!(status.channels()[4].current_ma, 200);
    assert!(status.channels().iter().all(|c| c.fault == Fault::None));
    assert!(!status.watchdog_tripped() && !status.strobe_armed());

    host.all_off().unwrap();
    assert_eq!(dev.levels().as_slice(), &[0; 5]);

    host.set_max(Segment::Ring, 10).unwrap();
    assert_eq!(
        host.identify().unwrap().max.as_slice(),
        &[15, 15, 15, 15, 10]
    );

    // Saved defaults come back at power-on.
    host.set_all(SegmentLevels::new(0, 0, 0, 0, 7)).unwrap();
    host.save_defaults().unwrap();
    host.all_off().unwrap();
    dev.power_cycle();
    assert_eq!(dev.levels().as_slice(), &[0, 0, 0, 0, 7]);
    assert_eq!(dev.applied(), vec![(0, 0), (1, 0), (2, 0), (3, 0), (4, 7)]);
    assert_eq!(
        host.identify().unwrap().max.as_slice(),
        &[15, 15, 15, 15, 10]
    );

    // Strobe: armed, stepped by the protocol and by the trigger input, stopped.
    host.strobe(&[
        SegmentLevels::only(Segment::North, 15),
        SegmentLevels::only(Segment::South, 15),
    ])
    .unwrap();
    assert!(host.status().unwrap().strobe_armed());
    host.strobe_step().unwrap();
    assert_eq!(dev.levels().as_slice(), &[15, 0, 0, 0, 0]);
    assert!(dev.trigger());
    assert_eq!(dev.levels().as_slice(), &[0, 0, 15, 0, 0]);
    host.strobe_stop().unwrap();
    assert_eq!(dev.levels().as_slice(), &[0, 0, 0, 0, 7]);
    let e = host.strobe_step().unwrap_err();
    assert!(
        matches!(
            e,
            LightError::Refused {
                error: DeviceError::StrobeNotArmed,
                ..
            }
        ),
        "{e}"
    );

    host.watchdog(Duration::from_secs(2), SegmentLevels::OFF)
        .unwrap();
    assert!(host.status().unwrap().flags & firmware_protocol::Status::WATCHDOG_ENABLED != 0);
    host.watchdog(Duration::ZERO, SegmentLevels::OFF).unwrap();
    assert_eq!(host.stats().failures, 0);
}

#[test]
fn watchdog_falls_back_to_safe_levels_when_the_host_is_silent() {
    let _g = serial();
    let options = MockOptions {
        manual_clock: true,
        ..recording()
    };
    let (mock, mut host) = start(options, FaultPlan::default(), &config(200, 2));
    let dev = mock.device().clone();
    host.watchdog(
        Duration::from_millis(500),
        SegmentLevels::only(Segment::Ring, 2),
    )
    .unwrap();
    host.set_all(SegmentLevels::new(15, 15, 15, 15, 15))
        .unwrap();

    // Each request resets the watchdog.
    for _ in 0..4 {
        dev.advance_ms(400);
        assert!(!host.status().unwrap().watchdog_tripped());
    }
    assert_eq!(dev.levels().as_slice(), &[15; 5]);

    dev.advance_ms(500);
    assert_eq!(
        dev.levels().as_slice(),
        &[15; 5],
        "exactly the timeout is not yet silence"
    );
    dev.advance_ms(1);
    assert_eq!(dev.levels().as_slice(), &[0, 0, 0, 0, 2]);
    let s = host.status().unwrap();
    assert!(s.watchdog_tripped());
    assert_eq!(s.channels()[4].level, 2);

    // A new setting from the host takes over again and clears the flag.
    host.set(Segment::North, 4).unwrap();
    let s = host.status().unwrap();
    assert!(!s.watchdog_tripped());
    assert_eq!(s.channels()[0].level, 4);
}

#[test]
fn strobe_steps_one_pattern_per_trigger() {
    let _g = serial();
    let (mock, mut host) = start(recording(), FaultPlan::default(), &config(200, 2));
    let dev = mock.device().clone();
    host.set(Segment::Ring, 5).unwrap();
    let patterns: Vec<SegmentLevels> = Segment::SQUARE
        .iter()
        .map(|&s| SegmentLevels::only(s, 12))
        .collect();
    host.strobe(&patterns).unwrap();
    // Arming changes nothing until the first trigger.
    assert_eq!(dev.levels().as_slice(), &[0, 0, 0, 0, 5]);
    let before = dev.applied().len();
    for frame in 0..10 {
        assert!(dev.trigger());
        let expect = host.segments().to_channels(&patterns[frame % 4]);
        assert_eq!(dev.levels(), expect, "frame {frame}");
        assert_eq!(dev.light_state().levels(), patterns[frame % 4]);
        assert_eq!(host.status().unwrap().strobe_next as usize, (frame + 1) % 4);
    }
    assert_eq!(dev.applied().len() - before, 10 * 5);
    // A level command ends the strobe; triggers then do nothing.
    host.all_off().unwrap();
    assert!(!dev.trigger());
    assert!(!host.status().unwrap().strobe_armed());

    // A strobe pattern above a maximum is refused as a whole.
    host.set_max(Segment::West, 3).unwrap();
    let e = host
        .strobe(&[SegmentLevels::only(Segment::West, 4)])
        .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::OutOfRange);
    assert!(!host.status().unwrap().strobe_armed());
}

#[test]
fn out_of_range_levels_are_refused_and_change_nothing() {
    let _g = serial();
    let (mock, mut host) = start(recording(), FaultPlan::default(), &config(200, 2));
    let dev = mock.device().clone();
    host.set_all(SegmentLevels::new(1, 1, 1, 1, 1)).unwrap();
    let applied = dev.applied().len();

    let e = host.set(Segment::North, 16).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::OutOfRange);
    assert!(
        matches!(
            e,
            LightError::Refused {
                error: DeviceError::LevelAboveMax {
                    channel: 0,
                    level: 16,
                    max: 15
                },
                ..
            }
        ),
        "{e}"
    );
    assert!(
        e.to_string().contains("#00"),
        "the raw reply is in the message: {e}"
    );

    host.set_max(Segment::South, 7).unwrap();
    assert!(host.set(Segment::South, 7).is_ok());
    let e = host.set(Segment::South, 8).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::OutOfRange);
    // Atomic: one bad level refuses the whole set.
    let e = host.set_all(SegmentLevels::new(2, 2, 8, 2, 2)).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::OutOfRange);
    let e = host.set_channel(9, 1).unwrap_err();
    assert!(
        matches!(
            e,
            LightError::Refused {
                error: DeviceError::NoSuchChannel { channel: 9 },
                ..
            }
        ),
        "{e}"
    );
    let e = host
        .watchdog(
            Duration::from_secs(1),
            SegmentLevels::only(Segment::South, 9),
        )
        .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::OutOfRange);

    assert_eq!(dev.levels().as_slice(), &[1, 1, 7, 1, 1]);
    assert_eq!(
        dev.applied().len(),
        applied + 1,
        "only the accepted set applied anything"
    );
    assert_eq!(host.believed_levels().unwrap().as_slice(), &[1, 1, 7, 1, 1]);
}

#[test]
fn channel_faults_are_reported_and_shorts_refuse_power() {
    let _g = serial();
    let (mock, mut host) = start(recording(), FaultPlan::default(), &config(200, 2));
    let dev = mock.device().clone();
    host.set_all(SegmentLevels::new(3, 3, 3, 3, 3)).unwrap();
    dev.set_fault(1, Fault::OpenCircuit);
    dev.set_fault(2, Fault::ReversePolarity);
    dev.set_fault(3, Fault::OverTemperature);
    let s = host.status().unwrap();
    let faults: Vec<Fault> = s.channels().iter().map(|c| c.fault).collect();
    assert_eq!(
        faults,
        [
            Fault::None,
            Fault::OpenCircuit,
            Fault::ReversePolarity,
            Fault::OverTemperature,
            Fault::None
        ]
    );
    assert_eq!(s.channels()[1].current_ma, 0);
    assert_eq!(s.channels()[0].current_ma, 120);

    dev.set_fault(4, Fault::Short);
    let e = host.set(Segment::Ring, 5).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Refused);
    assert!(matches!(
        e,
        LightError::Refused {
            error: DeviceError::ChannelFaulted {
                channel: 4,
                fault: Fault::Short
            },
            ..
        }
    ));
    // Switching a faulted channel off is always allowed.
    host.set(Segment::Ring, 0).unwrap();
    assert_eq!(dev.levels().as_slice(), &[3, 3, 3, 3, 0]);
}

#[test]
fn late_replies_are_matched_by_sequence_number() {
    let _g = serial();
    let (mock, device_end) = PtyMock::spawn(recording(), FaultPlan::default()).expect("pty pair");
    let (_relay, host_end) = HoldingRelay::spawn(device_end);
    // The timeout is what every first attempt waits; it decides nothing (the relay holds the
    // reply until the retry), and the retry's reply, already on its way, gets 4 more attempts.
    let cfg = config(100, 4);
    let mut host =
        SerialLightController::new(host_end, mock.port_name(), &cfg).expect("handshake via relay");
    let dev = mock.device().clone();
    let before = host.stats().retries;
    // Every reply comes after the first attempt's timeout; the retry is recognised by the device and
    // answered without acting twice, and the stale duplicate reply is skipped by the next request.
    for level in 1..6 {
        host.set(Segment::North, level).unwrap();
        assert_eq!(host.get().unwrap()[Segment::North], level);
    }
    // Each of the 10 requests was retried at least once (more only if a retry's reply, held for
    // nothing, was slower than 100 ms).
    assert!(host.stats().retries - before >= 10, "{:?}", host.stats());
    // Power-on zeros, then one apply per set: no retry applied twice.
    let applied: Vec<(u8, u8)> = dev.applied()[5..].to_vec();
    assert_eq!(applied, (1..6).map(|l| (0, l)).collect::<Vec<_>>());
}

#[test]
fn a_silent_device_times_out_and_an_unplugged_one_is_not_connected() {
    let _g = serial();
    // The silent device times out whatever the timeout is; 200 ms keeps the answering device's
    // replies well inside it on a loaded machine.
    let (mut mock, mut host) = start(recording(), FaultPlan::default(), &config(200, 2));
    mock.set_silent(true);
    let e = host.set(Segment::West, 3).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Timeout);
    assert!(e.to_string().contains("after 3 attempts"), "{e}");
    assert!(e.to_string().contains("nothing received"), "{e}");
    // The device acted on it (silent, not deaf), and the host knows it does not know.
    assert_eq!(mock.device().levels().get(3), Some(3));
    assert_eq!(host.believed_levels(), None);
    mock.set_silent(false);
    assert_eq!(host.get().unwrap()[Segment::West], 3);
    assert!(host.believed_levels().is_some());

    mock.unplug();
    let e = host.status().unwrap_err();
    assert!(
        matches!(e.kind(), ErrorKind::NotConnected | ErrorKind::Timeout),
        "{e}"
    );
    // Once the hang-up is seen, every request says so.
    let e = host.identify().unwrap_err();
    assert_eq!(e.kind(), ErrorKind::NotConnected, "{e}");
}

#[test]
fn an_absent_port_is_not_connected() {
    let cfg = LightConfig {
        port: "/dev/brushcam-no-such-port".into(),
        ..config(30, 0)
    };
    let e = SerialLightController::open(&cfg)
        .err()
        .expect("no such port");
    assert_eq!(e.kind(), ErrorKind::NotConnected);
    assert!(e.to_string().contains("/dev/brushcam-no-such-port"), "{e}");
}

#[test]
fn another_protocol_version_is_refused_with_the_raw_reply() {
    let _g = serial();
    let (mut master, slave) = TTYPort::pair().expect("pty pair");
    serialport::SerialPort::set_timeout(&mut master, Duration::from_millis(500)).unwrap();
    // A controller of a future protocol: answers identify with version 2.
    let fake = std::thread::spawn(move || {
        let mut d = Decoder::new();
        let mut buf = [0u8; 64];
        loop {
            let Ok(n) = master.read(&mut buf) else {
                return master;
            };
            for &b in &buf[..n] {
                if let Some(Ok(f)) = d.push(b) {
                    assert_eq!(Request::from_frame(&f), Ok(Request::Identify));
                    let id = Identity::new(
                        "FUTURE-LED",
                        [2, 0, 0],
                        2,
                        16,
                        Levels::from_slice(&[15; 5]).unwrap(),
                    )
                    .unwrap();
                    let line = Reply::Identity(id)
                        .to_frame(f.addr, f.seq)
                        .unwrap()
                        .encode();
                    master.write_all(line.as_bytes()).unwrap();
                    // Keep the line open until the host has read the reply.
                    return master;
                }
            }
        }
    });
    let e = SerialLightController::new(slave, "pty", &config(500, 0))
        .err()
        .expect("version mismatch");
    let _master = fake.join().unwrap();
    assert_eq!(e.kind(), ErrorKind::Protocol);
    let msg = e.to_string();
    assert!(
        msg.contains("version 2") && msg.contains("FUTURE-LED"),
        "{msg}"
    );
}

/// One random host command and the `(channel, level)` applies it would cause if executed.
fn random_command(rng: &mut ChaCha8Rng) -> (Request, Vec<(u8, u8)>, bool) {
    match rng.gen_range(0..10) {
        0..=3 => {
            let (channel, level) = (rng.gen_range(0..5), rng.gen_range(0..=15));
            (
                Request::SetLevel { channel, level },
                vec![(channel, level)],
                true,
            )
        }
        4..=5 => {
            let l: Vec<u8> = (0..5).map(|_| rng.gen_range(0..=15)).collect();
            let applies = l.iter().enumerate().map(|(c, &v)| (c as u8, v)).collect();
            (
                Request::SetAll(Levels::from_slice(&l).unwrap()),
                applies,
                true,
            )
        }
        6 => (Request::AllOff, (0..5).map(|c| (c, 0)).collect(), true),
        7 => (Request::GetLevels, vec![], true),
        8 => (Request::Status, vec![], true),
        // Out of range: must be refused, whatever the line does to it.
        _ => (
            Request::SetLevel {
                channel: rng.gen_range(0..5),
                level: rng.gen_range(16..=40),
            },
            vec![],
            false,
        ),
    }
}

#[test]
fn one_percent_corruption_both_ways_never_applies_a_wrong_level() {
    let _g = serial();
    let faults = ByteFaults {
        drop: 0.0,
        corrupt: 0.01,
    };
    let plan = FaultPlan {
        seed: 7,
        to_device: faults,
        to_host: faults,
        reply_delay: Duration::ZERO,
    };
    // A corrupted request gets no answer, so that attempt waits out the timeout (about 140 times
    // in the run). 100 ms keeps an answered attempt's reply inside it on a loaded machine; a
    // timeout that fires anyway is only one more retry.
    let (mock, mut host) = start(recording(), plan, &config(100, 12));
    let dev = mock.device().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(2006);

    let mut log_pos = 5; // power-on zeros
    let mut failed = 0;
    for i in 0..600 {
        let (request, applies, valid) = random_command(&mut rng);
        let result = host.transact(&request);
        let log = dev.applied();
        match &result {
            Ok(_) => {
                assert!(valid, "command {i}: out-of-range {request:?} accepted");
                assert_eq!(
                    log[log_pos..],
                    applies[..],
                    "command {i}: {request:?} applied otherwise"
                );
                log_pos += applies.len();
            }
            Err(LightError::Refused { error, .. }) => {
                assert!(!valid, "command {i}: valid {request:?} refused: {error}");
                assert_eq!(
                    log.len(),
                    log_pos,
                    "command {i}: refused {request:?} applied something"
                );
            }
            Err(e) => {
                // Lost every attempt: applied once or not at all, and nothing else.
                failed += 1;
                assert_eq!(e.kind(), ErrorKind::Timeout, "command {i}: {e}");
                let tail = &log[log_pos..];
                assert!(
                    tail.is_empty() || tail == &applies[..],
                    "command {i}: {request:?} applied {tail:?}"
                );
                log_pos = log.len();
            }
        }
    }
    assert_eq!(
        dev.applied().len(),
        log_pos,
        "nothing applied behind the host's back"
    );
    if host.believed_levels().is_none() {
        host.get_channels().unwrap();
    }
    assert_eq!(
        host.believed_levels(),
        Some(dev.levels()),
        "host belief == device state"
    );

    let stats = host.stats();
    let rx_errors = dev.status().rx_errors;
    // Measured (seeds 7 and 2006): 292 retries, 140 corrupt replies, 140 device rx errors, no
    // command unresolved. Bounds at about half: the faults follow the bytes on the line, which
    // a late retry changes.
    assert!(
        stats.retries > 150 && stats.corrupt_replies > 70 && rx_errors > 70,
        "faults really happened: {stats:?}, device rx errors {rx_errors}"
    );
    // Thirteen attempts all lost at 1 % corruption a byte does not happen on a working link.
    assert_eq!(failed, 0, "commands lost every attempt: {stats:?}");
    eprintln!("600 commands: {stats:?}, device rx errors {rx_errors}, {failed} unresolved");
}

/// Issue 12 point 4: the console's rig arms the controller's watchdog when it connects, its
/// status poll feeds it, and a host that stops talking (killed) leaves the lights at their safe
/// levels. The simulated controller's manual clock makes the timing exact.
#[cfg(unix)]
#[test]
fn the_console_rig_arms_the_watchdog_and_a_silent_host_leaves_the_lights_safe() {
    use brushcam::console::app::{App, AppOptions};
    use brushcam::console::color::ColorMode;
    use brushcam::console::devices::{MockModel, Rig, RigOptions};
    use brushcam::console::logging::LogBuffer;
    use brushcam::device::light::mock::MockOptions;
    use brushcam::device::light::{FaultPlan, PtyMock, WATCHDOG_TIMEOUT};
    let (mock, host_end) = PtyMock::spawn(
        MockOptions {
            manual_clock: true,
            ..MockOptions::default()
        },
        FaultPlan::default(),
    )
    .expect("pseudo-terminal pair");
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("devices.toml");
    std::fs::write(
        &config,
        format!(
            "[light]\nport = \"{}\"\ntimeout_ms = 300\nretries = 3\n\n[camera]\ncamera = \"mock:webcam\"\n",
            mock.port_name()
        ),
    )
    .unwrap();
    let rig = Rig::from_config(
        &config,
        &RigOptions {
            model: MockModel::Webcam,
            paced: false,
            ..RigOptions::default()
        },
    )
    .unwrap();
    drop(host_end);
    let mut app = App::new(
        rig,
        AppOptions {
            sessions: dir.path().join("sessions"),
            engine: brushcam::mosaic::EngineConfig::default(),
            color_mode: ColorMode::TrueColor,
            calibration: None,
        },
        LogBuffer::new(),
    );
    let status = mock.device().status();
    assert!(
        status.flags & brushcam::device::light::Status::WATCHDOG_ENABLED != 0,
        "armed on connect"
    );
    assert_eq!(mock.device().levels().as_slice(), &[8, 8, 8, 8, 0]);
    // The console's once-a-second status poll feeds it: ten seconds of device time pass with
    // the lights on.
    let t0 = std::time::Instant::now();
    let step = std::time::Duration::from_millis(1100);
    let ms = (step.as_millis() as u32).min(WATCHDOG_TIMEOUT.as_millis() as u32 - 1);
    for k in 1..=10u32 {
        mock.device().advance_ms(ms);
        app.tick(t0 + step * k);
        app.settle();
        assert_eq!(
            mock.device().levels().as_slice(),
            &[8, 8, 8, 8, 0],
            "fed at tick {k}"
        );
    }
    // The console is killed: nothing talks to the controller any more.
    std::mem::forget(app);
    mock.device()
        .advance_ms(WATCHDOG_TIMEOUT.as_millis() as u32 - 10);
    assert_eq!(mock.device().levels().as_slice(), &[8, 8, 8, 8, 0]);
    mock.device().advance_ms(20);
    assert_eq!(
        mock.device().levels().as_slice(),
        &[0; 5],
        "the watchdog set the safe levels"
    );
    assert!(mock.device().status().flags & brushcam::device::light::Status::WATCHDOG_TRIPPED != 0);
}
