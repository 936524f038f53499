//! The capture path of a `CameraHandle` over the mock camera: sequence numbers and timestamps,
//! dropped frames counted from sequence gaps, corrupt frames discarded and counted, a disconnect
//! surfacing as an event and a reconnect that resumes the stream, and a hang during streaming.
//!
//! The renderer here is a fixture that writes the frame number into every pixel, so each frame
//! that arrives can be matched to the one the device made.

use std::sync::Arc;
use std::time::Duration;

use brushcam::device::camera::mock::RenderFn;
use brushcam::device::camera::{
    Camera, CameraEvent, CameraHandle, CameraProfile, ErrorKind, Feature, HandleOptions,
    MockControl, MockSpec, ProfileChoice,
};
use brushcam::geometry::Pose;
use brushcam::imaging::frame::{Frame, PixelFormat};

/// Generous bound for "this arrives eventually"; never asserted on.
const WAIT: Duration = Duration::from_secs(10);

fn numbered_renderer() -> RenderFn {
    Box::new(|_pose, _prev, _state, n| {
        Frame::new(
            PixelFormat::Yuv420p,
            320,
            240,
            vec![(n % 251) as u8; 320 * 240 * 3 / 2],
        )
        .expect("fixture frame size")
    })
}

fn mock() -> MockControl {
    let control = MockControl::new(MockSpec::webcam());
    control.set_renderer(numbered_renderer());
    control
}

fn open(control: &MockControl, queue: usize) -> CameraHandle {
    let c = control.clone();
    CameraHandle::open(
        Arc::new(move || Ok(Box::new(c.camera()) as Box<dyn Camera>)),
        HandleOptions {
            queue_capacity: queue,
            profile: ProfileChoice::Fixed(CameraProfile::neutral()),
            ..HandleOptions::default()
        },
    )
    .expect("mock opens")
}

fn recv(cam: &CameraHandle) -> Frame {
    cam.next_frame(WAIT).expect("a frame arrives")
}

#[test]
fn frames_carry_sequence_and_timestamps() {
    let control = mock();
    control.set_path(Box::new(|t| Pose::new(t as f64 * 2.0, 0.0, 0.0)));
    // A queue deep enough that nothing is evicted while the test reads the first frames.
    let mut cam = open(&control, 1000);
    cam.start().unwrap();
    let frames: Vec<Frame> = (0..10).map(|_| recv(&cam)).collect();
    cam.stop().unwrap();
    for (i, f) in frames.iter().enumerate() {
        assert_eq!(f.sequence, i as u64);
        assert_eq!(f.data[0], i as u8);
        // 30 fr/s: frame i at i/30 s.
        let expected = Duration::from_secs_f64(i as f64 / 30.0);
        assert_eq!(f.timestamp, expected);
        assert_eq!(
            control.true_pose(f.sequence),
            Some(Pose::new(i as f64 * 2.0, 0.0, 0.0))
        );
    }
    let s = cam.stats();
    assert!(s.delivered >= 10);
    assert_eq!((s.dropped, s.corrupt), (0, 0));
}

#[test]
fn dropped_and_corrupt_frames_are_counted() {
    let control = mock();
    let mut cam = open(&control, 1000);
    // Frames 5, 6, 7 are lost on the bus; frame 10 arrives truncated.
    control.schedule_drop(5, 3);
    control.schedule_corrupt(10);
    cam.start().unwrap();
    let mut seen = Vec::new();
    loop {
        let seq = recv(&cam).sequence;
        seen.push(seq);
        if seq >= 12 {
            break;
        }
    }
    cam.stop().unwrap();
    assert_eq!(seen, vec![0, 1, 2, 3, 4, 8, 9, 11, 12]);
    let s = cam.stats();
    assert_eq!(s.dropped, 3, "only the bus losses are drops");
    assert_eq!(s.corrupt, 1);
    let corrupt_event = cam
        .events()
        .try_iter()
        .find(|e| matches!(e, CameraEvent::Corrupt(_)));
    match corrupt_event {
        Some(CameraEvent::Corrupt(e)) => {
            assert_eq!(e.kind(), ErrorKind::Corrupt);
            assert!(e.to_string().contains("expected 115200"), "{e}");
        }
        _ => panic!("no corrupt event"),
    }
}

#[test]
fn disconnect_then_reconnect_resumes_the_stream() {
    let control = mock();
    let mut cam = open(&control, 1000);
    cam.start().unwrap();
    let before = recv(&cam);
    control.disconnect();
    // The loss arrives as an event, not as a frozen caller.
    let lost = loop {
        match cam.events().recv_timeout(WAIT).expect("an event") {
            CameraEvent::Lost(e) => break e,
            _ => continue,
        }
    };
    assert_eq!(lost.kind(), ErrorKind::Lost);
    assert!(lost.to_string().contains("bus jammed"), "{lost}");
    assert_eq!(
        cam.get_raw(Feature::Gain).unwrap_err().kind(),
        ErrorKind::Lost
    );
    // Drain what was captured before the jam.
    while cam.stream().try_recv().is_some() {}

    cam.reconnect().unwrap();
    assert!(control.is_connected());
    let after = recv(&cam);
    assert!(after.sequence > before.sequence, "the stream resumed");
    let after2 = recv(&cam);
    assert_eq!(after2.sequence, after.sequence + 1);
    assert_eq!(cam.stats().reconnects, 1);
    assert!(cam
        .events()
        .try_iter()
        .any(|e| matches!(e, CameraEvent::Reconnected)));
    cam.stop().unwrap();
}

#[test]
fn hang_while_streaming_then_reconnect_resumes() {
    let control = mock();
    let text = "[match]\n[features.gamma]\ntimeout_ms = 50\n";
    let profile =
        CameraProfile::parse(std::path::Path::new("hang.toml"), text).expect("profile parses");
    let c = control.clone();
    let mut cam = CameraHandle::open(
        Arc::new(move || Ok(Box::new(c.camera()) as Box<dyn Camera>)),
        HandleOptions {
            profile: ProfileChoice::Fixed(profile),
            queue_capacity: 1000,
            ..HandleOptions::default()
        },
    )
    .unwrap();
    cam.start().unwrap();
    recv(&cam);
    let gate = control.hang_on(Feature::Gamma);
    let err = cam.set_raw(Feature::Gamma, 30000).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Timeout);
    assert_eq!(err.feature(), Some(Feature::Gamma));
    // The stuck thread captures nothing; the reconnect puts a fresh one on the stream.
    cam.reconnect().unwrap();
    while cam.stream().try_recv().is_some() {}
    let a = recv(&cam);
    let b = recv(&cam);
    assert!(b.sequence > a.sequence);
    gate.release();
    cam.stop().unwrap();
}

#[test]
fn slow_consumer_loses_oldest_frames_not_memory() {
    let control = mock();
    let mut cam = open(&control, 2);
    cam.start().unwrap();
    // Let the device run ahead: wait until it has delivered well past the queue size. The
    // deadline only turns a stalled device into a loud failure instead of a hang; nothing is
    // decided by how long the wait took.
    let deadline = std::time::Instant::now() + 6 * WAIT;
    while cam.stats().delivered < 50 {
        assert!(
            std::time::Instant::now() < deadline,
            "the device delivered only {:?} in {:?}",
            cam.stats(),
            6 * WAIT
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    cam.stop().unwrap();
    let s = cam.stats();
    let mut left = 0;
    while cam.stream().try_recv().is_some() {
        left += 1;
    }
    assert!(left <= 2);
    assert_eq!(s.delivered, s.queue_dropped + left as u64);
    assert_eq!(s.dropped, 0, "queue evictions are not camera drops");
}
