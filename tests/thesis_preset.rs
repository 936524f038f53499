//! `--preset thesis` as published (issue 15 point 6): the thesis established each tracker's
//! search window "around the previous known position of the point" (section 4.1) and predicted
//! no motion. Checked on the simulator's FO323C frames of a photograph: the preset's first
//! failure on a speed ramp comes exactly where the frame's step outgrows its search radius, while
//! the same configuration with a constant-velocity prediction rides the ramp well past it; and
//! the preset still tracks a slow raster sweep.

mod common;

use brushcam::mosaic::metrics::{compare, first_step_failure};
use brushcam::mosaic::EngineConfig;
use brushcam::sim::path;
use common::*;

#[test]
fn the_thesis_preset_searches_around_the_previous_position() {
    let surface = photograph(1.5);
    // 10 -> 40 px/frame, 1 px/frame more each frame, straight along x with no wobble: a window
    // centred on the previous position loses the points once a step outgrows its radius; one
    // centred on the predicted position only has to hold the 1 px/frame the speed changes by.
    let ramp = path::SpeedRamp {
        frames: 31,
        start_speed: 10.0,
        end_speed: 40.0,
        wobble_px: 0.0,
        ..path::SpeedRamp::default()
    };
    let poses = centred(path::speed_ramp(&ramp), &surface);
    let s = scan(surface, poses, 21);
    let truth = s.truth().to_vec();
    let frames = s.render_all().0;

    let preset = EngineConfig::preset("thesis").unwrap();
    let radius = preset.tracker.search_radius as f64;
    assert!(!preset.tracker.predict_motion);
    let (track, _) = run_engine(preset.clone(), frames.iter().cloned());
    let failure = first_step_failure(&track, &truth, 1.0);
    eprintln!("thesis preset, speed ramp 10 -> 40 px/frame: first failure {failure:?}");
    let (k, speed) = failure.expect("the preset cannot follow 40 px/frame with a 24 px window");
    // Every step up to the radius is followed, and the first one past it is not (measured: the
    // 25 px step from frame 15 to 16 fails; up to it RMSE 0.043 px, max 0.069 px).
    assert!(
        speed > radius,
        "failed at {speed} px/frame, radius {radius}: {failure:?}"
    );
    assert!(
        speed <= radius + 1.0,
        "failed at {speed} px/frame, radius {radius}: {failure:?}"
    );
    let tracked = compare(&track[..k], &truth[..k], 1024, 768);
    eprintln!("thesis preset, up to the failure: {tracked}");
    assert_eq!(tracked.lost, 0, "{tracked}");

    // The same engine with the prediction switched on follows the whole ramp.
    let mut predicting = preset;
    predicting.tracker.predict_motion = true;
    let (track, _) = run_engine(predicting, frames.into_iter());
    let failure = first_step_failure(&track, &truth, 1.0);
    eprintln!("thesis preset with prediction: first failure {failure:?}");
    assert_eq!(failure, None);
}

#[test]
fn the_thesis_preset_tracks_a_slow_scan() {
    let surface = photograph(1.5);
    // The raster sweep of issue 2 (6-12 px/frame, +-2 degrees), shortened.
    let raster = path::Raster {
        frames: 160,
        ..path::Raster::default()
    };
    let poses = centred(path::raster(&raster), &surface);
    let s = scan(surface, poses, 22);
    let truth = s.truth().to_vec();
    let frames = s.render_all().0;
    let (track, _) = run_engine(EngineConfig::preset("thesis").unwrap(), frames.into_iter());
    let m = compare(&track, &truth, 1024, 768);
    eprintln!("thesis preset, slow raster sweep: {m}");
    assert_eq!(m.lost, 0, "{m}");
    assert_eq!(first_step_failure(&track, &truth, 1.0), None, "{m}");
    // Measured: RMSE 2.26 px, max 4.48 px (frame-to-frame drift over 160 frames).
    assert!(m.position_rmse < 5.0, "{m}");
}
