//! Whole-engine tests on simulated 1024x768 Bayer sequences over a real photograph, whose truth is
//! known: the thesis' experiments (raster sweep, loop closing, stationary drift, operational
//! limits), each run with the thesis' method (`EngineConfig::thesis()`, issue 2's baseline) and
//! with the default keyframe method (issue 8's targets) on the same frames.
//!
//! The photograph is placed as if printed at 300 dpi (scale 1.5): tests/fixtures/grace_hopper.jpg.

mod common;

use brushcam::mosaic::metrics::{compare, first_step_failure};
use brushcam::mosaic::EngineConfig;
use brushcam::sim::path;
use common::*;

fn surface() -> std::sync::Arc<brushcam::sim::Surface> {
    photograph(1.5)
}

/// The scan with the flat field a calibration finds (the simulator's true illumination), as on a
/// calibrated instrument (issue 6 recovers it within 0.2 %).
fn calibrated(
    mut s: brushcam::sim::Scan,
) -> (brushcam::sim::Scan, Option<brushcam::imaging::FlatField>) {
    let lights = brushcam::sim::LightLevels::square(0.6);
    let flat = true_flat_field(s.renderer_mut(), &lights);
    (s, Some(flat))
}

#[test]
fn raster_sweep() {
    let surface = surface();
    let poses = centred(path::raster(&path::Raster::default()), &surface);
    let s = scan(surface, poses, 11);
    let (s, flat) = calibrated(s);
    let truth = s.truth().to_vec();
    let frames = s.render_all().0;
    let (thesis, _) = run_engine_with(EngineConfig::thesis(), flat.clone(), frames.iter().cloned());
    let t = compare(&thesis, &truth, 1024, 768);
    eprintln!("raster sweep, thesis: {t}");
    assert_eq!(t.lost, 0, "{t}");
    // Measured: 9.07 px (max 12.6 px): the thesis' frame-to-frame method drifts over the 756
    // frames, so the bound is already near it (an engine ten times worse fails).
    assert!(t.position_rmse < 10.0, "{t}");
    let (kf, _) = run_engine_with(EngineConfig::default(), flat.clone(), frames.into_iter());
    let k = compare(&kf, &truth, 1024, 768);
    eprintln!("raster sweep, keyframe: {k}");
    assert_eq!(k.lost, 0, "{k}");
    // Measured: 0.067 px (max 0.106 px).
    assert!(k.position_rmse <= 0.15, "{k}");
    assert!(
        k.position_rmse * 20.0 < t.position_rmse,
        "keyframe {k} vs thesis {t}"
    );
}

#[test]
fn closed_loop() {
    let surface = surface();
    let poses = centred(path::closed_loop(&path::ClosedLoop::default()), &surface);
    let s = scan(surface, poses, 12);
    let (s, flat) = calibrated(s);
    let truth = s.truth().to_vec();
    let frames = s.render_all().0;
    let (thesis, _) = run_engine_with(EngineConfig::thesis(), flat.clone(), frames.iter().cloned());
    let t = compare(&thesis, &truth, 1024, 768);
    eprintln!("closed loop, thesis: {t}");
    assert_eq!(t.lost, 0, "{t}");
    // Measured 4.91 px with the simulator's hashed noise (issue 16; the thesis method's drift
    // depends on the noise drawn: under 4.5 px with the ChaCha8 stream it replaced).
    assert!(t.final_error < 5.5, "{t}");
    // Without loop closure: the keyframes' drift alone.
    let mut open = EngineConfig::default();
    open.keyframes.loop_every = 0;
    let (kf_open, _) = run_engine_with(open, flat.clone(), frames.iter().cloned());
    let o = compare(&kf_open, &truth, 1024, 768);
    eprintln!("closed loop, keyframe without loop closure: {o}");
    assert!(o.final_error <= 0.2, "{o}");
    let (kf, engine) = run_engine_with(EngineConfig::default(), flat.clone(), frames.into_iter());
    let k = compare(&kf, &truth, 1024, 768);
    eprintln!("closed loop, keyframe with loop closure: {k}");
    assert_eq!(k.lost, 0);
    assert!(k.final_error <= 0.05, "{k}");
    assert!(
        k.final_error * 10.0 <= o.final_error,
        "closed {k} vs open {o}"
    );
    assert!(engine.is_some());
}

#[test]
fn stationary_drift() {
    let surface = surface();
    let (cx, cy) = surface.world_centre();
    let s = scan(surface, path::stationary(300, (cx, cy)), 13);
    let (s, flat) = calibrated(s);
    let truth = s.truth().to_vec();
    let frames = s.render_all().0;
    let (thesis, _) = run_engine_with(EngineConfig::thesis(), flat.clone(), frames.iter().cloned());
    let t = compare(&thesis, &truth, 1024, 768);
    eprintln!("stationary, thesis: {t}");
    assert!(t.drift < 0.6, "{t}");
    // Without the still hold: the keyframe never changes, what remains is each frame's
    // registration noise against it.
    let mut unheld = EngineConfig::default();
    unheld.keyframes.still_threshold = 0.0;
    let (raw, _) = run_engine_with(unheld, flat.clone(), frames.iter().cloned());
    let r = compare(&raw, &truth, 1024, 768);
    eprintln!("stationary, keyframe without still hold: {r}");
    assert_eq!(r.lost, 0);
    assert!(r.final_error < 0.005 && r.drift < 0.01, "{r}");
    // With it (the default): that noise stays below the hold threshold, so the pose holds.
    let (kf, _) = run_engine_with(EngineConfig::default(), flat.clone(), frames.into_iter());
    let k = compare(&kf, &truth, 1024, 768);
    eprintln!("stationary, keyframe: {k}");
    assert_eq!(k.lost, 0);
    assert!(k.drift <= 0.0005, "issue 8 target: drift <= 0.0005 px: {k}");
}

/// A creep slower than the still hold's threshold per frame is still followed: holding
/// accumulates nothing, because every frame is registered against the keyframe.
#[test]
fn slow_creep_is_followed_through_the_still_hold() {
    let surface = surface();
    let (cx, cy) = surface.world_centre();
    // 0.003 px and 2e-6 rad a frame: 0.7 px and 0.02 degrees over the run.
    let poses: Vec<_> = (0..200)
        .map(|k| {
            let k = k as f64;
            brushcam::geometry::Pose::new(cx + 0.003 * k, cy - 0.002 * k, 2e-6 * k)
        })
        .collect();
    let s = scan(surface, poses, 17);
    let (s, flat) = calibrated(s);
    let truth = s.truth().to_vec();
    let frames = s.render_all().0;
    let config = EngineConfig::default();
    let threshold = config.keyframes.still_threshold;
    let mut unheld = config.clone();
    unheld.keyframes.still_threshold = 0.0;
    let (raw, _) = run_engine_with(unheld, flat.clone(), frames.iter().cloned());
    let r = compare(&raw, &truth, 1024, 768);
    eprintln!("slow creep 0.0036 px/frame, keyframe without still hold: {r}");
    let (kf, _) = run_engine_with(config, flat, frames.into_iter());
    let k = compare(&kf, &truth, 1024, 768);
    eprintln!("slow creep 0.0036 px/frame, keyframe: {k}");
    assert_eq!(k.lost, 0);
    // The hold adds at most its threshold (a frame-corner distance) to the registration error.
    assert!(
        k.corner_max <= r.corner_max + threshold + 1e-9,
        "{k} vs {r}"
    );
    assert!(
        k.final_error <= r.final_error + threshold + 1e-9,
        "{k} vs {r}"
    );
    // And the creep is followed, not frozen: the estimate moved as far as the truth did.
    assert!(k.drift > 0.6, "{k}");
}

#[test]
fn speed_ramp() {
    let surface = surface();
    let p = path::SpeedRamp {
        end_speed: 200.0,
        ..path::SpeedRamp::default()
    };
    let poses = centred(path::speed_ramp(&p), &surface);
    let s = scan(surface, poses, 14);
    let (s, flat) = calibrated(s);
    let truth = s.truth().to_vec();
    let frames = s.render_all().0;
    let (thesis, _) = run_engine_with(EngineConfig::thesis(), flat.clone(), frames.iter().cloned());
    let tf = first_step_failure(&thesis, &truth, 1.0);
    eprintln!("speed ramp 2 -> 200 px/frame, thesis: first failure {tf:?}");
    // The thesis searched around the previous position (no prediction): it follows every step
    // up to its search radius and fails at the first one past it.
    let radius = EngineConfig::thesis().tracker.search_radius as f64;
    let within = truth
        .iter()
        .zip(truth.iter().skip(1))
        .take_while(|(a, b)| (b.x - a.x).hypot(b.y - a.y) < radius - 1.0)
        .count();
    assert!(
        tf.is_some_and(|(k, v)| k > within && v < radius + 2.0),
        "thesis preset fails below {radius} - 1 px/frame or follows beyond it: {tf:?}"
    );
    let (kf, _) = run_engine_with(EngineConfig::default(), flat.clone(), frames.into_iter());
    let kf_fail = first_step_failure(&kf, &truth, 1.0);
    eprintln!("speed ramp 2 -> 200 px/frame, keyframe: first failure {kf_fail:?}");
    assert!(kf_fail.is_none_or(|(_, v)| v >= 150.0), "{kf_fail:?}");
}

#[test]
fn rotation_ramp() {
    let surface = surface();
    let p = path::RotationRamp {
        max_rate_deg: 5.0,
        ..path::RotationRamp::default()
    };
    let poses = centred(path::rotation_ramp(&p), &surface);
    let s = scan(surface, poses, 15);
    let (s, flat) = calibrated(s);
    let truth = s.truth().to_vec();
    let frames = s.render_all().0;
    // The thesis' method up to 3 deg/frame: no lost frame.
    let upto3 = truth
        .iter()
        .zip(truth.iter().skip(1))
        .take_while(|(a, b)| (b.theta - a.theta).abs().to_degrees() < 3.0)
        .count();
    let (thesis, _) = run_engine_with(
        EngineConfig::thesis(),
        flat.clone(),
        frames.iter().take(upto3).cloned(),
    );
    let t = compare(&thesis, &truth[..upto3], 1024, 768);
    eprintln!("rotation ramp to 3 deg/frame, thesis: {t}");
    assert_eq!(t.lost, 0, "{t}");
    let (kf, _) = run_engine_with(EngineConfig::default(), flat.clone(), frames.into_iter());
    let k = compare(&kf, &truth, 1024, 768);
    eprintln!("rotation ramp to 5 deg/frame, keyframe: {k}");
    assert_eq!(k.lost, 0, "{k}");
    assert!(k.corner_max < 2.0, "{k}");
}
