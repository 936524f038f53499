//! Lens and scale calibration (`calibration::lens`) against the simulator's known lens: frames
//! of the simulated checkerboard (`sim::target`) rendered through `sim::target::calibration_lens`
//! at the calibration poses, detected and fitted; the recovered coefficients, the correction
//! field, the reprojection RMS and px/mm against the simulator's truth.

use brushcam::calibration::lens::{
    calibrate, store, Checkerboard, DetectOptions, FitOptions, LensCalibration, LensFitError,
};
use brushcam::imaging::{DemosaicMethod, FramePipeline, LensModel};
use brushcam::sim::target::{
    calibration_lens, calibration_poses, checkerboard_surface, TargetLayout,
};
use brushcam::sim::{CameraModel, LightLevels, Renderer, SensorModel, SensorSettings};

fn layout(board: &Checkerboard) -> TargetLayout {
    TargetLayout {
        squares_x: board.squares_x,
        squares_y: board.squares_y,
        square_mm: board.square_mm,
    }
}

/// Gray frames of the default board through `camera`'s lens at `views` calibration poses.
fn render_views(camera: &CameraModel, views: usize, seed: u64) -> Vec<Vec<u8>> {
    let board = Checkerboard::DEFAULT;
    let target = checkerboard_surface(&layout(&board), camera.px_per_mm, 1.0).unwrap();
    let mut renderer = Renderer::new(
        target.surface.clone(),
        camera.clone(),
        SensorModel::default(),
        seed,
    );
    let mut pipeline = FramePipeline::new(DemosaicMethod::Bilinear, None);
    calibration_poses(&target, views)
        .into_iter()
        .map(|pose| {
            let frame = renderer.render(
                pose,
                None,
                &SensorSettings::default(),
                &LightLevels::default(),
            );
            pipeline.process_gray(&frame).unwrap().gray.to_vec()
        })
        .collect()
}

fn fit(camera: &CameraModel, frames: &[Vec<u8>], opts: &FitOptions) -> LensCalibration {
    let refs: Vec<&[u8]> = frames.iter().map(|f| f.as_slice()).collect();
    calibrate(
        &refs,
        camera.width,
        camera.height,
        &Checkerboard::DEFAULT,
        &DetectOptions::default(),
        opts,
    )
    .unwrap()
}

fn report(name: &str, cal: &LensCalibration, truth: &LensModel) {
    let l = &cal.lens;
    println!(
        "{name}: rms {:.4} px (uncorrected {:.3}), max {:.3}, px/mm {:.5}, field diff {:.4} px, k1 {:.5} k2 {:.5} p1 {:.6} p2 {:.6} k3 {:.5} (truth k1 {} k2 {} p1 {} p2 {}), se {:?}",
        cal.rms_px, cal.rms_uncorrected_px, cal.max_px, cal.px_per_mm, cal.max_difference(truth),
        l.k1, l.k2, l.p1, l.p2, l.k3, truth.k1, truth.k2, truth.p1, truth.p2, cal.std_err
    );
}

#[test]
fn webcam_recovers_the_simulated_lens() {
    let mut camera = CameraModel::webcam();
    let sim_lens = calibration_lens(&camera);
    camera.lens = Some(sim_lens);
    let truth: LensModel = sim_lens.into();
    let frames = render_views(&camera, 9, 7);
    // Held at the truth's focal length and centre, the coefficients themselves compare.
    let opts = FitOptions {
        focal_px: Some(truth.fx),
        principal: Some((truth.cx, truth.cy)),
        // The webcam's 22 px squares leave k3 undetermined (0.14 +- 0.08 when fitted, with
        // 0.6 px of field error at the corners); the simulated lens has none.
        fit_k3: false,
        ..FitOptions::default()
    };
    let cal = fit(&camera, &frames, &opts);
    report("webcam", &cal, &truth);
    assert_eq!(cal.views.len(), 9, "rejected: {:?}", cal.rejected);
    // Measured (k3 held): rms 0.044 px (0.39 without the correction), px/mm 5.59989, field
    // difference 0.132 px, k1 -0.0928 (truth -0.09), p1 0.000760 (0.0008), p2 -0.000601.
    assert!(cal.rms_px < 0.08, "rms {}", cal.rms_px);
    assert!(
        cal.rms_uncorrected_px > 4.0 * cal.rms_px,
        "{}",
        cal.rms_uncorrected_px
    );
    assert!((cal.px_per_mm - camera.px_per_mm).abs() < 0.002 * camera.px_per_mm);
    assert!(
        cal.max_difference(&truth) < 0.3,
        "{}",
        cal.max_difference(&truth)
    );
    assert!((cal.lens.k1 - truth.k1).abs() < 0.01, "k1 {}", cal.lens.k1);
    assert!((cal.lens.p1 - truth.p1).abs() < 1e-4, "p1 {}", cal.lens.p1);
    assert!((cal.lens.p2 - truth.p2).abs() < 1e-4, "p2 {}", cal.lens.p2);
}

#[test]
fn fo323c_recovers_the_simulated_lens_and_scale() {
    let mut camera = CameraModel::fo323c();
    let sim_lens = calibration_lens(&camera);
    camera.lens = Some(sim_lens);
    let truth: LensModel = sim_lens.into();
    let frames = render_views(&camera, 9, 11);
    let cal = fit(&camera, &frames, &FitOptions::default());
    report("fo323c", &cal, &truth);
    assert_eq!(cal.views.len(), 9, "rejected: {:?}", cal.rejected);
    // The defaults (f = width, centre) are the simulated lens' own, so the coefficients
    // compare directly. k3 comes out -0.026 +- 0.054, not determined, so it is held at 0.
    // Measured: rms 0.103 px (1.26 without the correction; the Bayer demosaic's noise), px/mm
    // 18.0013, field difference 0.327 px (at the frame's corners, beyond the last corner seen),
    // k1 -0.0917 (truth -0.09), k2 0.0372 (0.03), p1 0.000809 (0.0008), p2 -0.000636 (-0.0006).
    assert_eq!(cal.lens.k3, 0.0);
    assert!(cal.rms_px < 0.15, "rms {}", cal.rms_px);
    assert!(
        cal.rms_uncorrected_px > 8.0 * cal.rms_px,
        "{}",
        cal.rms_uncorrected_px
    );
    assert!((cal.px_per_mm - camera.px_per_mm).abs() < 0.001 * camera.px_per_mm);
    assert!(
        cal.max_difference(&truth) < 0.45,
        "{}",
        cal.max_difference(&truth)
    );
    assert!((cal.lens.k1 - truth.k1).abs() < 0.008, "k1 {}", cal.lens.k1);
    assert!((cal.lens.k2 - truth.k2).abs() < 0.03, "k2 {}", cal.lens.k2);
    assert!((cal.lens.p1 - truth.p1).abs() < 1e-4, "p1 {}", cal.lens.p1);
    assert!((cal.lens.p2 - truth.p2).abs() < 1e-4, "p2 {}", cal.lens.p2);
    // k3 kept free: k1 -0.0927, k2 0.0469, k3 -0.026, rms 0.103 px, field difference 0.060 px.
    let free = fit(
        &camera,
        &frames,
        &FitOptions {
            k3_only_if_significant: false,
            ..FitOptions::default()
        },
    );
    report("fo323c k3 free", &free, &truth);
    assert!(free.lens.k3 != 0.0);
    assert!(
        free.rms_px <= cal.rms_px + 1e-9,
        "{} {}",
        free.rms_px,
        cal.rms_px
    );
    // Field difference at the frame's corners, beyond the last corner seen: 0.060 px on the
    // simulator's old noise draw, 0.247 px since its noise became a counter-based hash (issue 16,
    // session 5); with k3's standard error of 0.055 the corners' extrapolation is a draw, so it
    // is bounded as the default fit's is.
    assert!(
        free.max_difference(&truth) < 0.45,
        "{}",
        free.max_difference(&truth)
    );
}

#[test]
fn blank_frames_are_rejected_by_name() {
    let camera = CameraModel::webcam();
    let blank = vec![vec![200u8; 320 * 240]; 5];
    let refs: Vec<&[u8]> = blank.iter().map(|f| f.as_slice()).collect();
    let err = calibrate(
        &refs,
        320,
        240,
        &Checkerboard::DEFAULT,
        &DetectOptions::default(),
        &FitOptions::default(),
    )
    .unwrap_err();
    match err {
        LensFitError::TooFewViews {
            usable, rejected, ..
        } => {
            assert_eq!(usable, 0);
            assert_eq!(rejected.len(), 5);
            assert!(rejected[0].contains("not found"), "{}", rejected[0]);
        }
        other => panic!("{other}"),
    }
    let _ = camera;
}

#[test]
fn profile_text_round_trip_keeps_other_tables() {
    let mut camera = CameraModel::webcam();
    camera.lens = Some(calibration_lens(&camera));
    let frames = render_views(&camera, 5, 3);
    let cal = fit(&camera, &frames, &FitOptions::default());
    let before = "[flat_field]\nwidth = 320\nheight = 240\n\n[camera]\nmodel = \"webcam\"\n";
    let text = store::apply_to_profile_text(before, &cal, "2026-01-01T00:00:00Z", "test").unwrap();
    let tables: toml::Table = text.parse().unwrap();
    let (lens, scale) = store::from_tables(&tables, "test").unwrap();
    assert_eq!(lens, Some(cal.lens));
    assert_eq!(scale, Some(cal.px_per_mm));
    assert_eq!(tables["camera"]["model"].as_str(), Some("webcam"));
    assert_eq!(tables["flat_field"]["width"].as_integer(), Some(320));
    // Again: the tables are replaced, not duplicated.
    let again = store::apply_to_profile_text(&text, &cal, "2026-01-02T00:00:00Z", "test").unwrap();
    let t2: toml::Table = again.parse().unwrap();
    assert_eq!(store::from_tables(&t2, "t").unwrap().0, Some(cal.lens));
}
