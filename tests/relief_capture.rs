//! The relief capture on the simulated scanner (issue 17): stop and go with the still detector,
//! the white-target calibration of the lights, photometric stereo against the sheet's truth, and
//! a strobed run with its lights in step with the frames. Figures: `cargo test --test
//! relief_capture -- --nocapture`.

use brushcam::device::camera::Camera;
use brushcam::device::light::{LightController, Segment};
use brushcam::geometry::Pose;
use brushcam::scanner::relief::{
    calibrate_lights, capture_at_rest, capture_strobed, solve_set, strobed_mosaics, CaptureOptions,
    MockReliefRig, SetLight,
};
use brushcam::sim::relief::{segment_sources, ReliefRenderer};

const SHEET: (u32, u32) = (1400, 1100);

fn angle_deg(a: [f32; 3], b: [f32; 3]) -> f64 {
    ((a[0] * b[0] + a[1] * b[1] + a[2] * b[2]).clamp(-1.0, 1.0) as f64)
        .acos()
        .to_degrees()
}

#[test]
fn stop_and_go_set_after_rest_recovers_the_sheet() {
    let mut rig = MockReliefRig::new(SHEET.0, SHEET.1, 21).unwrap();
    let mut cam = rig.control.camera();
    cam.start().unwrap();
    let opts = CaptureOptions::default();
    // The white target under the head: flat fields and light positions.
    rig.show(true);
    let nominal = segment_sources(1024, 768);
    let fitted = calibrate_lights(&mut cam, &mut rig.light, &opts, 4, None).unwrap();
    let cal = calibrate_lights(&mut cam, &mut rig.light, &opts, 4, Some(nominal)).unwrap();
    let mut fit_err = 0.0f64;
    for c in &fitted {
        let t = nominal[c.segment.index()];
        // Direction error at the frame centre.
        let centre = [511.5, 383.5];
        let d = |s: [f64; 3]| {
            let v = [s[0] - centre[0], s[1] - centre[1], s[2]];
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            [(v[0] / n) as f32, (v[1] / n) as f32, (v[2] / n) as f32]
        };
        fit_err = fit_err.max(angle_deg(d(c.source), d(t)));
    }
    // The sheet, reached by a move that ends at rest at the centre.
    rig.show(false);
    let (cx, cy) = rig.sheet.world_centre();
    rig.control.set_path(Box::new(move |k| {
        // The calibration took frames 0..40 (two runs of 4 lights x (1 settling + 4 frames));
        // the sheet's frames move until frame 52, then rest.
        let t = (52.0 - k as f64).max(0.0);
        Pose::new(cx - 6.0 * t, cy - 2.0 * t, 0.0)
    }));
    let set = capture_at_rest(&mut cam, &mut rig.light, &opts).unwrap();
    let maps = solve_set(&set, &cal).unwrap();
    let r = ReliefRenderer::new(
        rig.sheet.clone(),
        brushcam::sim::CameraModel::fo323c(),
        brushcam::sim::SensorModel::default(),
        0,
    );
    let truth = r.truth(Pose::new(cx, cy, 0.0));
    let (w, h) = (set.width, set.height);
    let mut errs = Vec::new();
    for y in 8..h - 8 {
        for x in 8..w - 8 {
            let i = y * w + x;
            errs.push(angle_deg(maps.normals[i], truth.normals[i]));
        }
    }
    errs.sort_by(|a, b| a.total_cmp(b));
    let mean = errs.iter().sum::<f64>() / errs.len() as f64;
    let n = truth.heights.len() as f64;
    let (mz, mt) = (
        maps.heights.iter().map(|&v| v as f64).sum::<f64>() / n,
        truth.heights.iter().map(|&v| v as f64).sum::<f64>() / n,
    );
    let h_rmse = (maps
        .heights
        .iter()
        .zip(&truth.heights)
        .map(|(&a, &b)| ((a as f64 - mz) - (b as f64 - mt)).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    let a_err = maps
        .albedo
        .iter()
        .zip(&truth.albedo)
        .map(|(&a, &t)| ((a - t) / t).abs() as f64)
        .sum::<f64>()
        / n;
    println!(
        "relief_capture: FO323C Bayer set: normals mean {mean:.2} deg, median {:.2}, p95 {:.2}; \
         height rmse {h_rmse:.3} px ({:.4} mm); albedo error {a_err:.4}; frames {} (set {}), \
         {:.2} s at 30 fr/s ({:.2} s for the set); fitted light direction error {fit_err:.2} deg",
        errs[errs.len() / 2],
        errs[errs.len() * 95 / 100],
        h_rmse / 18.0,
        set.frames_used,
        set.frames_in_set,
        set.frames_used as f64 / 30.0,
        set.frames_in_set as f64 / 30.0
    );
    // Measured: mean 1.60 deg, p95 3.44 deg, height 0.123 px, albedo 0.0109.
    assert!(
        mean < 2.2 && errs[errs.len() * 95 / 100] < 4.5,
        "normals {mean}"
    );
    assert!(h_rmse < 0.25 && a_err < 0.02, "{h_rmse} {a_err}");
    // 4 lights x (1 settling + 1 frame) + the closing all-on frame and its settling: 10; the
    // wait for rest (the move ends at frame 52) comes on top: 26 in all measured.
    assert_eq!(set.frames_in_set, 10);
    assert!(
        set.frames_used > set.frames_in_set + 12,
        "the wait for rest is counted"
    );
    // Measured: 2.09 deg with each light fitted as its line of LEDs (a point-source fit, which
    // ignores the line's extent, was 6.95 deg off); the LEDs' unequal brightness remains.
    assert!(fit_err < 3.0, "fitted light direction error {fit_err}");
}

#[test]
fn strobed_frames_are_lit_in_step_and_registered_across_the_lighting_change() {
    let mut rig = MockReliefRig::new(SHEET.0, SHEET.1, 22).unwrap();
    let mut cam = rig.control.camera();
    cam.start().unwrap();
    let (cx, cy) = rig.sheet.world_centre();
    // 3 px a frame to the east, 1 px south.
    rig.control.set_path(Box::new(move |k| {
        Pose::new(cx - 60.0 + 3.0 * k as f64, cy - 20.0 + k as f64, 0.0)
    }));
    let opts = CaptureOptions::default();
    let frames = capture_strobed(&mut cam, &mut rig.light, &opts, 16).unwrap();
    // In step: the north-lit frame is brighter in its top half, the south-lit one in its bottom.
    let halves = |img: &[f32]| {
        let n = img.len() / 2;
        (
            img[..n].iter().sum::<f32>() / n as f32,
            img[n..].iter().sum::<f32>() / n as f32,
        )
    };
    for (l, img) in &frames {
        let (top, bottom) = halves(img);
        match l {
            SetLight::Segment(Segment::North) => {
                assert!(top > 1.2 * bottom, "north {top} {bottom}")
            }
            SetLight::Segment(Segment::South) => {
                assert!(bottom > 1.2 * top, "south {top} {bottom}")
            }
            _ => {}
        }
    }
    let m = strobed_mosaics(&frames, 1024, 768).unwrap();
    // Frame k's origin should be at 3k, k from frame 0's.
    let mut worst = 0.0f64;
    for &(i, (ox, oy)) in &m.offsets {
        let e = ((ox - 3.0 * i as f64).powi(2) + (oy - i as f64).powi(2)).sqrt();
        worst = worst.max(e);
    }
    println!(
        "relief_capture: strobed run of 16 frames, {} lights, canvas {}x{}, worst frame placement {worst:.3} px",
        m.lights.len(),
        m.width,
        m.height
    );
    // Measured: 0.115 px (the all-on frames are dim and noisy; the placement of directional
    // frames assumes constant speed).
    assert!(worst < 0.3, "placement {worst}");
    // Status flag bit 1 (02): strobe armed.
    assert_eq!(
        rig.light.status().unwrap().flags & 0x02,
        0,
        "strobe disarmed"
    );
}
