//! Whole-engine tests on simulated sequences whose truth is known: the thesis' experiments (raster
//! sweep, loop closing, stationary drift, operational limits) measured as pose error.

mod common;

use brushcam::mosaic::EngineConfig;
use brushcam::sim::path;
use common::*;

fn thesis() -> EngineConfig {
    EngineConfig::default()
}

#[test]
fn raster_sweep_over_printed_page() {
    let Some(surface) = photograph(4.0) else {
        return;
    };
    let poses = centred(path::raster(&path::Raster::default()), &surface);
    let (m, _, _) = measure(thesis(), scan(surface, poses, 11));
    eprintln!("raster sweep: {m}");
    assert_eq!(m.lost, 0, "{m}");
    assert!(m.position_rmse < 6.0, "{m}");
}

#[test]
fn closed_loop_over_photograph() {
    let Some(surface) = photograph(4.0) else {
        return;
    };
    let poses = centred(path::closed_loop(&path::ClosedLoop::default()), &surface);
    let (m, _, _) = measure(thesis(), scan(surface, poses, 12));
    eprintln!("closed loop: {m}");
    assert_eq!(m.lost, 0, "{m}");
    assert!(m.final_error < 4.0, "{m}");
}

#[test]
fn stationary_drift() {
    let Some(surface) = photograph(4.0) else {
        return;
    };
    let (cx, cy) = surface.world_centre();
    let poses = path::stationary(300, (cx, cy));
    let (m, _, _) = measure(thesis(), scan(surface, poses, 13));
    eprintln!("stationary: {m}");
    assert_eq!(m.lost, 0);
    assert!(m.drift < 0.2, "{m}");
}

#[test]
fn speed_ramp_with_prediction() {
    let Some(surface) = photograph(4.0) else {
        return;
    };
    let poses = centred(path::speed_ramp(&path::SpeedRamp::default()), &surface);
    let (m, _, _) = measure(thesis(), scan(surface, poses, 14));
    eprintln!("speed ramp to 60 px/frame: {m}");
    assert_eq!(m.lost, 0, "{m}");
}

#[test]
fn rotation_up_to_three_degrees_per_frame() {
    let Some(surface) = photograph(4.0) else {
        return;
    };
    let p = path::RotationRamp {
        max_rate_deg: 3.0,
        ..path::RotationRamp::default()
    };
    let poses = centred(path::rotation_ramp(&p), &surface);
    let (m, _, _) = measure(thesis(), scan(surface, poses, 15));
    eprintln!("rotation ramp to 3 deg/frame: {m}");
    assert_eq!(m.lost, 0, "{m}");
}
