//! The console on start restores a scan that was killed mid-way: the session is recovered (files
//! under `recovered/`), the operator is told, and the engine continues onto the restored mosaic.

use std::time::Duration;

use brushcam::console::app::{App, AppOptions};
use brushcam::console::color::ColorMode;
use brushcam::console::devices::{MockModel, Rig, RigOptions};
use brushcam::console::logging::LogBuffer;
use brushcam::geometry::Pose;
use brushcam::mosaic::config::BlendMode;
use brushcam::mosaic::{Canvas, EngineConfig, FrameReport};
use brushcam::session::{ScanSession, SessionInfo, SessionOptions};

#[test]
fn the_console_restores_a_killed_scan_on_start() {
    let root = tempfile::tempdir().unwrap();
    let (w, h) = (320u32, 240u32);
    let config = EngineConfig::default();
    // A killed scan of the webcam's frame size: checkpointed, never finished.
    let dir = root.path().join("2024-01-01T00-00-00Z");
    let mut session = ScanSession::create(
        &dir,
        SessionInfo {
            frame_width: w,
            frame_height: h,
            tile_size: config.mosaic.tile_size,
            px_per_mm: Some(5.6),
            started: "2024-01-01T00:00:00Z".into(),
            source: "test".into(),
        },
        SessionOptions::default(),
    )
    .unwrap();
    let mut canvas = Canvas::new(config.mosaic.tile_size);
    let rgb: Vec<u8> = (0..w * h * 3).map(|i| (i % 253) as u8).collect();
    for k in 0..3 {
        let p = Pose::new(40.0 * k as f64, 10.0 * k as f64, 0.0);
        canvas.paste(&rgb, w, h, p, BlendMode::Overwrite, 0);
        session.record(k, &FrameReport::idle(k, p)).unwrap();
    }
    session.checkpoint(&mut canvas).unwrap();
    drop(session);

    let rig = Rig::simulated(&RigOptions {
        model: MockModel::Webcam,
        seed: 3,
        paced: false,
        profiles: None,
        scripted: false,
    })
    .unwrap();
    let mut app = App::new(
        rig,
        AppOptions {
            sessions: root.path().to_path_buf(),
            engine: config,
            color_mode: ColorMode::TrueColor,
            calibration: None,
        },
        LogBuffer::new(),
    );
    app.start_engine().unwrap();
    let notice = app.state.notice.clone().expect("the operator is told");
    assert!(notice.text.contains("restored killed scan"), "{notice:?}");
    assert!(app.state.unsaved, "the restored mosaic is unsaved work");
    assert!(dir.join("recovered/mosaic.png").is_file());
    assert!(dir.join("recovered/poses.csv").is_file());
    // The engine holds the restored mosaic (it starts paused, so nothing has been added).
    let export = app
        .engine()
        .unwrap()
        .export(Duration::from_secs(30))
        .unwrap();
    assert_eq!(export.canvas.to_image(), canvas.to_image());
    app.shutdown();
}
