//! The guided calibration on the simulated FO323C and LED controller (issue 6), checked against
//! the simulator's truth: the step-2 level is the last linear one, the gain keeps the 99.9th
//! percentile under 250 with nothing saturated, the white balance is neutral within 1 %, the
//! exposure respects Eq. 22, the flat field matches the true illumination per Bayer site within
//! 0.2 % RMS, and the profile saves, loads, refuses to be overwritten and applies.

use std::path::Path;
use std::sync::Arc;

use brushcam::calibration::workflow::{max_exposure_s, Phase};
use brushcam::calibration::{CalibrationProfile, DirectCamera, Step, Workflow, WorkflowOptions};
use brushcam::device::camera::mock::controller_lights;
use brushcam::device::camera::{CameraProfile, Feature, MockCamera, MockControl, MockSpec};
use brushcam::device::light::{LightController, LightState, MockLightController, Segment};
use brushcam::geometry::Pose;
use brushcam::imaging::{BayerPattern, PixelFormat};
use brushcam::sim::sensor::SensorSettings;
use brushcam::sim::{CameraModel, LightLevels, Renderer, SensorModel, Surface};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const SEED: u64 = 7;
const SPEED_MM_S: f64 = 100.0;
const PX_PER_MM: f64 = 18.0;

struct Rig {
    control: MockControl,
    camera: DirectCamera<MockCamera>,
    light: MockLightController,
    state: LightState,
    paper: Arc<Surface>,
}

fn rig() -> Rig {
    let light = MockLightController::default();
    let state = light.light_state();
    let paper = Arc::new(Surface::white_paper(SEED));
    let control = MockControl::simulated(
        MockSpec::fo323c(),
        paper.clone(),
        SensorModel::default(),
        SEED,
        controller_lights(state.clone()),
    );
    control.set_pose(Pose::new(1024.0, 1024.0, 0.0));
    let quirks = CameraProfile::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/cameras/foculus-fo323c.toml"),
    )
    .expect("FO323C quirk profile");
    Rig {
        camera: DirectCamera::new(control.camera(), quirks),
        control,
        light,
        state,
        paper,
    }
}

fn levels_of(state: &LightState) -> LightLevels {
    LightLevels {
        north: state.intensity(Segment::North) as f64,
        east: state.intensity(Segment::East) as f64,
        south: state.intensity(Segment::South) as f64,
        west: state.intensity(Segment::West) as f64,
        ring: state.intensity(Segment::Ring) as f64,
    }
}

/// Truth of step 2: the 99.9th percentile of the noise-free electrons over the frame, as a
/// multiple of the sensor's true linear limit (the knee), at the square light's `level` (of 15)
/// and the settings in force, at the camera's pose.
fn p999_over_knee(r: &Rig, settings: &SensorSettings, pose: Pose, level: u8) -> f64 {
    let sensor = SensorModel::default();
    let cam = CameraModel::fo323c();
    let mut renderer = Renderer::new(r.paper.clone(), cam.clone(), sensor.clone(), 1);
    let refl = renderer.sample_reflectance(pose, None, settings.exposure_s);
    let field = renderer
        .illumination_field(&LightLevels::square(level as f64 / 15.0))
        .clone();
    let (w, h) = (cam.width as usize, cam.height as usize);
    let mut e = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            let c = match BayerPattern::Rggb.channel_at(x as u32, y as u32) {
                brushcam::imaging::BayerChannel::Red => 0,
                brushcam::imaging::BayerChannel::Green => 1,
                brushcam::imaging::BayerChannel::Blue => 2,
            };
            let i = y * w + x;
            e.push(
                refl.planes[c][i] as f64
                    * field.planes[c][i] as f64
                    * sensor.channel_sensitivity[c]
                    * sensor.electrons_per_s
                    * settings.exposure_s,
            );
        }
    }
    e.sort_by(|a, b| a.total_cmp(b));
    e[(e.len() as f64 * 0.999) as usize] / sensor.linear_limit_e()
}

/// The kept level is linear (its 99.9th percentile below the knee, or inside the knee's soft
/// start where the response is still within 0.3 % of the line) and the next one is not.
fn assert_last_linear(r: &Rig, level: u8, what: &str) {
    let settings = r.control.sensor_state().settings();
    let pose = Pose::new(1024.0, 1024.0, 0.0);
    let at = p999_over_knee(r, &settings, pose, level);
    eprintln!("{what}: level {level}: p99.9 at {at:.3} x the linear limit");
    assert!(
        at <= 1.03,
        "{what}: level {level} is past the linear limit ({at})"
    );
    if level < 15 {
        let next = p999_over_knee(r, &settings, pose, level + 1);
        eprintln!(
            "{what}: level {}: p99.9 at {next:.3} x the linear limit",
            level + 1
        );
        assert!(
            next > 1.0,
            "{what}: level {} would still be linear, so {level} is not the last linear one",
            level + 1
        );
    }
}

#[test]
fn guided_calibration_on_the_simulated_fo323c_meets_every_number_of_issue_6() {
    let mut r = rig();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("fo323c");
    let options = WorkflowOptions {
        snapshots: 20,
        max_speed_mm_s: SPEED_MM_S,
        px_per_mm: PX_PER_MM,
        // The mock renders each frame when asked: nothing is in flight after a change.
        settle_frames: 0,
        output: Some(out.clone()),
        ..WorkflowOptions::default()
    };
    let mut wf = Workflow::new(options);
    let control = r.control.clone();
    let mut rng = ChaCha8Rng::seed_from_u64(SEED + 100);
    let mut mover = move |_i: usize| {
        control.set_pose(Pose::new(
            rng.gen_range(0.0..4096.0),
            rng.gen_range(0.0..4096.0),
            rng.gen_range(-3.1..3.1),
        ))
    };
    let mut reviewed = Vec::new();
    loop {
        match wf.phase().clone() {
            // The manual set-up has nothing the simulator can check.
            Phase::Manual(_) => wf.confirm(),
            Phase::Measuring => wf.poll(&mut r.camera, &mut r.light, &mut mover).unwrap(),
            Phase::Review => {
                let o = wf.current_outcome().unwrap().clone();
                eprintln!("== {}", o.step);
                for l in &o.lines {
                    eprintln!("   {l}");
                }
                match o.step {
                    Step::Reset => {
                        let text = o.lines.join("\n");
                        // The FO323C's quirks: gamma judged by read-back, dead controls left.
                        assert!(text.contains("gamma: 1.0"), "{text}");
                        assert!(text.contains("brightness: not settable"), "{text}");
                        assert_eq!(r.control.sensor_state().gamma, 1.0);
                        assert_eq!(r.control.sensor_state().gain_db, 0.0);
                        assert_eq!(r.control.true_value(Feature::WhiteBalanceVR), Some(512));
                    }
                    Step::Illumination => {
                        let level = wf.data().light_level.unwrap();
                        assert_eq!(r.state.levels()[Segment::North], level);
                        assert_eq!(r.state.levels()[Segment::Ring], 0);
                        assert_last_linear(&r, level, "step 2");
                    }
                    Step::Gain => {
                        let reading = wf.last_reading().unwrap();
                        assert!(reading.p999_max() <= 250 && !reading.any_saturated());
                        assert!(reading.p999_max() >= 235, "{}", reading.p999_max());
                    }
                    Step::Exposure => {
                        let bound = max_exposure_s(1.0, SPEED_MM_S * PX_PER_MM);
                        assert!((bound - 1.0 / 1800.0).abs() < 1e-15);
                        let b = wf.data().exposure.unwrap();
                        assert_eq!(b.bound_s, bound);
                        let t = r.control.sensor_state().exposure_s;
                        assert!(t <= bound, "exposure {t} over the bound {bound}");
                        assert!(t > 0.9 * bound, "exposure {t} needlessly short");
                        assert_eq!(b.exposure_s, Some(t));
                        assert!(b.allowed_speed_mm_s().unwrap() >= SPEED_MM_S);
                        // Compensated: light raised (again last linear or full) and gain up.
                        let level = wf.data().light_level.unwrap();
                        assert_last_linear(&r, level, "step 5");
                        let reading = wf.last_reading().unwrap();
                        assert!(reading.p999_max() <= 250 && reading.p999_max() >= 235);
                    }
                    _ => {}
                }
                reviewed.push(o.step);
                wf.accept();
            }
            Phase::Failed(m) => panic!("step {} failed: {m}", wf.step()),
            Phase::Done => break,
        }
    }
    assert_eq!(reviewed, Step::ALL.to_vec());
    let data = wf.data();
    // The camera's own red control is too weak for this sensor (as in the thesis): a coarse
    // software gain in 1/256 steps plus the camera's balance.
    assert!(data.wb_software[0] > 1.0, "{:?}", data.wb_software);
    assert_eq!((data.wb_software[0] * 256.0).fract(), 0.0);
    assert!(data.wb_camera[0].is_some() && data.wb_camera[1].is_some());

    // White balance neutral within 1 %: a fresh white frame, corrected by the applied map.
    let applied = wf.applied_flat_field().unwrap();
    r.control.set_pose(Pose::new(3000.0, 700.0, 1.0));
    let frame = r
        .camera
        .frame(std::time::Duration::from_secs(1))
        .unwrap()
        .unwrap();
    let mut corrected = vec![0u8; frame.data.len()];
    applied.apply_raw(&frame.data, &mut corrected).unwrap();
    let means = site_means(&corrected, 1024, 768);
    eprintln!(
        "corrected white: means R {:.2} G {:.2} B {:.2}",
        means[0], means[1], means[2]
    );
    for c in [0, 2] {
        assert!(
            (means[c] / means[1] - 1.0).abs() < 0.01,
            "channel {c}: {:?}",
            means
        );
    }
    let sat = corrected.iter().filter(|&&v| v == 255).count();
    assert!(
        sat < corrected.len() / 10_000,
        "{sat} corrected pixels at 255"
    );

    // The flat field matches the truth at the final light levels per Bayer site.
    let (ff, stats) = data.flat.as_ref().unwrap();
    assert_eq!(stats.used, 20, "{:?}", stats.rejected);
    let mut renderer = Renderer::new(
        r.paper.clone(),
        CameraModel::fo323c(),
        SensorModel::default(),
        1,
    );
    let truth = renderer
        .illumination_field(&levels_of(&r.state))
        .bayer_plane(BayerPattern::Rggb);
    for k in 0..4 {
        let rms = site_rms(ff, &truth, 1024, 768, k);
        eprintln!(
            "flat field site {k}: {:.3} % RMS against the truth",
            100.0 * rms
        );
        assert!(rms < 0.002, "site {k}: {rms}");
    }

    // The profile: saved, loaded back equal, never overwritten, applied to a fresh camera.
    let path = data.saved.clone().unwrap();
    assert!(path.starts_with(&out));
    let loaded = CalibrationProfile::load(&path).unwrap();
    assert_eq!(loaded.flat_field(), &applied);
    assert_eq!(loaded.camera.model, "FO323C");
    assert_eq!(
        loaded.camera.pixel_format,
        PixelFormat::Bayer8(BayerPattern::Rggb).name()
    );
    assert_eq!(loaded.exposure.unwrap().bound_s, 1.0 / 1800.0);
    assert_eq!(loaded.lights.searched_level, data.light_level);
    assert_eq!(loaded.white_balance.software, data.wb_software);
    assert_eq!(loaded.statistics.snapshots_used, 20);
    let shutter = loaded.settings.get("shutter").unwrap();
    assert_eq!(shutter.raw, r.control.true_value(Feature::Shutter));
    let again = loaded.save(&out).unwrap_err();
    assert!(again.to_string().contains("exists"), "{again}");
    let listed = CalibrationProfile::list(dir.path()).unwrap();
    assert_eq!(listed.len(), 1);
    assert_eq!(listed[0].path, path);

    let mut fresh = rig();
    let report = loaded.apply(&mut fresh.camera, &mut fresh.light);
    eprintln!("applied: {report:?}");
    assert!(report.refused.is_empty(), "{report:?}");
    assert!(report.applied.len() >= 4, "{report:?}");
    for f in [
        Feature::Shutter,
        Feature::Gain,
        Feature::WhiteBalanceVR,
        Feature::Gamma,
    ] {
        assert_eq!(
            fresh.control.true_value(f),
            r.control.true_value(f),
            "{f} after apply"
        );
    }
    assert_eq!(fresh.light.get().unwrap(), r.light.get().unwrap());
}

fn site_means(raw: &[u8], w: usize, h: usize) -> [f64; 3] {
    let mut sum = [0.0; 3];
    let mut n = [0usize; 3];
    for y in 0..h {
        for x in 0..w {
            let c = match (y & 1, x & 1) {
                (0, 0) => 0,
                (1, 1) => 2,
                _ => 1,
            };
            sum[c] += raw[y * w + x] as f64;
            n[c] += 1;
        }
    }
    [0, 1, 2].map(|c| sum[c] / n[c] as f64)
}

fn site_rms(ff: &brushcam::imaging::FlatField, truth: &[f32], w: usize, h: usize, k: usize) -> f64 {
    let (sx, sy) = (k & 1, k >> 1);
    let mut rec = Vec::new();
    let mut tru = Vec::new();
    for y in (sy..h).step_by(2) {
        for x in (sx..w).step_by(2) {
            rec.push(1.0 / ff.gain(y * w + x).unwrap());
            tru.push(truth[y * w + x] as f64);
        }
    }
    let mr = rec.iter().sum::<f64>() / rec.len() as f64;
    let mt = tru.iter().sum::<f64>() / tru.len() as f64;
    (rec.iter()
        .zip(&tru)
        .map(|(a, b)| ((a / mr) / (b / mt) - 1.0).powi(2))
        .sum::<f64>()
        / rec.len() as f64)
        .sqrt()
}

#[test]
fn redo_and_adjust_by_hand_change_the_step_result() {
    let mut r = rig();
    let mut wf = Workflow::new(WorkflowOptions {
        settle_frames: 0,
        ..WorkflowOptions::default()
    });
    let mut mover = |_: usize| {};
    // Through step 1 and into step 2's review.
    while wf.step() != Step::Illumination || *wf.phase() != Phase::Review {
        match wf.phase() {
            Phase::Manual(_) => wf.skip("test"),
            Phase::Measuring => wf.poll(&mut r.camera, &mut r.light, &mut mover).unwrap(),
            Phase::Review => wf.accept(),
            other => panic!("{other:?}"),
        }
    }
    let searched = wf.data().light_level.unwrap();
    wf.adjust(-2);
    while *wf.phase() == Phase::Measuring {
        wf.poll(&mut r.camera, &mut r.light, &mut mover).unwrap();
    }
    assert_eq!(wf.data().light_level, Some(searched - 2));
    assert_eq!(r.state.levels()[Segment::West], searched - 2);
    let o = wf.current_outcome().unwrap();
    assert!(o.manual && o.lines[0].contains("by hand"), "{o:?}");
    wf.redo();
    while *wf.phase() == Phase::Measuring {
        wf.poll(&mut r.camera, &mut r.light, &mut mover).unwrap();
    }
    // Searched again: back at the linear limit (within the one level noise can move it).
    let again = wf.data().light_level.unwrap();
    assert!(again.abs_diff(searched) <= 1, "{again} vs {searched}");
    assert!(!wf.current_outcome().unwrap().manual);
}

#[test]
fn the_exposure_bound_is_the_console_speed_guard_read_backwards() {
    use brushcam::calibration::workflow::{blur_delta_px, ExposureBound};
    use brushcam::console::speed;
    for format in [
        PixelFormat::Bayer8(BayerPattern::Rggb),
        PixelFormat::Gray8,
        PixelFormat::Rgb8,
        PixelFormat::Yuv420p,
    ] {
        assert_eq!(blur_delta_px(format), speed::blur_delta_px(format));
        let mut b = ExposureBound::new(80.0, 18.0, blur_delta_px(format));
        // Eq. 22 by hand: delta / (v px/mm).
        assert!((b.bound_s - blur_delta_px(format) / (80.0 * 18.0)).abs() < 1e-15);
        b.exposure_s = Some(b.bound_s);
        let guard = speed::max_speed_px_s(format, b.bound_s).unwrap() / 18.0;
        assert!((b.allowed_speed_mm_s().unwrap() - guard).abs() < 1e-9);
        assert!((guard - 80.0).abs() < 1e-9);
    }
}
