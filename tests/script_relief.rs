//! The scripts' relief steps (issue 17) on the simulated FO323C over the relief sheet
//! (`connect mock fo323c surface relief`): `relief white` then `relief capture to DIR` writes the
//! maps (16-bit, px/mm) and reports the frames, the time per position and the normals' error
//! against the simulator; without a light calibration the capture fails saying how to get one;
//! maps already there are refused and left as they were; bad arguments fail the parse naming the
//! word. Deterministic: the simulated scanner is seeded and renders in lockstep with the script.
//! Figures: `cargo test --test script_relief -- --nocapture`.

use std::path::Path;

use brushcam::script::run::StepFailure;
use brushcam::script::{junit, parse, RunOptions, Runner, StepStatus};

fn runner(dir: &Path) -> Runner {
    Runner::new(RunOptions {
        work_dir: dir.to_path_buf(),
        ..RunOptions::default()
    })
}

fn step(r: &mut Runner, line: &str) -> Result<String, StepFailure> {
    let script = parse(line, Path::new("t.bscr")).unwrap_or_else(|e| panic!("{e}"));
    r.step(&script.steps[0].command)
}

fn error_of(r: &mut Runner, line: &str) -> String {
    match step(r, line) {
        Err(StepFailure::Error(e)) => e.to_string(),
        other => panic!("{line}: expected an error, got {other:?}"),
    }
}

/// The number after `key` in `text`.
fn figure(text: &str, key: &str) -> f64 {
    let at = text
        .find(key)
        .unwrap_or_else(|| panic!("no {key:?} in {text}"));
    text[at + key.len()..]
        .trim_start()
        .split(|c: char| !(c.is_ascii_digit() || c == '.'))
        .next()
        .and_then(|w| w.parse().ok())
        .unwrap_or_else(|| panic!("no number after {key:?} in {text}"))
}

const MAPS: [&str; 5] = [
    "albedo.png",
    "height.png",
    "normals.png",
    "shaded.png",
    "relief.toml",
];

#[test]
fn white_then_capture_writes_the_maps_and_never_over_them() {
    let dir = tempfile::tempdir().unwrap();
    let text = "connect mock fo323c seed 5 surface relief\n\
                relief white\n\
                relief capture to maps\n";
    let script = parse(text, Path::new("relief.bscr")).unwrap();
    let mut r = runner(dir.path());
    let report = r.run(&script, &mut |_| {});
    for s in &report.steps {
        println!(
            "script_relief: line {}: {:?}: {}",
            s.line, s.status, s.message
        );
    }
    assert!(report.passed(), "{:#?}", report.steps);
    let white = &report.steps[1].message;
    assert!(
        white.contains("4 lights alone (north, east, south, west) at level 15")
            && white.contains("1024x768"),
        "{white}"
    );
    let msg = &report.steps[2].message;
    // At rest from the first frame: 1 settling + 1 reference + 3 still frames, then the set:
    // 4 lights x (1 settling + 1 frame) + the closing all-on frame and its settling.
    assert!(msg.contains("15 frames (10 in the set)"), "{msg}");
    assert!(msg.contains("0.50 s per position at 30 fr/s"), "{msg}");
    assert!(
        msg.contains("solved with the white frames of `relief white`"),
        "{msg}"
    );
    // Measured: 2.23 deg (4 white frames per light, positions fitted from them).
    let err = figure(msg, "normals' mean error against the simulator");
    assert!(err > 0.0 && err < 3.0, "{msg}");
    // The JUnit report carries the step's message.
    let xml = junit::render(std::slice::from_ref(&report));
    assert!(xml.contains("relief set at rest"), "{xml}");

    let out = dir.path().join("maps");
    for (f, channels) in [
        ("albedo.png", png::ColorType::Grayscale),
        ("height.png", png::ColorType::Grayscale),
        ("normals.png", png::ColorType::Rgb),
        ("shaded.png", png::ColorType::Grayscale),
    ] {
        let dec = png::Decoder::new(std::fs::File::open(out.join(f)).unwrap());
        let reader = dec.read_info().unwrap();
        let info = reader.info();
        assert_eq!((info.width, info.height), (1024, 768), "{f}");
        assert_eq!(info.bit_depth, png::BitDepth::Sixteen, "{f}");
        assert_eq!(info.color_type, channels, "{f}");
        let dims = info.pixel_dims.unwrap();
        // 18 px/mm: 18000 px per metre.
        assert_eq!((dims.xppu, dims.yppu), (18000, 18000), "{f}");
        assert_eq!(dims.unit, png::Unit::Meter, "{f}");
    }
    let meta = std::fs::read_to_string(out.join("relief.toml")).unwrap();
    assert!(meta.contains("px_per_mm = 18"), "{meta}");

    // A second capture into the same folder is refused before it captures, and the maps stay.
    let before: Vec<Vec<u8>> = MAPS
        .iter()
        .map(|f| std::fs::read(out.join(f)).unwrap())
        .collect();
    let e = error_of(&mut r, "relief capture to maps");
    assert!(
        e.contains("exists") && e.contains("never overwritten"),
        "{e}"
    );
    for (f, b) in MAPS.iter().zip(&before) {
        assert_eq!(&std::fs::read(out.join(f)).unwrap(), b, "{f} changed");
    }
    // A level the white frames were not taken at is refused, naming both.
    let e = error_of(&mut r, "relief capture level 9 to other");
    assert!(e.contains("level 9") && e.contains("level 15"), "{e}");
    // So is the ring, which `relief white` took without.
    let e = error_of(&mut r, "relief capture ring to other");
    assert!(e.contains("relief white ring"), "{e}");
    // The white frames hold for the camera's settings they were taken at: a shutter changed
    // since is put back for the capture, and the message says so.
    step(&mut r, "set camera shutter 3").unwrap();
    let m = step(&mut r, "relief capture to again").unwrap();
    assert!(m.contains("(shutter put back as at `relief white`)"), "{m}");
    step(&mut r, "expect camera shutter equals 1").unwrap();
    assert!(dir.path().join("again").join("height.png").is_file());
    // A calibration of another frame size is refused, naming both.
    step(&mut r, "camera roi 512x384+0+0").unwrap();
    let e = error_of(&mut r, "relief capture to other");
    assert!(e.contains("1024x768") && e.contains("512x384"), "{e}");
    assert!(!dir.path().join("other").join("albedo.png").exists());
}

#[test]
fn capture_without_a_light_calibration_says_how_to_get_one() {
    let dir = tempfile::tempdir().unwrap();
    let mut r = runner(dir.path());
    step(&mut r, "connect mock fo323c seed 5 surface relief").unwrap();
    let e = error_of(&mut r, "relief capture to maps");
    assert!(
        e.contains("no light calibration")
            && e.contains("`relief white`")
            && e.contains("white target under the head")
            && e.contains("calibrate white"),
        "{e}"
    );
    // Refused before anything was written, and the kind `expect fail config` matches.
    assert!(!dir.path().join("maps").join("albedo.png").exists());
    let m = step(&mut r, "expect fail config relief capture to maps").unwrap();
    assert!(m.contains("failed as expected"), "{m}");

    // In a whole script the step is an error and the rest is skipped.
    let script = parse(
        "connect mock fo323c surface relief\nrelief capture\necho after\n",
        Path::new("nocal.bscr"),
    )
    .unwrap();
    let report = runner(dir.path()).run(&script, &mut |_| {});
    assert_eq!(report.steps[1].status, StepStatus::Error);
    assert!(report.steps[1].message.contains("no light calibration"));
    assert_eq!(report.steps[2].status, StepStatus::Skipped);
}

#[test]
fn bad_relief_arguments_fail_the_parse_naming_the_word() {
    let cases: [(&str, &str, usize); 7] = [
        ("relief paint", "`paint`", 8),
        ("relief capture levle 3", "`levle`", 16),
        ("relief capture level 0", "level 0", 22),
        ("relief capture level 16", "at most 15", 22),
        ("relief capture frames x", "`x`", 23),
        ("relief white frames 0", "frames 0", 21),
        ("relief white ring toward", "`toward`", 19),
    ];
    for (line, words, column) in cases {
        let e = parse(line, Path::new("bad.bscr")).expect_err(line);
        assert!(e.message.contains(words), "{line}: {e}");
        assert_eq!((e.line, e.column), (1, column), "{line}: {e}");
    }
    let e = parse("connect mock fo323c surface bumpy", Path::new("bad.bscr")).unwrap_err();
    assert!(
        e.message.contains("`bumpy`") && e.message.contains("relief"),
        "{e}"
    );
    // What parses: the words in any order, `to` last or not.
    for ok in [
        "relief white",
        "relief white frames 3 level 12 ring",
        "relief capture",
        "relief capture ring level 12 frames 40 to out",
        "relief capture to out ring",
        "connect mock fo323c seed 2 surface relief",
    ] {
        parse(ok, Path::new("ok.bscr")).unwrap_or_else(|e| panic!("{ok}: {e}"));
    }
}

/// A run whose `calibrate white` stored the lights (its directional step) needs no `relief
/// white`: the capture takes the profile's fields, positions and level, and says so.
#[test]
fn capture_uses_the_runs_calibration_profile_when_it_has_the_lights() {
    let dir = tempfile::tempdir().unwrap();
    let text = "connect mock fo323c seed 5 surface white\n\
                calibrate white snapshots 4 to profile\n\
                connect mock fo323c seed 5 surface relief\n\
                relief capture to maps\n";
    let script = parse(text, Path::new("profiled.bscr")).unwrap();
    let report = runner(dir.path()).run(&script, &mut |_| {});
    for s in &report.steps {
        println!(
            "script_relief: line {}: {:?}: {}",
            s.line, s.status, s.message
        );
    }
    assert!(report.passed(), "{:#?}", report.steps);
    let msg = &report.steps[3].message;
    assert!(
        msg.contains("solved with the calibration profile") && msg.contains("profile"),
        "{msg}"
    );
    // Measured: 1.92 deg from the profile's fields (taken on the white paper stack).
    let err = figure(msg, "normals' mean error against the simulator");
    assert!(err > 0.0 && err < 3.0, "{msg}");
    assert!(dir.path().join("maps").join("normals.png").is_file());
}

#[test]
fn a_strobed_capture_while_moving_writes_the_maps_and_each_lights_mosaic() {
    let dir = tempfile::tempdir().unwrap();
    let text = "connect mock fo323c seed 5 surface relief\n\
                relief white\n\
                relief capture moving 24 to moving\n";
    let script = parse(text, Path::new("moving.bscr")).unwrap();
    let mut r = runner(dir.path());
    let report = r.run(&script, &mut |_| {});
    assert!(report.passed(), "{:#?}", report.steps);
    let msg = &report.steps[2].message;
    println!("script_relief: {msg}");
    assert!(msg.contains("relief set while moving: 24 frames"), "{msg}");
    let out = dir.path().join("moving");
    for f in MAPS {
        assert!(out.join(f).is_file(), "{f}");
    }
    // The head glides 2 px a frame: the canvas is the frame plus the run's 46 px as the
    // registration found it (measured 1068x769).
    for light in ["north", "east", "south", "west", "all-on"] {
        let m = image::open(out.join(format!("mosaic-{light}.png")))
            .unwrap_or_else(|e| panic!("mosaic-{light}.png: {e}"))
            .into_luma16();
        let (w, h) = m.dimensions();
        assert!(
            (1024 + 40..=1024 + 50).contains(&w) && (768..=770).contains(&h),
            "{light}: {w}x{h}"
        );
    }
    let err = figure(msg, "normals' mean error against the simulator");
    // Measured: 1.48 deg (at rest: 2.23; six frames a light averaged), each frame evened by its
    // light's field before pasting and each light where the head was on average (2.99 deg with
    // the first frame's field and place).
    assert!(err < 2.2, "{msg}");
    assert!(msg.contains("4 lights at level 15"), "{msg}");
    // A bad count names the word.
    let e = parse("relief capture moving 3\n", Path::new("t.bscr")).unwrap_err();
    assert!(e.to_string().contains("moving 3"), "{e}");
}
