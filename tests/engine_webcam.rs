//! Issue 8's webcam row: a 320x240 YUV420P webcam with barrel distortion (k1 = -0.06) on a
//! figure-eight over a real photograph. The engine must reach a position RMSE of 0.5 px with the
//! lens corrected in the image pipeline, and does worse on the same frames without the correction.
//!
//! The photograph (tests/fixtures/grace_hopper.jpg, 512x600) is placed at 2 camera pixels per
//! image pixel, as if printed at about 18x21 cm, so that the whole default figure-eight (600 x 400
//! px plus the view) stays on the print.

mod common;

use std::sync::Arc;

use brushcam::geometry::Pose;
use brushcam::imaging::{DemosaicMethod, FlatField, Frame, FramePipeline, LensModel, UndistortMap};
use brushcam::mosaic::metrics::{compare, TrackMetrics};
use brushcam::mosaic::{Engine, EngineConfig, TrackStatus};
use brushcam::sim::{
    path, CameraModel, LightLevels, Renderer, Scan, SensorModel, SensorSettings, Surface,
};
use rand::{Rng, SeedableRng};

const W: u32 = 320;
const H: u32 = 240;

/// The flat field `brushcam mosaic` builds from a recording's white/ frames: white paper at
/// different positions, through the same camera.
fn white_flat_field(camera: &CameraModel, lights: &LightLevels) -> FlatField {
    let white = Arc::new(Surface::white_paper(71));
    let (ww, wh) = white.world_size();
    let mut r = Renderer::new(white, camera.clone(), SensorModel::default(), 72);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(73);
    let frames: Vec<Frame> = (0..16)
        .map(|_| {
            let pose = Pose::new(rng.gen_range(0.0..ww), rng.gen_range(0.0..wh), 0.0);
            r.render(pose, None, &SensorSettings::default(), lights)
        })
        .collect();
    let options = brushcam::calibration::FlatFieldOptions {
        max_same_position_correlation: None,
        ..Default::default()
    };
    brushcam::calibration::flat_field_from_white_frames(&frames, &options)
        .expect("flat field from white frames")
        .0
}

fn run(
    config: &EngineConfig,
    flat: Option<FlatField>,
    lens: Option<&LensModel>,
    frames: &[Frame],
) -> Vec<(Pose, TrackStatus)> {
    let map = lens.map(|l| UndistortMap::new(l, W, H).expect("lens map"));
    let mut pipeline = FramePipeline::new(DemosaicMethod::Bilinear, flat).with_undistort(map);
    let mut engine = Engine::new(config.clone(), W, H).expect("engine");
    frames
        .iter()
        .map(|f| {
            let p = pipeline.process(f).expect("frame converts");
            let r = engine
                .process(p.gray, p.rgb, 1)
                .expect("engine accepts frame");
            (r.pose, r.status)
        })
        .collect()
}

struct Webcam {
    frames: Vec<Frame>,
    truth: Vec<Pose>,
    flat: FlatField,
    lens: LensModel,
}

fn render_figure_eight() -> Webcam {
    let surface = common::photograph(2.0);
    let camera = CameraModel::webcam_barrel();
    let lens: LensModel = camera.lens.expect("webcam_barrel has a lens").into();
    let lights = LightLevels::square(0.6);
    let flat = white_flat_field(&camera, &lights);
    let poses = path::figure_eight(&path::FigureEight {
        centre: surface.world_centre(),
        ..path::FigureEight::default()
    });
    let renderer = Renderer::new(surface, camera, SensorModel::default(), 21);
    let scan = Scan::new(renderer, poses, SensorSettings::default(), lights);
    let (frames, truth) = scan.render_all();
    Webcam {
        frames,
        truth,
        flat,
        lens,
    }
}

fn metrics(track: &[(Pose, TrackStatus)], truth: &[Pose]) -> TrackMetrics {
    compare(track, truth, W, H)
}

#[test]
fn figure_eight_reaches_half_a_pixel_with_lens_correction() {
    let w = render_figure_eight();
    let config = EngineConfig::default();
    let corrected = metrics(
        &run(&config, Some(w.flat.clone()), Some(&w.lens), &w.frames),
        &w.truth,
    );
    eprintln!("webcam figure-eight, lens corrected: {corrected}");
    let raw = metrics(
        &run(&config, Some(w.flat.clone()), None, &w.frames),
        &w.truth,
    );
    eprintln!("webcam figure-eight, no lens correction: {raw}");
    assert_eq!(corrected.lost, 0, "{corrected}");
    assert!(corrected.position_rmse <= 0.5, "{corrected}");
    assert!(
        raw.position_rmse > 1.5 * corrected.position_rmse,
        "without the lens correction {raw}, with {corrected}"
    );
}

/// Mean absolute gray difference of two frames inside a margin (the corrected frame's edge
/// repeats, and motion blur is off, so the interior is what can match).
fn interior_mad(a: &[u8], b: &[u8], margin: usize) -> f64 {
    let (w, h) = (W as usize, H as usize);
    let mut sum = 0u64;
    let mut n = 0u64;
    for y in margin..h - margin {
        for x in margin..w - margin {
            sum += (a[y * w + x] as i32 - b[y * w + x] as i32).unsigned_abs() as u64;
            n += 1;
        }
    }
    sum as f64 / n as f64
}

#[test]
fn corrected_frame_matches_an_ideal_lens() {
    // The whole convention chain (principal point, direction of the map, pose centre): a frame
    // through the barrel lens, corrected, must look like the same view through an ideal lens, as
    // closely as two renders of the ideal lens with different noise do.
    let surface = common::photograph(2.0);
    let (cx, cy) = surface.world_centre();
    let pose = Pose::new(cx + 37.3, cy - 21.6, 0.05);
    let settings = SensorSettings::default();
    let lights = LightLevels::square(0.6);
    let render = |camera: CameraModel, seed: u64| {
        let mut r = Renderer::new(surface.clone(), camera, SensorModel::default(), seed);
        r.render(pose, None, &settings, &lights)
    };
    let barrel = CameraModel::webcam_barrel();
    let lens: LensModel = barrel.lens.expect("lens").into();
    let distorted = render(barrel, 1);
    let ideal = render(CameraModel::webcam(), 2);
    let ideal_again = render(CameraModel::webcam(), 3);
    let gray = |f: &Frame, map: Option<UndistortMap>| {
        let mut p = FramePipeline::new(DemosaicMethod::Bilinear, None).with_undistort(map);
        p.process_gray(f).expect("converts").gray.to_vec()
    };
    let map = UndistortMap::new(&lens, W, H).expect("map");
    assert_eq!(map.outside(), 0);
    let corrected = gray(&distorted, Some(map));
    let (ideal, ideal_again, raw) = (
        gray(&ideal, None),
        gray(&ideal_again, None),
        gray(&distorted, None),
    );
    let noise = interior_mad(&ideal, &ideal_again, 8);
    let fixed = interior_mad(&corrected, &ideal, 8);
    let bent = interior_mad(&raw, &ideal, 8);
    eprintln!("mean |difference| to the ideal lens: corrected {fixed:.3}, uncorrected {bent:.3}, noise floor {noise:.3} gray levels");
    assert!(fixed < 1.25 * noise, "corrected {fixed} vs noise {noise}");
    assert!(
        bent > 1.5 * fixed,
        "uncorrected {bent} vs corrected {fixed}"
    );
}

fn brushcam(args: &[&std::ffi::OsStr]) -> (bool, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_brushcam"))
        .args(args)
        .output()
        .expect("brushcam runs");
    (
        out.status.success(),
        format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ),
    )
}

fn position_rmse(report: &str) -> f64 {
    let tail = report
        .split("position RMSE ")
        .nth(1)
        .unwrap_or_else(|| panic!("no accuracy in: {report}"));
    tail.split(' ').next().unwrap().parse().expect("a number")
}

#[test]
fn mosaic_cli_corrects_the_recorded_lens_unless_told_not_to() {
    // The builtin surface: what `brushcam simulate` scans by default.
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("seq");
    let os = |s: &str| std::ffi::OsString::from(s);
    let (ok, out) = brushcam(&[
        &os("simulate"),
        &os("--path"),
        &os("figure8"),
        &os("--camera"),
        &os("webcam_barrel"),
        &os("--frames"),
        &os("120"),
        &os("--output"),
        seq.as_os_str(),
    ]);
    assert!(ok, "{out}");
    let info = std::fs::read_to_string(seq.join("sequence.toml")).unwrap();
    assert!(
        info.contains("model = \"opencv_radial\"") && info.contains("k1 = -0.06"),
        "{info}"
    );
    let poses = tmp.path().join("poses.csv");
    let png = tmp.path().join("mosaic.png");
    let mosaic = |extra: &[&std::ffi::OsStr]| {
        let mut args: Vec<&std::ffi::OsStr> = vec![
            std::ffi::OsStr::new("mosaic"),
            std::ffi::OsStr::new("--force"),
            // Uncorrected, the bent frames lose track now and then: compared by RMSE here.
            std::ffi::OsStr::new("--max-lost"),
            std::ffi::OsStr::new("120"),
            std::ffi::OsStr::new("--input"),
            seq.as_os_str(),
            std::ffi::OsStr::new("--poses"),
            poses.as_os_str(),
            std::ffi::OsStr::new("--output"),
            png.as_os_str(),
        ];
        args.extend_from_slice(extra);
        brushcam(&args)
    };
    let (ok, with) = mosaic(&[]);
    assert!(ok, "{with}");
    assert!(
        with.contains("lens correction from")
            && with.contains("sequence.toml")
            && with.contains("k1 -0.06"),
        "{with}"
    );
    let (ok, without) = mosaic(&[std::ffi::OsStr::new("--no-lens")]);
    assert!(ok, "{without}");
    assert!(
        without.contains("lens correction off (--no-lens)"),
        "{without}"
    );
    let (a, b) = (position_rmse(&with), position_rmse(&without));
    eprintln!("builtin surface, 120 frames: RMSE {a} px with the lens corrected, {b} px without");
    assert!(a < b, "with {a} px, without {b} px");

    // A calibration profile's [lens] (the profile is named on the command line, so it wins).
    let n = 320 * 240;
    let flat = brushcam::imaging::FlatField::from_gains(320, 240, 3, &vec![1.0; 3 * n], None)
        .expect("unit gains");
    let mut profile =
        brushcam::imaging::FlatFieldProfile::new(brushcam::imaging::PixelFormat::Yuv420p, flat)
            .expect("profile");
    let lens = LensModel {
        fx: 300.0,
        fy: 300.0,
        cx: 159.5,
        cy: 119.5,
        k1: -0.05,
        k2: 0.0,
        p1: 0.0,
        p2: 0.0,
        k3: 0.0,
    };
    *profile.metadata_table("lens").expect("a table") = lens.to_toml_table();
    let profile_path = profile.save(tmp.path().join("profile")).expect("saves");
    let (ok, out) = mosaic(&[
        std::ffi::OsStr::new("--flat-field"),
        profile_path.as_os_str(),
    ]);
    assert!(ok, "{out}");
    assert!(
        out.contains("has a different [lens]")
            && out.contains(&format!("lens correction from {}", profile_path.display()))
            && out.contains("k1 -0.05"),
        "{out}"
    );
    // A lens model brushcam cannot apply is refused, naming the file.
    let mut table = lens.to_toml_table();
    table.insert("model".into(), toml::Value::String("fisheye".into()));
    *profile.metadata_table("lens").expect("a table") = table;
    let bad = profile.save(tmp.path().join("bad")).expect("saves");
    let (ok, out) = mosaic(&[std::ffi::OsStr::new("--flat-field"), bad.as_os_str()]);
    assert!(
        !ok && out.contains("fisheye") && out.contains("bad"),
        "{out}"
    );
}
