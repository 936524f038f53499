//! The lens fit against OpenCV's `calibrateCamera` on the same frames: nine stored views of the
//! simulated checkerboard (`tests/fixtures/lens/view_*.pgm`, the simulated webcam through
//! `sim::target::calibration_lens`) and the figures `tests/fixtures/lens/opencv_calibrate.py`
//! printed for them (`opencv_figures.toml`), with the same held focal length and principal point
//! and k3 held. OpenCV is not needed to run this test, only to refresh the figures.

use std::path::PathBuf;

use brushcam::calibration::lens::fit::max_field_difference;
use brushcam::calibration::lens::{calibrate, Checkerboard, DetectOptions, FitOptions};
use brushcam::imaging::LensModel;

const VIEWS: usize = 9;

fn dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/lens")
}

/// Regenerates the stored frames (then run the Python script for the figures).
#[test]
#[ignore]
fn write_fixture_frames() {
    use brushcam::imaging::{DemosaicMethod, FramePipeline};
    use brushcam::sim::target::{
        calibration_lens, calibration_poses, checkerboard_surface, TargetLayout,
    };
    use brushcam::sim::{CameraModel, LightLevels, Renderer, SensorModel, SensorSettings};
    let mut camera = CameraModel::webcam();
    camera.lens = Some(calibration_lens(&camera));
    let b = Checkerboard::DEFAULT;
    let layout = TargetLayout {
        squares_x: b.squares_x,
        squares_y: b.squares_y,
        square_mm: b.square_mm,
    };
    let target = checkerboard_surface(&layout, camera.px_per_mm, 1.0).unwrap();
    let mut r = Renderer::new(target.surface.clone(), camera, SensorModel::default(), 7);
    let mut pipeline = FramePipeline::new(DemosaicMethod::Bilinear, None);
    for (k, pose) in calibration_poses(&target, VIEWS).into_iter().enumerate() {
        let frame = r.render(
            pose,
            None,
            &SensorSettings::default(),
            &LightLevels::default(),
        );
        let g = pipeline.process_gray(&frame).unwrap();
        let bytes = brushcam::sequence::pgm::encode(g.width, g.height, g.gray);
        brushcam::fsio::write_atomic(&dir().join(format!("view_{k:02}.pgm")), &bytes).unwrap();
    }
}

fn figure(t: &toml::Table, key: &str) -> f64 {
    t.get(key)
        .and_then(|v| v.as_float())
        .unwrap_or_else(|| panic!("opencv_figures.toml has no number {key}"))
}

#[test]
fn matches_opencv_calibrate_camera() {
    let figures: toml::Table = std::fs::read_to_string(dir().join("opencv_figures.toml"))
        .expect("tests/fixtures/lens/opencv_figures.toml")
        .parse()
        .unwrap();
    let mut frames = Vec::new();
    for k in 0..VIEWS {
        let path = dir().join(format!("view_{k:02}.pgm"));
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let pgm = brushcam::sequence::pgm::decode(&bytes, &path).unwrap();
        assert_eq!((pgm.width, pgm.height), (320, 240));
        frames.push(pgm.data);
    }
    let refs: Vec<&[u8]> = frames.iter().map(|f| f.as_slice()).collect();
    let opts = FitOptions {
        focal_px: Some(figure(&figures, "fx")),
        principal: Some((figure(&figures, "cx"), figure(&figures, "cy"))),
        fit_k3: false,
        ..FitOptions::default()
    };
    let cal = calibrate(
        &refs,
        320,
        240,
        &Checkerboard::DEFAULT,
        &DetectOptions::default(),
        &opts,
    )
    .unwrap();
    let cv = LensModel {
        fx: figure(&figures, "fx"),
        fy: figure(&figures, "fy"),
        cx: figure(&figures, "cx"),
        cy: figure(&figures, "cy"),
        k1: figure(&figures, "k1"),
        k2: figure(&figures, "k2"),
        p1: figure(&figures, "p1"),
        p2: figure(&figures, "p2"),
        k3: figure(&figures, "k3"),
    };
    let field = max_field_difference(&cal.lens, &cv, 320, 240);
    let l = &cal.lens;
    println!(
        "brushcam: rms {:.4} k1 {:.5} k2 {:.5} p1 {:.6} p2 {:.6} px/mm {:.5}\nopencv:   rms {:.4} k1 {:.5} k2 {:.5} p1 {:.6} p2 {:.6} px/mm {:.5}\nfield difference {field:.4} px",
        cal.rms_px, l.k1, l.k2, l.p1, l.p2, cal.px_per_mm,
        figure(&figures, "rms_px"), cv.k1, cv.k2, cv.p1, cv.p2, figure(&figures, "px_per_mm")
    );
    assert_eq!(
        Some(cal.views.len() as i64),
        figures.get("views").and_then(|v| v.as_integer())
    );
    // Against the simulator's truth, each: how close either gets.
    let mut camera = brushcam::sim::CameraModel::webcam();
    let truth: LensModel = brushcam::sim::target::calibration_lens(&camera).into();
    camera.lens = None;
    let (ours, theirs) = (
        max_field_difference(&cal.lens, &truth, 320, 240),
        max_field_difference(&cv, &truth, 320, 240),
    );
    println!("against the truth: brushcam {ours:.4} px, opencv {theirs:.4} px");
    // Measured (OpenCV 4.6.0): the two corrections 0.083 px apart at most over the frame;
    // brushcam 0.132 px and OpenCV 0.163 px from the truth; px/mm 5.59989 and 5.60047 (0.010 %
    // apart); k1 -0.0928 and -0.0889, p1 0.000760 and 0.000856, p2 -0.000601 and -0.000632;
    // RMS 0.044 and 0.095 px (OpenCV fits a 6-dof pose per view, brushcam a shared scale and
    // an in-plane pose, and the two detectors differ).
    assert!(
        field < 0.25,
        "brushcam and OpenCV corrections {field} px apart"
    );
    assert!(ours < 0.3, "brushcam {ours} px from the truth");
    let ppmm_cv = figure(&figures, "px_per_mm");
    assert!(
        (cal.px_per_mm / ppmm_cv - 1.0).abs() < 5e-4,
        "px/mm {} vs {ppmm_cv}",
        cal.px_per_mm
    );
    assert!((l.k1 - cv.k1).abs() < 0.01, "k1 {} vs {}", l.k1, cv.k1);
    assert!((l.p1 - cv.p1).abs() < 2e-4, "p1 {} vs {}", l.p1, cv.p1);
    assert!((l.p2 - cv.p2).abs() < 2e-4, "p2 {} vs {}", l.p2, cv.p2);
    assert!(
        cal.rms_px < 1.5 * figure(&figures, "rms_px"),
        "rms {}",
        cal.rms_px
    );
}
