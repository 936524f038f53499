//! The focus view against the simulator's known focus and tilt (thesis sec. 5.4): the figure
//! peaks at true focus, does not move with the light level, and the tilt hint names the side
//! that is out of focus.

use std::sync::Arc;

use brushcam::geometry::Pose;
use brushcam::imaging::sharpness::{FocusReport, FocusTracker, TiltHint, TILT_THRESHOLD};
use brushcam::sim::Surface;
use brushcam::sim::{CameraModel, FocusField, LightLevels, Renderer, SensorModel, SensorSettings};

fn renderer(camera: CameraModel) -> Renderer {
    Renderer::new(
        Arc::new(Surface::builtin(5)),
        camera,
        SensorModel::default(),
        5,
    )
}

fn report(r: &mut Renderer, focus: FocusField, light: f64) -> FocusReport {
    r.set_focus_field(focus);
    r.set_frame_index(0);
    let frame = r.render(
        Pose::new(2000.0, 1500.0, 0.1),
        None,
        &SensorSettings::default(),
        &LightLevels::square(light),
    );
    FocusReport::of_frame(&frame).expect("a rendered frame measures")
}

fn defocus(d: f64) -> FocusField {
    FocusField {
        defocus_px: d,
        ..FocusField::SHARP
    }
}

#[test]
fn figure_peaks_at_true_focus_on_both_cameras() {
    for camera in [CameraModel::fo323c(), CameraModel::webcam()] {
        let name = camera.name.clone();
        let mut r = renderer(camera);
        let sweep: Vec<(f64, f64)> = [-6.0, -4.0, -2.0, -1.0, 0.0, 1.0, 2.0, 4.0, 6.0]
            .iter()
            .map(|&d| (d, report(&mut r, defocus(d), 0.5).mean()))
            .collect();
        eprintln!("{name}: {sweep:?}");
        let (best, peak) =
            sweep
                .iter()
                .copied()
                .fold((f64::NAN, f64::MIN), |a, b| if b.1 > a.1 { b } else { a });
        assert_eq!(
            best, 0.0,
            "{name}: the figure peaks at true focus: {sweep:?}"
        );
        // Falls off on both sides of focus, monotonically.
        for w in sweep.windows(2) {
            let ((d0, f0), (d1, f1)) = (w[0], w[1]);
            if d1 <= 0.0 {
                assert!(f1 > f0, "{name}: {d0} -> {d1}: {f0} -> {f1}");
            } else {
                assert!(f1 < f0, "{name}: {d0} -> {d1}: {f0} -> {f1}");
            }
        }
        // Two pixels of blur already cost half the figure (measured: FO323C 1.74 -> 0.93,
        // webcam 1.69 -> 0.90, both 0.53 of the peak).
        let at2 = sweep
            .iter()
            .find(|s| s.0 == 2.0)
            .map(|s| s.1)
            .unwrap_or(0.0);
        assert!(at2 < 0.6 * peak, "{name}: {at2} vs {peak}");
    }
}

#[test]
fn light_level_does_not_move_the_figure() {
    let mut r = renderer(CameraModel::fo323c());
    for d in [0.0, 2.0] {
        let half = report(&mut r, defocus(d), 0.5);
        let quarter = report(&mut r, defocus(d), 0.25);
        let rel = (half.mean() - quarter.mean()).abs() / half.mean();
        eprintln!("defocus {d}: {} vs {} ({rel})", half.mean(), quarter.mean());
        // Half the light: the contrast halves, the figure stays (measured: 0.06 % in focus,
        // 0.56 % at 2 px of blur; only the relative noise grows).
        assert!(rel < 0.02, "defocus {d}: {rel}");
        assert!(quarter.figures[4].contrast < 0.65 * half.figures[4].contrast);
    }
}

/// The hint after the operator's sweep through focus with this tilt, ending at `end`.
fn hint_after_sweep(r: &mut Renderer, tilt_x: f64, tilt_y: f64, end: f64) -> TiltHint {
    let mut tracker = FocusTracker::new();
    for d in [
        -6.0, -4.0, -3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0, 4.0, 6.0, end,
    ] {
        let focus = FocusField {
            defocus_px: d,
            tilt_x_px: tilt_x,
            tilt_y_px: tilt_y,
        };
        tracker.update(report(r, focus, 0.5));
    }
    tracker.tilt().expect("frames were measured")
}

#[test]
fn tilt_hint_points_to_the_soft_side() {
    let mut r = renderer(CameraModel::fo323c());
    // Level: the corners agree in focus and out of it.
    for end in [0.0, 3.0] {
        let level = hint_after_sweep(&mut r, 0.0, 0.0, end);
        eprintln!("level, ending at {end}: {level:?}");
        assert!(!level.tilted(), "{level:?}");
    }
    // The right edge 6 px out of focus, the left edge sharp.
    let t = hint_after_sweep(&mut r, 3.0, 0.0, 3.0);
    eprintln!("right soft: {t:?} {}", t.text());
    assert!(t.horizontal < -TILT_THRESHOLD, "{t:?}");
    assert!(t.vertical.abs() < TILT_THRESHOLD, "{t:?}");
    assert!(
        t.text().contains("right side softer than left"),
        "{}",
        t.text()
    );
    // The top edge soft: defocus 3 at the centre, 6 at the top, 0 at the bottom.
    let t = hint_after_sweep(&mut r, 0.0, -3.0, 3.0);
    eprintln!("top soft: {t:?} {}", t.text());
    assert!(
        t.vertical > TILT_THRESHOLD && t.horizontal.abs() < TILT_THRESHOLD,
        "{t:?}"
    );
    assert!(t.text().contains("top softer than bottom"), "{}", t.text());
    // Focused in the middle of a tilted head: both sides equally soft, no side to name.
    let t = hint_after_sweep(&mut r, 3.0, 0.0, 0.0);
    eprintln!("tilted, centre in focus: {t:?}");
}

#[test]
fn each_area_peaks_where_its_own_part_of_the_tilted_surface_is_in_focus() {
    // A head tilted about the vertical axis: the left column is in focus at a defocus setting
    // of the tilt times its distance from the centre, the right column at minus that.
    let mut r = renderer(CameraModel::fo323c());
    let tilt = 3.0;
    let settings: Vec<f64> = (-8..=8).map(|i| 0.5 * i as f64).collect();
    let reports: Vec<FocusReport> = settings
        .iter()
        .map(|&d| {
            report(
                &mut r,
                FocusField {
                    defocus_px: d,
                    tilt_x_px: tilt,
                    tilt_y_px: 0.0,
                },
                0.5,
            )
        })
        .collect();
    let peak = |area: usize| {
        let i = (0..settings.len())
            .max_by(|&a, &b| reports[a].figure(area).total_cmp(&reports[b].figure(area)))
            .unwrap_or(0);
        settings[i]
    };
    for area in 0..9 {
        // The area's centre in frame pixels, and where the signed radius is zero there.
        let (x, _, w, _) = reports[0].frame_area(area);
        let xn = (x as f64 + 0.5 * w as f64 - 511.5) / 512.0;
        let expected = -tilt * xn;
        let got = peak(area);
        eprintln!("area {area}: peak at {got}, expected {expected:.2}");
        // The sweep's step is 0.5: the peak is the setting nearest the expected one (left
        // column expected +2.44, found 2.5; right -2.44, found -2.5; middle 0).
        assert!(
            (got - expected).abs() <= 0.25 + 1e-9,
            "area {area}: {got} vs {expected}"
        );
    }
}
