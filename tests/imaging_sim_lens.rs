//! The lens correction (`imaging::undistort`) against the simulator's own implementation of the
//! OpenCV radial-tangential model (`sim::LensDistortion`), which renders the frames the engine is
//! tested on. It lives here rather than in `imaging`'s unit tests so that `imaging` imports nothing
//! from `sim`, not even in tests (issue 12 point 5).

use brushcam::imaging::undistort::FRACTION_BITS;
use brushcam::imaging::{LensModel, UndistortMap};
use brushcam::sim::LensDistortion;

/// A plain barrel lens.
fn barrel() -> LensModel {
    LensModel {
        fx: 300.0,
        fy: 300.0,
        cx: 159.5,
        cy: 119.5,
        k1: -0.06,
        k2: 0.0,
        p1: 0.0,
        p2: 0.0,
        k3: 0.0,
    }
}

/// Radial and tangential terms, off-centre principal point, unequal focal lengths (the
/// simulator has no `k3`, so it stays 0).
fn general() -> LensModel {
    LensModel {
        fx: 310.0,
        fy: 305.0,
        cx: 161.2,
        cy: 118.7,
        k1: -0.08,
        k2: 0.015,
        p1: 0.0012,
        p2: -0.0008,
        k3: 0.0,
    }
}

#[test]
fn round_trip_through_the_simulators_lens() {
    // The simulator renders through its own implementation of the model: distorting with it
    // and undistorting with this one must give the ideal pixel back, and the LUT must sample
    // where the simulator's lens put each ideal pixel.
    let one = (1u32 << FRACTION_BITS) as f64;
    for lens in [barrel(), general()] {
        let sim = LensDistortion::from(lens);
        let map = UndistortMap::new(&lens, 320, 240).unwrap();
        let (mut round, mut lut) = (0f64, 0f64);
        for v in 0..240 {
            for u in 0..320 {
                let (du, dv) = sim.distort_pixel(u as f64, v as f64);
                let (iu, iv) = lens.undistort_pixel(du, dv).expect("converges");
                round = round.max((iu - u as f64).hypot(iv - v as f64));
                let (su, sv) = map.source(u, v);
                lut = lut.max((su - du).abs()).max((sv - dv).abs());
                // And the other way round: the simulator's inverse of this model's forward map.
                let (fu, fv) = lens.distort_pixel(u as f64, v as f64);
                let (ju, jv) = sim.undistort_pixel(fu, fv);
                round = round.max((ju - u as f64).hypot(jv - v as f64));
            }
        }
        assert!(round < 1e-8, "round trip {round} px");
        // Half a fixed-point step: the LUT rounds each source position to the nearest step.
        assert!(lut <= 0.5 / one + 1e-9, "LUT {lut} px");
    }
}
