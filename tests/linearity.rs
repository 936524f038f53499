//! The response-linearity test (issue 15 point 3) on the simulator's white target: the shutter
//! doubled from 50 us until saturation on the simulated FO323C, whose sensor is linear up to its
//! knee (85 % of a 4000-electron well: 136 DN at 0 dB), bends softly to the full well (160 DN)
//! and clips at 255. The fit, the onset and the saturation land where the model puts them.

use std::sync::Arc;

use brushcam::calibration::linearity::{analyse, shutter_sweep, SweepOptions, DEFAULT_TOLERANCE};
use brushcam::calibration::DirectCamera;
use brushcam::device::camera::mock::fixed_lights;
use brushcam::device::camera::{CameraProfile, MockControl, MockSpec};
use brushcam::sim::{LightLevels, SensorModel, Surface};

#[test]
fn the_simulated_response_is_linear_then_bends_and_saturates() {
    let control = MockControl::simulated(
        MockSpec::fo323c(),
        Arc::new(Surface::white_paper(5)),
        SensorModel::default(),
        5,
        fixed_lights(LightLevels::all(0.5)),
    );
    let mut cam = DirectCamera::new(control.camera(), CameraProfile::neutral());
    let mut seen = 0;
    let samples = shutter_sweep(&mut cam, &SweepOptions::default(), &mut |_| seen += 1).unwrap();
    assert_eq!(seen, samples.len());
    for s in &samples {
        eprintln!("{:.6} {:?}", s.x, s.means);
    }
    let report = analyse(&samples, DEFAULT_TOLERANCE).unwrap();
    for l in report.lines("s") {
        eprintln!("{l}");
    }
    let green = report.channels[1].unwrap();
    let red = report.channels[0].unwrap();
    let blue = report.channels[2].unwrap();
    eprintln!("{green:?}");
    // The slopes follow the channel sensitivities (0.47 : 1 : 0.78), moved by the light's tint
    // (measured: red 0.446, blue 0.742 of green; green 76 692 DN/s).
    assert!((red.slope / green.slope - 0.446).abs() < 0.02, "{red:?}");
    assert!((blue.slope / green.slope - 0.742).abs() < 0.02, "{blue:?}");
    assert!(
        (green.slope - 76_692.0).abs() < 0.03 * 76_692.0,
        "{green:?}"
    );
    // Each sample is on the line until the bend: 4 points fitted (50 to 400 us).
    assert!(
        green.fitted >= 3 && green.intercept.abs() < 1.0,
        "{green:?}"
    );
    // Non-linearity starts above the knee's 136 DN (measured: 159.7 DN at 3.2 ms, the doubling
    // after 123 DN) and the plateau is the 160 DN full well.
    let onset = green.onset.expect("green bends");
    let at_onset = samples.iter().find(|s| s.x == onset).unwrap().means[1].unwrap();
    assert!(
        at_onset > 130.0 && at_onset < 160.0,
        "onset at {at_onset} DN"
    );
    assert!((green.plateau - 160.0).abs() < 5.0, "{green:?}");
    assert!(green.saturation.unwrap() >= onset);
    // The shutter is put back.
    assert_eq!(
        control.true_value(brushcam::device::camera::Feature::Shutter),
        Some(100)
    );
}
