//! Step 8 of the guided calibration, directional light (issue 17), on the simulated FO323C and
//! LED controller: each light alone on the white target gives its flat field and position; the
//! fitted directions are checked against the simulator's LED centroids, the profile keeps them
//! (round trip; profiles without the table still load; what is read is bounded), the step is
//! skippable with the lights put back, and a relief taken with the stored calibration is
//! checked against one taken with white frames at capture time. Figures: `cargo test --test
//! calibration_directional -- --nocapture`.

use std::path::Path;
use std::sync::Arc;

use brushcam::calibration::workflow::Phase;
use brushcam::calibration::{CalibrationProfile, DirectCamera, Step, Workflow, WorkflowOptions};
use brushcam::device::camera::mock::controller_lights;
use brushcam::device::camera::{Camera, CameraProfile, MockCamera, MockControl, MockSpec};
use brushcam::device::light::{LightController, MockLightController, Segment};
use brushcam::geometry::Pose;
use brushcam::scanner::relief::{
    calibrate_lights, capture_at_rest, profile_capture, solve_set, CaptureOptions,
    LightCalibration, MockReliefRig, ReliefMaps,
};
use brushcam::sim::relief::{segment_sources, ReliefRenderer};
use brushcam::sim::{SensorModel, Surface};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const SEED: u64 = 31;

struct Rig {
    control: MockControl,
    camera: DirectCamera<MockCamera>,
    light: MockLightController,
}

fn rig() -> Rig {
    let light = MockLightController::default();
    let paper = Arc::new(Surface::white_paper(SEED));
    let control = MockControl::simulated(
        MockSpec::fo323c(),
        paper,
        SensorModel::default(),
        SEED,
        controller_lights(light.light_state()),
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
    }
}

fn options(out: &Path) -> WorkflowOptions {
    WorkflowOptions {
        snapshots: 8,
        // The mock renders each frame when asked: nothing is in flight after a change.
        settle_frames: 0,
        output: Some(out.to_path_buf()),
        ..WorkflowOptions::default()
    }
}

fn mover(control: MockControl) -> impl FnMut(usize) {
    let mut rng = ChaCha8Rng::seed_from_u64(SEED + 100);
    move |_i: usize| {
        control.set_pose(Pose::new(
            rng.gen_range(300.0..3800.0),
            rng.gen_range(300.0..3800.0),
            rng.gen_range(-3.1..3.1),
        ))
    }
}

fn unit(s: [f64; 3], at: [f64; 2]) -> [f64; 3] {
    let v = [s[0] - at[0], s[1] - at[1], s[2]];
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] / n, v[1] / n, v[2] / n]
}

fn angle_deg(a: [f64; 3], b: [f64; 3]) -> f64 {
    (a[0] * b[0] + a[1] * b[1] + a[2] * b[2])
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

/// Worst angle between the fitted and the true direction to each light, over the frame's centre
/// and its four corners.
fn direction_error(lights: &[LightCalibration]) -> f64 {
    let truth = segment_sources(1024, 768);
    let mut worst = 0.0f64;
    for l in lights {
        for at in [
            [511.5, 383.5],
            [0.0, 0.0],
            [1023.0, 0.0],
            [0.0, 767.0],
            [1023.0, 767.0],
        ] {
            let t = truth[l.segment.index()];
            worst = worst.max(angle_deg(unit(l.source, at), unit(t, at)));
        }
    }
    worst
}

/// Mean normal error (degrees) of `maps` against the sheet's truth at `pose`, 8 px in.
fn normal_error(rig: &MockReliefRig, maps: &ReliefMaps, pose: Pose) -> f64 {
    let r = ReliefRenderer::new(
        rig.sheet.clone(),
        brushcam::sim::CameraModel::fo323c(),
        SensorModel::default(),
        0,
    );
    let truth = r.truth(pose);
    let (w, h) = (maps.width, maps.height);
    let mut sum = 0.0;
    let mut n = 0usize;
    for y in 8..h - 8 {
        for x in 8..w - 8 {
            let i = y * w + x;
            let (a, b) = (maps.normals[i], truth.normals[i]);
            let a = [a[0] as f64, a[1] as f64, a[2] as f64];
            let b = [b[0] as f64, b[1] as f64, b[2] as f64];
            sum += angle_deg(a, b);
            n += 1;
        }
    }
    sum / n as f64
}

#[test]
fn the_directional_step_fits_the_lights_and_its_profile_makes_as_good_a_relief() {
    let mut r = rig();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("fo323c");
    let mut wf = Workflow::new(options(&out));
    let mut mv = mover(r.control.clone());
    let mut hints = Vec::new();
    let mut seen = Vec::new();
    loop {
        match wf.phase().clone() {
            Phase::Manual(_) => wf.confirm(),
            Phase::Measuring => {
                wf.poll(&mut r.camera, &mut r.light, &mut mv).unwrap();
                if wf.step() == Step::Directional {
                    hints.extend(wf.hint.clone());
                }
            }
            Phase::Review => {
                let o = wf.current_outcome().unwrap().clone();
                if o.step == Step::Directional {
                    for l in &o.lines {
                        eprintln!("   {l}");
                    }
                }
                seen.push(o.step);
                wf.accept();
            }
            Phase::Failed(m) => panic!("{}: {m}", wf.step()),
            Phase::Done => break,
        }
    }
    assert_eq!(seen, Step::ALL.to_vec());
    // Progress: a hint per frame naming the light and the frame.
    assert!(
        hints.iter().any(|h| h.contains("light 4 of 4 (west)")),
        "{hints:?}"
    );
    let data = wf.data();
    let lights: Vec<Segment> = data.directional.iter().map(|l| l.segment).collect();
    assert_eq!(lights, Segment::SQUARE.to_vec());
    // The step puts the lights back as the earlier steps left them (the profile records them).
    let searched = data.light_level.unwrap();
    let now = r.light.get().unwrap();
    for s in Segment::SQUARE {
        assert_eq!(now[s], searched, "{s:?}");
    }

    // The profile keeps the fields and positions.
    let path = data.saved.clone().unwrap();
    let profile = CalibrationProfile::load(&path).unwrap();
    assert_eq!(profile.directional.len(), 4);
    for (a, b) in profile.directional.iter().zip(&data.directional) {
        assert_eq!(
            (a.segment, a.level, a.source),
            (b.segment, b.level, b.source)
        );
        let max = b.flat.white.iter().fold(0.0f32, |m, &v| m.max(v));
        let worst = a
            .flat
            .white
            .iter()
            .zip(&b.flat.white)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        // 16-bit quantisation of the field: half a step of max / 65535.
        assert!(worst <= 0.51 * max / 65535.0 + 1e-6, "{worst} of {max}");
    }
    check_spoiled_profiles(&path);
    let stored = LightCalibration::from_profile(&profile);
    let fit_err = direction_error(&stored);

    // The relief rig at rest over the sheet, its camera set as the profile recorded.
    let mut rr = MockReliefRig::new(1400, 1100, SEED).unwrap();
    let mut cam = rr.control.camera();
    cam.start().unwrap();
    let base = CaptureOptions::default();
    let (cal, opts) = profile_capture(&profile, &mut cam, &base)
        .unwrap()
        .expect("the profile has its directional step");
    assert_eq!(opts.level, searched);
    // White frames now, at the same settings, for the comparison.
    rr.show(true);
    let fitted_now = calibrate_lights(&mut cam, &mut rr.light, &opts, 4, None).unwrap();
    let nominal_now = calibrate_lights(
        &mut cam,
        &mut rr.light,
        &opts,
        4,
        Some(segment_sources(1024, 768)),
    )
    .unwrap();
    rr.show(false);
    let set = capture_at_rest(&mut cam, &mut rr.light, &opts).unwrap();
    let (cx, cy) = rr.sheet.world_centre();
    let pose = Pose::new(cx, cy, 0.0);
    let e_profile = normal_error(&rr, &solve_set(&set, &cal).unwrap(), pose);
    let e_now = normal_error(&rr, &solve_set(&set, &fitted_now).unwrap(), pose);
    let e_nominal = normal_error(&rr, &solve_set(&set, &nominal_now).unwrap(), pose);
    let fit_now = direction_error(&fitted_now);
    println!(
        "calibration_directional: fitted light directions, worst over centre and corners: \
         profile {fit_err:.2} deg, white frames at capture {fit_now:.2} deg; relief normals mean \
         error: profile {e_profile:.3} deg, white frames at capture (fitted) {e_now:.3} deg, \
         (drawn positions) {e_nominal:.3} deg; light level {searched}"
    );
    // Measured: 2.69 deg (2.84 from the capture-time frames); the LED-line model of the fit
    // (the point model was 6.95 deg off at the centre alone).
    assert!(fit_err < 3.5 && fit_now < 3.5, "{fit_err} {fit_now}");
    // Measured: profile 1.794 deg; capture-time white frames with fitted positions 1.770, with
    // the drawn positions (what `brushcam relief` uses without a profile) 1.800. The profile's
    // fields were taken on the calibration's white paper (its texture is common to every light,
    // so it leaves the normals alone).
    assert!(e_profile < 2.2, "{e_profile}");
    assert!(e_profile <= e_nominal + 0.02, "{e_profile} vs {e_nominal}");
    assert!(e_profile <= e_now + 0.05, "{e_profile} vs {e_now}");
}

/// What the `[directional]` table of the profile at `path` says is bounded: each spoiling of it
/// is refused with a message naming what is wrong.
fn check_spoiled_profiles(path: &Path) {
    let toml_path = if path.is_dir() {
        path.join("calibration.toml")
    } else {
        path.to_path_buf()
    };
    let text = std::fs::read_to_string(&toml_path).unwrap();
    let dir = toml_path.parent().unwrap();
    // A 16 x 16 field: another size than the camera's frame.
    {
        let f = std::fs::File::create(dir.join("small.png")).unwrap();
        let mut enc = png::Encoder::new(f, 16, 16);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Sixteen);
        let mut w = enc.write_header().unwrap();
        w.write_image_data(&[0u8; 16 * 16 * 2]).unwrap();
    }
    let spoil = |from: &str, to: &str| -> String {
        let bad = toml_path.with_file_name("bad.toml");
        assert!(text.contains(from), "{from}");
        std::fs::write(&bad, text.replacen(from, to, 1)).unwrap();
        CalibrationProfile::load(&bad).unwrap_err().to_string()
    };
    // An image of another size than the camera's frame: refused before its pixels are read.
    let e = spoil("flat = \"light-north.png\"", "flat = \"small.png\"");
    assert!(e.contains("16x16") && e.contains("1024x768"), "{e}");
    // A path, not a file name beside the profile.
    let e = spoil(
        "flat = \"light-north.png\"",
        "flat = \"../light-north.png\"",
    );
    assert!(e.contains("not a file name"), "{e}");
    let e = spoil("segment = \"east\"", "segment = \"north\"");
    assert!(e.contains("twice"), "{e}");
    let e = spoil("segment = \"east\"", "segment = \"up\"");
    assert!(e.contains("no such light"), "{e}");
    let e = spoil("flat_scale = ", "flat_scale = -");
    assert!(e.contains("flat_scale"), "{e}");
    let entry_start = text.find("[[directional.lights]]").unwrap();
    let entry_end = text[entry_start + 1..]
        .find("[[directional.lights]]")
        .map(|i| entry_start + 1 + i)
        .unwrap();
    let entry = &text[entry_start..entry_end];
    let six = format!("{text}\n{}", entry.repeat(2));
    let bad = toml_path.with_file_name("six.toml");
    std::fs::write(&bad, six).unwrap();
    let e = CalibrationProfile::load(&bad).unwrap_err().to_string();
    assert!(e.contains("6 lights"), "{e}");
}

#[test]
fn the_directional_step_is_skippable_and_puts_the_lights_back() {
    let mut r = rig();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("skipped");
    let mut wf = Workflow::new(options(&out));
    let mut mv = mover(r.control.clone());
    let mut before = None;
    let mut skipped = false;
    loop {
        match wf.phase().clone() {
            Phase::Manual(_) => wf.confirm(),
            Phase::Measuring => {
                if wf.step() == Step::Directional && before.is_none() {
                    before = Some(r.light.get().unwrap());
                }
                wf.poll(&mut r.camera, &mut r.light, &mut mv).unwrap();
                // Part way: the second light is on alone.
                if !skipped
                    && wf
                        .hint
                        .as_deref()
                        .is_some_and(|h| h.starts_with("light 2 of 4"))
                {
                    assert_ne!(Some(r.light.get().unwrap()), before);
                    wf.skip("no white target at hand");
                    skipped = true;
                }
            }
            Phase::Review => {
                if wf.step() == Step::Directional {
                    let o = wf.current_outcome().unwrap();
                    assert_eq!(o.lines, ["skipped: no white target at hand"]);
                    assert_eq!(Some(r.light.get().unwrap()), before);
                }
                wf.accept();
            }
            Phase::Failed(m) => panic!("{}: {m}", wf.step()),
            Phase::Done => break,
        }
    }
    assert!(skipped);
    assert!(wf.data().directional.is_empty());
    let profile = CalibrationProfile::load(wf.data().saved.as_ref().unwrap()).unwrap();
    assert!(profile.directional.is_empty());
    let mut cam = MockReliefRig::new(1200, 900, 1).unwrap().control.camera();
    assert!(
        profile_capture(&profile, &mut cam, &CaptureOptions::default())
            .unwrap()
            .is_none()
    );
}
