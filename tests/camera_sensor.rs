//! The mock camera's sensor model, driven through its IIDC features: doubling the shutter doubles
//! the signal below saturation, the response bends near saturation while values are still far
//! below 255 (thesis sec. 5.6, Fig. 16), gain raises noise, white balance scales R and B, and gamma
//! maps the response as `255 (d/255)^(1/gamma)`. Frames are raw Bayer RGGB from the simulated
//! FO323C looking at a white target; statistics are taken per Bayer channel over the centre.

use std::sync::{Arc, OnceLock};
use std::time::Duration;

use brushcam::device::camera::mock::fixed_lights;
use brushcam::device::camera::{Camera, ErrorKind, Feature, MockCamera, MockControl, MockSpec};
use brushcam::imaging::frame::Frame;
use brushcam::sim::{LightLevels, SensorModel, Surface};

fn white() -> Arc<Surface> {
    static SURFACE: OnceLock<Arc<Surface>> = OnceLock::new();
    SURFACE
        .get_or_init(|| Arc::new(Surface::white_paper(7)))
        .clone()
}

fn camera(lights: LightLevels) -> (MockControl, MockCamera) {
    let control = MockControl::simulated(
        MockSpec::fo323c(),
        white(),
        SensorModel::default(),
        42,
        fixed_lights(lights),
    );
    let cam = control.camera();
    (control, cam)
}

/// Mean and standard deviation of one Bayer site (0 = R, 1 = G on R rows, 3 = B) over the
/// central quarter of the frame.
fn site_stats(frame: &Frame, site: usize) -> (f64, f64) {
    let (w, h) = (frame.width as usize, frame.height as usize);
    let (dx, dy) = (site & 1, site >> 1);
    let mut v = Vec::new();
    for y in (h * 3 / 8..h * 5 / 8).step_by(2) {
        for x in (w * 3 / 8..w * 5 / 8).step_by(2) {
            v.push(frame.data[(y + dy) * w + x + dx] as f64);
        }
    }
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    let var = v.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / v.len() as f64;
    (mean, var.sqrt())
}

fn grab(cam: &mut MockCamera) -> Frame {
    cam.start().unwrap();
    let f = cam.next_frame(Duration::from_secs(5)).unwrap();
    cam.stop().unwrap();
    f
}

fn green_at_shutter(cam: &mut MockCamera, raw: u32) -> f64 {
    cam.set_raw(Feature::Shutter, raw).unwrap();
    site_stats(&grab(cam), 1).0
}

#[test]
fn doubling_the_shutter_doubles_the_signal_below_saturation() {
    let (_c, mut cam) = camera(LightLevels::square(0.1));
    let a = green_at_shutter(&mut cam, 100);
    let b = green_at_shutter(&mut cam, 200);
    let c = green_at_shutter(&mut cam, 400);
    assert!(a > 10.0, "signal {a} too dark to measure");
    assert!((b / a - 2.0).abs() < 0.04, "{a} -> {b}");
    assert!((c / b - 2.0).abs() < 0.04, "{b} -> {c}");
}

#[test]
fn the_response_bends_near_saturation_far_below_255() {
    let (_c, mut cam) = camera(LightLevels::square(1.0));
    let sensor = SensorModel::default();
    // Full well at minimum gain in DN: the asymptote of the soft response.
    let full_well_dn = sensor.full_well_e * sensor.dn_per_e;
    let mut previous = green_at_shutter(&mut cam, 10);
    let mut ratios = Vec::new();
    let mut raw = 10;
    while raw * 2 <= 4095 {
        raw *= 2;
        let next = green_at_shutter(&mut cam, raw);
        ratios.push((raw, previous, next, next / previous));
        previous = next;
    }
    // Linear at first, then doubling the shutter gains less and less...
    assert!((ratios[0].3 - 2.0).abs() < 0.05, "{ratios:?}");
    let last = ratios.last().unwrap();
    assert!(last.3 < 1.3, "no bend: {ratios:?}");
    assert!(
        ratios.windows(2).all(|w| w[1].3 <= w[0].3 + 0.03),
        "{ratios:?}"
    );
    // ...while the values stay below the full well and far below 255 (Fig. 16).
    assert!(last.2 <= full_well_dn + 0.5 && last.2 < 200.0, "{ratios:?}");
    // The bend starts at the knee, before the full well: the first sub-doubling step ends
    // between the linear limit and the full well.
    let linear_limit_dn = sensor.linear_limit_e() * sensor.dn_per_e;
    let first_bent = ratios.iter().find(|r| r.3 < 1.9).unwrap();
    assert!(
        first_bent.2 > linear_limit_dn * 0.9 && first_bent.2 < full_well_dn,
        "{first_bent:?}"
    );
}

#[test]
fn gain_raises_noise() {
    let (_c, mut cam) = camera(LightLevels::square(0.1));
    cam.set_raw(Feature::Shutter, 100).unwrap();
    // Temporal noise: the difference of two frames of the same static view.
    let noise = |cam: &mut MockCamera| {
        cam.start().unwrap();
        let a = cam.next_frame(Duration::from_secs(5)).unwrap();
        let b = cam.next_frame(Duration::from_secs(5)).unwrap();
        cam.stop().unwrap();
        let diff: Vec<f64> = a
            .data
            .iter()
            .zip(&b.data)
            .map(|(&x, &y)| x as f64 - y as f64)
            .collect();
        let m = diff.iter().sum::<f64>() / diff.len() as f64;
        (diff.iter().map(|d| (d - m).powi(2)).sum::<f64>() / diff.len() as f64).sqrt()
    };
    let low = noise(&mut cam);
    // 12 dB = 4x amplification of signal and noise alike (raw 128 of 255 steps over 24 dB).
    cam.set_raw(Feature::Gain, 128).unwrap();
    let gain_db = cam.get_absolute(Feature::Gain).unwrap();
    let high = noise(&mut cam);
    let expected = 10f64.powf(gain_db / 20.0);
    assert!(high > 2.5 * low, "noise {low} -> {high} at {gain_db} dB");
    assert!(
        (high / low - expected).abs() / expected < 0.25,
        "{low} -> {high}, x{expected}"
    );
}

#[test]
fn white_balance_scales_red_and_blue_only() {
    let (_c, mut cam) = camera(LightLevels::square(0.1));
    cam.set_raw(Feature::Shutter, 200).unwrap();
    let before = grab(&mut cam);
    // The FO323C claims it has no white balance but takes the values (thesis 5.2.1).
    cam.set_raw(Feature::WhiteBalanceVR, 1023).unwrap(); // red x 1023/512
    cam.set_raw(Feature::WhiteBalanceUB, 256).unwrap(); // blue x0.5
    let after = grab(&mut cam);
    let ratio = |site| site_stats(&after, site).0 / site_stats(&before, site).0;
    let red = 1023.0 / 512.0;
    assert!((ratio(0) - red).abs() < 0.05, "red x{}", ratio(0));
    assert!((ratio(3) - 0.5).abs() < 0.03, "blue x{}", ratio(3));
    assert!((ratio(1) - 1.0).abs() < 0.02, "green x{}", ratio(1));
}

#[test]
fn gamma_maps_the_response() {
    let (control, mut cam) = camera(LightLevels::square(0.1));
    cam.set_raw(Feature::Shutter, 200).unwrap();
    let linear = site_stats(&grab(&mut cam), 1).0;
    // The FO323C reports failure but the gamma takes effect.
    let err = cam.set_raw(Feature::Gamma, 20).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Device);
    assert_eq!(control.true_value(Feature::Gamma), Some(20));
    let mapped = site_stats(&grab(&mut cam), 1).0;
    let expected = 255.0 * (linear / 255.0).powf(1.0 / 2.0);
    assert!(
        mapped > linear * 1.5,
        "gamma 2 brightens mid-tones: {linear} -> {mapped}"
    );
    assert!(
        (mapped - expected).abs() / expected < 0.03,
        "{mapped} vs {expected}"
    );
}

#[test]
fn segments_light_their_own_edges() {
    // Only the west segment on: the left of the frame is brighter than the right.
    let (_c, mut cam) = camera(LightLevels {
        west: 1.0,
        ..LightLevels::OFF
    });
    cam.set_raw(Feature::Shutter, 1000).unwrap();
    let f = grab(&mut cam);
    let (w, h) = (f.width as usize, f.height as usize);
    let mean_cols = |x0: usize, x1: usize| {
        let mut s = 0.0;
        let mut n = 0.0;
        for y in (h / 4..3 * h / 4).step_by(2) {
            for x in (x0..x1).step_by(2) {
                s += f.data[y * w + x + 1] as f64;
                n += 1.0;
            }
        }
        s / n
    };
    let left = mean_cols(0, w / 4);
    let right = mean_cols(3 * w / 4, w);
    assert!(left > 1.3 * right, "west lit: left {left}, right {right}");
}
