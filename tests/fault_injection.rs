//! Each simulated fault with its outcome asserted directly (the `faults.bscr` example runs the same
//! faults as a script): dropped and corrupt frames, a hanging call, a disconnect mid-scan with
//! re-acquisition onto the same mosaic, a silent, noisy or unplugged light controller, and an
//! engine slower than capture, on the runner's simulated clock and on the real engine thread.

use std::path::Path;
use std::sync::atomic::Ordering;
use std::time::Duration;

use brushcam::device::light::{LightController, Segment};
use brushcam::imaging::{DemosaicMethod, Frame, FramePipeline, PixelFormat};
use brushcam::mosaic::{Engine, EngineConfig};
use brushcam::scanner::live::{EngineCommand, EngineHandle};
use brushcam::script::run::StepFailure;
use brushcam::script::{parse, RunOptions, Runner};

fn runner() -> Runner {
    Runner::new(RunOptions::default())
}

/// Runs each line as a step; panics on the first one that does not pass. What each step measured
/// is printed (`--nocapture`), for the thresholds' comments.
fn steps(r: &mut Runner, text: &str) {
    let s = parse(text, Path::new("inline")).unwrap();
    for step in &s.steps {
        match r.step(&step.command) {
            Ok(m) => eprintln!("{}: {m}", step.text),
            Err(e) => panic!("line {}: {}: {e:?}", step.line, step.text),
        }
    }
}

fn fails(r: &mut Runner, line: &str) -> StepFailure {
    let s = parse(line, Path::new("inline")).unwrap();
    match r.step(&s.steps[0].command) {
        Ok(m) => panic!("{line} passed: {m}"),
        Err(e) => e,
    }
}

#[test]
fn dropped_frames_are_counted_and_tracking_holds_across_the_gap() {
    let mut r = runner();
    steps(&mut r, "connect mock webcam seed 2\nmove path line 4 1\nscan start\nwait frames 15\nfault camera drop 4\nwait frames 15");
    let stats = r.rig().unwrap().camera.stats();
    assert_eq!(stats.dropped, 4);
    let poses = r.scan_poses();
    assert_eq!(poses.len(), 30);
    // The gap shows in the sequence numbers; every frame around it tracked.
    assert_eq!(poses[15].0 - poses[14].0, 5);
    assert!(poses.iter().all(|p| p.2.is_tracked()), "{poses:?}");
    // Measured: 0.0264 px with the simulator's hashed noise (issue 16); the noise drawn decides
    // it: seeds 1 to 8 gave 0.012 to 0.031 px (0.0124 px here with the ChaCha8 noise before).
    steps(&mut r, "expect pose_error max below 0.045");
}

#[test]
fn a_corrupt_frame_is_rejected_counted_and_never_pasted() {
    let mut r = runner();
    steps(&mut r, "connect mock webcam\nmove path line 3 0\nscan start\nwait frames 5\nfault camera corrupt 2\nwait frames 5");
    let stats = r.rig().unwrap().camera.stats();
    assert_eq!(stats.corrupt, 2);
    assert_eq!(stats.delivered, 10);
    assert_eq!(r.scan_poses().len(), 10);
    steps(&mut r, "expect lost equals 0\nexpect corrupt equals 2");
}

#[test]
fn a_hanging_camera_call_times_out_and_reconnect_recovers() {
    let mut r = runner();
    steps(&mut r, "connect mock webcam\nfault camera hang shutter");
    let StepFailure::Error(e) = fails(&mut r, "set camera shutter 1500 raw") else {
        panic!("not an error");
    };
    assert_eq!(
        e.fail_kind(),
        brushcam::script::parse::FailKind::Timeout,
        "{e}"
    );
    assert!(e.to_string().contains("shutter"), "{e}");
    assert!(r.rig().unwrap().camera.needs_reconnect().is_some());
    steps(&mut r, "expect camera lost\nreconnect camera\nexpect camera connected\nset camera shutter 1500 raw\nexpect camera shutter raw equals 1500\nwait frames 2");
}

#[test]
fn disconnect_mid_scan_keeps_the_mosaic_and_resumes_onto_it() {
    let mut r = runner();
    steps(
        &mut r,
        "connect mock webcam seed 3\nmove path line 3 1\nscan start\nwait frames 30",
    );
    let before = r.canvas().unwrap().clone();
    steps(
        &mut r,
        "fault camera disconnect\nwait frames 10\nexpect camera lost",
    );
    // Nothing was lost, nothing was added.
    assert_eq!(r.canvas().unwrap().to_image(), before.to_image());
    assert_eq!(r.scan_poses().len(), 30);
    steps(
        &mut r,
        "move by -25 18\nreconnect camera\nmove path line 3 1\nwait frames 20",
    );
    let re = r
        .last_reacquisition()
        .expect("re-acquired against the mosaic");
    assert!(re.inliers > 0, "{re:?}");
    // Independent check: the re-acquired pose against the simulator's truth. Measured: 0.0404 px.
    steps(
        &mut r,
        "expect pose_error max below 0.08\nexpect lost equals 0",
    );
    let canvas = r.canvas().unwrap();
    assert!(canvas.covered_pixels() > before.covered_pixels());
    // The old mosaic is still there, unchanged where the new frames did not reach.
    let b = before.bounds().unwrap();
    let (x, y) = (b.min_x + 2, b.min_y + 2);
    assert_eq!(canvas.pixel(x, y), before.pixel(x, y));
}

#[test]
fn a_silent_light_controller_is_reported_and_its_levels_read_back_once_it_answers() {
    let mut r = runner();
    steps(&mut r, "connect mock webcam\nfault light silent");
    let StepFailure::Error(e) = fails(&mut r, "set light east 3") else {
        panic!()
    };
    assert_eq!(
        e.fail_kind(),
        brushcam::script::parse::FailKind::Timeout,
        "{e}"
    );
    let rig = r.rig().unwrap();
    // The device did act; the host does not claim to know.
    assert_eq!(rig.light.device_levels().unwrap().as_slice()[1], 3);
    assert!(rig.light.believed().is_none());
    steps(
        &mut r,
        "fault light talk\nexpect light east equals 3\nexpect light known",
    );
    let rig = r.rig().unwrap();
    assert_eq!(rig.light.believed(), rig.light.device_levels());
}

#[test]
fn serial_corruption_is_retried_and_never_leaves_a_wrong_level() {
    let mut r = runner();
    steps(
        &mut r,
        "connect mock webcam seed 9\nfault light corrupt 0.01",
    );
    let mut known_ok = 0;
    for k in 0..40u8 {
        let level = k % 16;
        let seg = Segment::ALL[k as usize % 5];
        let text = format!("set light {seg} {level}");
        let s = parse(&text, Path::new("i")).unwrap();
        let ok = r.step(&s.steps[0].command).is_ok();
        let rig = r.rig_mut().unwrap();
        let device = rig.light.device_levels().unwrap();
        let channel = rig.light.segments().channel(seg) as usize;
        if ok {
            assert_eq!(
                device.as_slice()[channel],
                level,
                "acknowledged but not applied"
            );
            known_ok += 1;
        }
        // Whatever the host believes is what the device has.
        if let Some(b) = rig.light.believed() {
            assert_eq!(b, device);
        }
    }
    assert!(known_ok > 30, "{known_ok} of 40 went through");
    assert!(
        r.rig().unwrap().light.retries() > 0,
        "corruption at 1% per byte needs retries"
    );
}

#[test]
fn an_unplugged_light_controller_is_not_connected_and_levels_unknown() {
    let mut r = runner();
    steps(
        &mut r,
        "connect mock webcam\nset light all 1 2 3 4 5\nfault light unplug",
    );
    let StepFailure::Error(e) = fails(&mut r, "set light ring 9") else {
        panic!()
    };
    assert_eq!(
        e.fail_kind(),
        brushcam::script::parse::FailKind::NotConnected,
        "{e}"
    );
    steps(&mut r, "expect light unknown");
    // The device kept what it last applied; nothing else.
    let rig = r.rig_mut().unwrap();
    assert_eq!(
        rig.light.device_levels().unwrap().as_slice(),
        &[1, 2, 3, 4, 5]
    );
}

#[test]
fn a_slow_engine_drops_frames_counted_with_a_bounded_queue() {
    let mut r = runner();
    steps(&mut r, "connect mock webcam seed 4\nmove path line 2 0.5\nscan start\nwait frames 10\nfault engine slow 2.5 queue 3\nwait frames 60\nfault engine normal");
    let c = r.counters();
    assert_eq!(c.frames, 70);
    assert!(c.queue_peak <= 3, "{c:?}");
    let processed = r.scan_poses().len() as u64;
    // Every frame is either processed or counted as dropped.
    assert_eq!(processed + c.queue_dropped, 70, "{c:?}");
    // About one in 2.5 frames gets through while slow.
    assert!((20..=32).contains(&(processed - 10)), "{processed}");
    // Measured: 0.0164 px.
    steps(
        &mut r,
        "expect lost equals 0\nexpect pose_error max below 0.03",
    );
}

#[test]
fn the_engine_thread_behind_a_drop_oldest_queue_counts_every_frame() {
    // Frames pushed faster than the engine consumes them: bounded queue, counted drops.
    let (w, h) = (160u32, 120u32);
    let frames: Vec<Frame> = (0..200u64)
        .map(|k| {
            let data: Vec<u8> = (0..w * h)
                .map(|i| (((i % w) as u64 * 7 + (i / w) as u64 * 13 + k * 3) % 251) as u8)
                .collect();
            Frame::new(PixelFormat::Gray8, w, h, data)
                .unwrap()
                .with_meta(k, Duration::from_millis(33 * k))
        })
        .collect();
    let capacity = 4;
    let (tx, rx) = brushcam::stream::drop_oldest(capacity);
    let engine = Engine::new(EngineConfig::default(), w, h).unwrap();
    let handle = EngineHandle::spawn(
        engine,
        FramePipeline::new(DemosaicMethod::Bilinear, None),
        rx,
    );
    for f in frames {
        // Never blocks: a full queue drops its oldest frame instead.
        tx.send(f);
    }
    let dropped = tx.dropped();
    drop(tx);
    // Bounded wait for the engine to drain what is left (at most the queue's capacity).
    let stats = handle.stats.clone();
    let processed = || {
        stats.frames_processed.load(Ordering::Relaxed)
            + stats.frames_rejected.load(Ordering::Relaxed)
    };
    for _ in 0..6000 {
        if processed() + dropped >= 200 {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let export = handle
        .export(Duration::from_secs(60))
        .expect("engine answers");
    handle.send(EngineCommand::Stop);
    assert_eq!(
        processed() + dropped,
        200,
        "every frame processed or counted as dropped"
    );
    assert_eq!(export.poses.len() as u64, processed());
    assert!(
        dropped > 0,
        "200 frames pushed at once into a queue of {capacity}"
    );
    // At most `capacity` frames were ever waiting: everything else was processed or dropped.
    assert!(200 - dropped - export.poses.len() as u64 <= capacity as u64);
}
