//! The console's relief capture (key `d`, issue 17) on the simulated FO323C over the relief
//! sheet, headless: with no light calibration it asks for the white target and takes it (`w`),
//! then every rest of the scanner is a set: each segment alone, the operator's lights put back,
//! the bell rung, mosaicking resumed, the maps solved and saved as `relief-N/` and shown; a
//! move then a rest is the next set, in a folder of its own; `m` takes a set while moving with
//! the strobe stepping with the exposures. The recovered normals are measured against the
//! simulator's truth, which a frame lit by the wrong light would spoil.

#[path = "support/console.rs"]
mod console_support;
use console_support::Sim;

use brushcam::console::app::App;
use brushcam::console::devices::{MockModel, MockSheet};
use brushcam::device::light::{LightController, SegmentLevels};
use brushcam::geometry::Pose;
use brushcam::scanner::rig::RELIEF_SHEET;
use brushcam::sim::relief::{ReliefRenderer, ReliefSurface};
use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};

fn until_shown(app: &mut App, want: &str) -> String {
    console_support::until_shown(app, want, 6000)
        .unwrap_or_else(|last| panic!("`{want}` never shown:\n{last}"))
}

fn key(app: &mut App, c: KeyCode) {
    app.handle_key(KeyEvent::new(c, KeyModifiers::NONE));
    app.settle();
}

fn angle_deg(a: [f32; 3], b: [f32; 3]) -> f64 {
    let d = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]).clamp(-1.0, 1.0) as f64;
    d.acos().to_degrees()
}

/// Mean angular error of the saved normals of a set at `pose` (inside an 8 px margin).
fn normals_error(dir: &std::path::Path, pose: Pose, seed: u64) -> f64 {
    let png = image::open(dir.join("normals.png")).expect("normals.png decodes");
    let png = png.into_rgb16();
    let (w, h) = png.dimensions();
    assert_eq!((w, h), (1024, 768));
    let sheet = ReliefSurface::paper_sheet(RELIEF_SHEET.0, RELIEF_SHEET.1, seed);
    let r = ReliefRenderer::new(
        std::sync::Arc::new(sheet),
        brushcam::sim::CameraModel::fo323c(),
        brushcam::sim::SensorModel::default(),
        0,
    );
    let truth = r.truth(pose);
    let mut sum = 0.0;
    let mut n = 0usize;
    for y in 8..h - 8 {
        for x in 8..w - 8 {
            let p = png.get_pixel(x, y).0;
            let got = p.map(|c| c as f32 / 65535.0 * 2.0 - 1.0);
            sum += angle_deg(got, truth.normals[(y * w + x) as usize]);
            n += 1;
        }
    }
    sum / n as f64
}

#[test]
fn relief_sets_at_each_rest_are_lit_in_step_saved_and_shown() {
    let dir = tempfile::tempdir().unwrap();
    let seed = 3;
    let mut app = console_support::console(
        dir.path().to_path_buf(),
        Sim {
            model: MockModel::Fo323c,
            sheet: MockSheet::Relief,
            seed,
            ..Sim::default()
        },
    );
    // The operator's lights: something other than the capture's own levels.
    let operator = SegmentLevels::new(6, 6, 6, 6, 0);
    app.rig().light.set_all(operator).unwrap();
    let home = app.rig().home;
    app.start_engine().unwrap();
    app.settle();
    // Mosaicking on: it must pause for the set and resume after it.
    key(&mut app, KeyCode::Char(' '));
    assert!(app.state.mosaicking);
    key(&mut app, KeyCode::Char('d'));
    assert!(app.overlay_open());
    let text = until_shown(&mut app, "no light calibration");
    assert!(text.contains("then w"), "{text}");
    key(&mut app, KeyCode::Char('w'));
    until_shown(&mut app, "white target taken here");
    // At rest at home: the first set at once.
    let text = until_shown(&mut app, "set 1 saved in");
    assert!(text.contains("set 1: shaded relief"), "{text}");
    assert!(app.state.bell, "the bell for the set");
    assert!(app.state.mosaicking, "mosaicking resumed after the set");
    assert_eq!(
        app.rig().light.get().unwrap(),
        operator,
        "the operator's lights back"
    );
    let first = dir.path().join("relief-1");
    for f in [
        "albedo.png",
        "height.png",
        "normals.png",
        "shaded.png",
        "relief.toml",
    ] {
        assert!(first.join(f).is_file(), "{f} in {}", first.display());
    }
    let toml = std::fs::read_to_string(first.join("relief.toml")).unwrap();
    assert!(toml.contains("px_per_mm = 18"), "{toml}");
    let err1 = normals_error(&first, home, seed);
    // A move (steering keys work in the overlay), then a rest: the second set, its own folder.
    let before = std::fs::read(first.join("normals.png")).unwrap();
    app.state.bell = false;
    for _ in 0..3 {
        key(&mut app, KeyCode::Char('l'));
    }
    // Three steps of the steering's 6 px to the right.
    let moved = Pose::new(home.x + 18.0, home.y, home.theta);
    until_shown(&mut app, "set 2 saved in");
    assert!(app.state.bell);
    let second = dir.path().join("relief-2");
    let err2 = normals_error(&second, moved, seed);
    assert_eq!(
        std::fs::read(first.join("normals.png")).unwrap(),
        before,
        "set 1 kept"
    );
    println!("console relief: normals mean error set 1 {err1:.2} deg, set 2 {err2:.2} deg");
    // Measured: 1.6 to 2.0 deg (the blocking capture's test: 1.60 deg).
    assert!(err1 < 3.0 && err2 < 3.0, "normals {err1} {err2}");
    // The views of the last set.
    key(&mut app, KeyCode::Tab);
    until_shown(&mut app, "set 2: normals");
    key(&mut app, KeyCode::Tab);
    until_shown(&mut app, "set 2: albedo");
    // While moving: the strobe steps with the exposures, the scanner glides 2 px a frame from
    // where it rests; the set is the first frame's window of the per-direction mosaics.
    app.state.bell = false;
    key(&mut app, KeyCode::Char('m'));
    until_shown(&mut app, "set 3 saved in");
    assert!(app.state.bell);
    assert!(
        app.state.mosaicking,
        "mosaicking resumed after the strobed run"
    );
    assert_eq!(
        app.rig().light.get().unwrap(),
        operator,
        "strobe off, the operator's lights"
    );
    assert!(!app.rig().light.status().unwrap().strobe_armed());
    let third = dir.path().join("relief-3");
    let err3 = normals_error(&third, moved, seed);
    // Each light's mosaic of the run beside the maps: the canvas the glide covered.
    for light in ["north", "east", "south", "west", "all-on"] {
        let m = image::open(third.join(format!("mosaic-{light}.png")))
            .unwrap_or_else(|e| panic!("mosaic-{light}.png: {e}"))
            .into_luma16();
        let (w, h) = m.dimensions();
        assert!(
            w > 1024 + 30 && w < 1024 + 60 && h >= 768,
            "{light}: {w}x{h}"
        );
    }
    // And the albedo mosaic over that canvas: it reads as the first frame's window does (the
    // same paper: the medians agree; 0 only where no frame reached).
    let median_of = |file: &str| -> (f64, f64, (u32, u32)) {
        let img = image::open(third.join(file)).unwrap().into_luma16();
        let dims = img.dimensions();
        let mut v: Vec<f64> = img
            .pixels()
            .map(|p| p.0[0] as f64 / 65535.0)
            .filter(|&a| a > 0.0)
            .collect();
        let share = v.len() as f64 / (dims.0 * dims.1) as f64;
        v.sort_by(|a, b| a.total_cmp(b));
        (v[v.len() / 2], share, dims)
    };
    let (canvas, share, (w, h)) = median_of("mosaic-albedo.png");
    let (window, _, _) = median_of("albedo.png");
    println!(
        "console relief: albedo mosaic {w}x{h}, median {canvas:.3} (window {window:.3}), {share:.3} covered"
    );
    assert!(w > 1024 + 30, "{w}x{h}");
    assert!(
        (canvas - window).abs() < 0.01,
        "albedo mosaic {canvas}, window {window}"
    );
    assert!(share > 0.95, "albedo mosaic covered {share}");
    println!("console relief: strobed set normals mean error {err3:.2} deg");
    // Measured: 1.44 deg over 24 frames gliding 48 px, each frame evened by its light's field
    // before pasting and each light where the head was on average (3.04 deg with the first
    // frame's field and place; 5.39 deg so over 48 frames and 96 px).
    assert!(err3 < 2.2, "strobed normals {err3}");
    // The engine has its frames again: the live view goes on.
    let before = app.engine().unwrap().stats().captured;
    let flowing = (0..3000).any(|_| {
        app.tick(std::time::Instant::now());
        app.settle();
        std::thread::sleep(std::time::Duration::from_millis(10));
        app.engine().unwrap().stats().captured > before + 3
    });
    assert!(flowing, "frames flow to the engine again");
    key(&mut app, KeyCode::Esc);
    assert!(!app.overlay_open());
    assert_eq!(app.rig().light.get().unwrap(), operator);
    assert!(app.state.mosaicking);
}
