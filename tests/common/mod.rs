//! Shared helpers of the engine's whole-run tests: surfaces (the photograph in `tests/fixtures/`,
//! a missing fixture failing the test; a generated printed page), simulated scans, and running the
//! engine over them.
#![allow(dead_code)]

use std::path::PathBuf;
use std::sync::Arc;

use brushcam::geometry::Pose;
use brushcam::imaging::{DemosaicMethod, FlatField, Frame, FramePipeline, PixelFormat};
use brushcam::mosaic::metrics::{compare, TrackMetrics};
use brushcam::mosaic::{Engine, EngineConfig, TrackStatus};
use brushcam::sim::{
    CameraModel, LightLevels, Renderer, Scan, SensorModel, SensorSettings, Surface,
};

/// `tests/fixtures/NAME` of this crate. A missing fixture is a failure, never a skip: a test that
/// cannot run must not pass.
pub fn fixture(name: &str) -> PathBuf {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name);
    assert!(
        p.is_file(),
        "test fixture {} is missing (see tests/fixtures/README.md)",
        p.display()
    );
    p
}

/// Seed of the generated printed page the tests scan.
pub const PRINTED_PAGE_SEED: u64 = 457;

/// A printed text page at the scanner's own resolution (about 18 px/mm), generated.
pub fn printed_page() -> Arc<Surface> {
    Arc::new(Surface::printed_page(PRINTED_PAGE_SEED))
}

/// The photograph (tests/fixtures/grace_hopper.jpg), upscaled as if printed large.
pub fn photograph(scale: f64) -> Arc<Surface> {
    let p = fixture("grace_hopper.jpg");
    Arc::new(Surface::from_image_file(&p, scale).expect("photograph loads"))
}

/// Renders `poses` (surface coordinates, centred on the surface) with the FO323C model.
pub fn scan(surface: Arc<Surface>, poses: Vec<Pose>, seed: u64) -> Scan {
    let renderer = Renderer::new(surface, CameraModel::fo323c(), SensorModel::default(), seed);
    Scan::new(
        renderer,
        poses,
        SensorSettings::default(),
        LightLevels::square(0.6),
    )
}

/// Moves a path built around `(2048, 1536)` to the centre of `surface`.
pub fn centred(poses: Vec<Pose>, surface: &Surface) -> Vec<Pose> {
    let (cx, cy) = surface.world_centre();
    poses
        .into_iter()
        .map(|p| Pose::new(p.x - 2048.0 + cx, p.y - 1536.0 + cy, p.theta))
        .collect()
}

/// Runs the engine over every frame (optionally flat-field corrected); returns the estimated
/// track and the engine.
pub fn run_engine_with(
    config: EngineConfig,
    flat: Option<FlatField>,
    frames: impl Iterator<Item = Frame>,
) -> (Vec<(Pose, TrackStatus)>, Option<Engine>) {
    let mut engine: Option<Engine> = None;
    let mut pipeline = FramePipeline::new(DemosaicMethod::Bilinear, flat);
    let mut track = Vec::new();
    for frame in frames {
        let (w, h) = (frame.width, frame.height);
        let e = engine.get_or_insert_with(|| Engine::new(config.clone(), w, h).expect("engine"));
        let p = pipeline.process(&frame).expect("frame converts");
        let report = e.process(p.gray, p.rgb, 1).expect("engine accepts frame");
        track.push((report.pose, report.status));
    }
    (track, engine)
}

pub fn run_engine(
    config: EngineConfig,
    frames: impl Iterator<Item = Frame>,
) -> (Vec<(Pose, TrackStatus)>, Option<Engine>) {
    run_engine_with(config, None, frames)
}

/// The flat field a perfect calibration would find: the simulator's true illumination per Bayer
/// site, normalised per channel.
pub fn true_flat_field(renderer: &mut Renderer, lights: &LightLevels) -> FlatField {
    let cam = renderer.camera().clone();
    let PixelFormat::Bayer8(pattern) = cam.format else {
        panic!("true_flat_field is for Bayer cameras")
    };
    let field = renderer.illumination_field(lights).bayer_plane(pattern);
    let (w, h) = (cam.width as usize, cam.height as usize);
    // Mean per Bayer site so that the correction keeps each channel's level.
    let mut sums = [0f64; 4];
    for y in 0..h {
        for x in 0..w {
            sums[(y & 1) * 2 + (x & 1)] += field[y * w + x] as f64;
        }
    }
    let means = sums.map(|s| s / (w * h / 4) as f64);
    let gains: Vec<f32> = (0..w * h)
        .map(|i| (means[((i / w) & 1) * 2 + ((i % w) & 1)] / field[i] as f64) as f32)
        .collect();
    FlatField::from_gains(cam.width, cam.height, 1, &gains, None).expect("valid gains")
}

/// Runs the engine over a scan and compares with its truth.
pub fn measure(
    config: EngineConfig,
    scan: Scan,
) -> (TrackMetrics, Vec<(Pose, TrackStatus)>, Vec<Pose>) {
    let truth = scan.truth().to_vec();
    let (track, _) = run_engine(config, scan.map(|(f, _)| f));
    let m = compare(&track, &truth, 1024, 768);
    (m, track, truth)
}
