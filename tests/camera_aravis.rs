//! The Aravis backend against Aravis' fake GigE Vision camera (`arv-fake-gv-camera-0.8` from
//! Debian's aravis-tools), opened by its loopback address with no discovery: identify, read and
//! set features by their SFNC / legacy names, and stream at least 100 frames into the mosaicking
//! engine. Skips with a message when the fake camera binary is not installed.
#![cfg(feature = "aravis")]

use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::Duration;

use brushcam::device::camera::backend::aravis::AravisCamera;
use brushcam::device::camera::{
    Camera, CameraError, CameraHandle, CameraProfile, ErrorKind, Feature, HandleOptions,
    ProfileChoice, Unit,
};
use brushcam::imaging::{DemosaicMethod, FramePipeline};
use brushcam::mosaic::{Engine, EngineConfig};

const FAKE: &str = "arv-fake-gv-camera-0.8";
const ADDRESS: &str = "127.0.0.1";

/// The fake camera process, killed when the test ends.
struct FakeCamera(Child);

impl Drop for FakeCamera {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Starts the fake camera; a machine without it fails the test (it cannot run, so it must not
/// pass): `scripts/test.sh` installs it.
fn start_fake() -> FakeCamera {
    match Command::new(FAKE)
        .args(["-i", ADDRESS])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
    {
        Ok(child) => FakeCamera(child),
        Err(e) => panic!("cannot run {FAKE} ({e}): install Debian's aravis-tools"),
    }
}

/// Opens the fake camera once it listens; it needs a moment after spawning.
fn open_when_ready() -> Result<CameraHandle, CameraError> {
    let mut last = None;
    for _ in 0..100 {
        let opened = CameraHandle::open(
            Arc::new(|| Ok(Box::new(AravisCamera::open_gige(ADDRESS)?) as Box<dyn Camera>)),
            HandleOptions {
                label: format!("aravis:{ADDRESS}"),
                profile: ProfileChoice::Fixed(CameraProfile::neutral()),
                queue_capacity: 256,
            },
        );
        match opened {
            Ok(h) => return Ok(h),
            Err(e) => last = Some(e),
        }
        // Polling for the fake camera's socket to open, not timing anything.
        std::thread::sleep(Duration::from_millis(50));
    }
    Err(last.expect("at least one attempt"))
}

#[test]
fn fake_gige_camera_features_and_100_frames_into_the_engine() {
    let _fake = start_fake();
    let mut cam = open_when_ready().expect("fake camera opens by address");
    let id = cam.identity().clone();
    assert_eq!(id.backend, "aravis");
    assert_eq!(id.id, ADDRESS);
    assert!(id.vendor.contains("Aravis"), "{id}");
    assert!(id.model.contains("Fake"), "{id}");

    // Exposure by absolute value (SFNC ExposureTime or legacy ExposureTimeAbs, microseconds).
    let shutter = cam.feature_info(Feature::Shutter).unwrap();
    assert!(shutter.present);
    let abs = shutter.absolute.expect("exposure has a float node");
    assert_eq!(abs.unit, Unit::Seconds);
    assert!(abs.min < 0.005 && abs.max > 0.005, "{abs:?}");
    cam.set_absolute(Feature::Shutter, 0.005).unwrap();
    let back = cam.get_absolute(Feature::Shutter).unwrap();
    assert!((back - 0.005).abs() < 1e-6, "exposure read back {back}");
    let err = cam
        .set_absolute(Feature::Shutter, abs.max * 2.0)
        .unwrap_err();
    assert_eq!(err.kind(), ErrorKind::OutOfRange);

    // Gain: the fake camera exposes the legacy integer GainRaw (and a float Gain where present).
    let gain = cam.feature_info(Feature::Gain).unwrap();
    assert!(gain.present, "{gain:?}");
    if gain.raw_max > gain.raw_min {
        let raw = (gain.raw_min + gain.raw_max) / 2;
        cam.set_raw(Feature::Gain, raw).unwrap();
        assert_eq!(cam.get_raw(Feature::Gain).unwrap(), raw);
    } else {
        let g = gain.absolute.expect("gain has a float node");
        let v = (g.min + g.max) / 2.0;
        cam.set_absolute(Feature::Gain, v).unwrap();
        assert!((cam.get_absolute(Feature::Gain).unwrap() - v).abs() < 1e-6);
    }

    let mode = cam.current_mode().unwrap();
    assert!(mode.width > 0 && mode.height > 0);

    // Stream into the engine: the camera thread feeds the queue, this thread runs the pipeline
    // and the engine on every frame.
    cam.start().unwrap();
    let mut pipeline = FramePipeline::new(DemosaicMethod::Bilinear, None);
    let mut engine = Engine::new(EngineConfig::default(), mode.width, mode.height).unwrap();
    let mut last_seq = None;
    let mut processed = 0;
    while processed < 100 {
        let frame = cam
            .next_frame(Duration::from_secs(10))
            .expect("frame from fake camera");
        assert_eq!((frame.width, frame.height), (mode.width, mode.height));
        let gap = match last_seq {
            Some(prev) => (frame.sequence - prev) as u32,
            None => 1,
        };
        assert!(gap >= 1, "sequence numbers increase");
        last_seq = Some(frame.sequence);
        let out = pipeline.process(&frame).unwrap();
        engine.process(out.gray, out.rgb, gap).unwrap();
        processed += 1;
    }
    cam.stop().unwrap();
    assert_eq!(engine.frames_processed(), 100);
    let stats = cam.stats();
    assert!(stats.delivered >= 100, "{stats:?}");
    assert_eq!(stats.corrupt, 0, "{stats:?}");
}
