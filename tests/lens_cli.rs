//! `brushcam calibrate target` and `brushcam calibrate lens --mock`: the printable target is
//! written once (refused without --force), and the lens calibrated on the simulated scanner is
//! stored in a calibration profile that still loads, with the `[lens]` every reader of a profile
//! applies and its `px_per_mm`.

use std::process::{Command, Output};

#[path = "support/console.rs"]
mod console_support;

use brushcam::calibration::lens::store;
use brushcam::calibration::CalibrationProfile;

fn brushcam(args: &[&str]) -> Output {
    // No user profile directory: an active profile of the machine's user is never written to.
    let no_profiles = std::env::temp_dir().join("brushcam-lens-cli-no-data-dir");
    Command::new(env!("CARGO_BIN_EXE_brushcam"))
        .env("XDG_DATA_HOME", no_profiles)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(args)
        .output()
        .unwrap()
}

fn ok(out: &Output) -> String {
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

#[test]
fn target_file_is_written_once() {
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("target.svg");
    let svg_s = svg.to_str().unwrap();
    let stdout = ok(&brushcam(&["calibrate", "target", "--output", svg_s]));
    assert!(stdout.contains("8 x 6 = 48 inner corners"), "{stdout}");
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.contains("width=\"56mm\" height=\"54mm\""), "{text}");
    let again = brushcam(&["calibrate", "target", "--output", svg_s]);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("--force"));
    ok(&brushcam(&[
        "calibrate",
        "target",
        "--output",
        svg_s,
        "--force",
        "--square-mm",
        "5",
    ]));
    assert!(std::fs::read_to_string(&svg)
        .unwrap()
        .contains("width=\"65mm\""));
}

#[test]
fn lens_on_the_simulated_scanner_goes_into_the_profile() {
    let dir = tempfile::tempdir().unwrap();
    let prof = dir.path().join("webcam");
    let prof_s = prof.to_str().unwrap();
    ok(&brushcam(&[
        "calibrate",
        "--mock",
        "webcam",
        "--snapshots",
        "4",
        "--no-activate",
        "--skip-manual",
        "--output",
        prof_s,
    ]));
    let before = CalibrationProfile::load(&prof).unwrap();
    let lens_file = dir.path().join("lens.toml");
    let stdout = ok(&brushcam(&[
        "calibrate",
        "lens",
        "--mock",
        "webcam",
        "--views",
        "9",
        "--no-k3",
        "--profile",
        prof_s,
        "--output",
        lens_file.to_str().unwrap(),
    ]));
    println!("{stdout}");
    assert!(stdout.contains("reprojection RMS"), "{stdout}");
    assert!(stdout.contains("stored [lens] and px_per_mm"), "{stdout}");
    // The profile still loads, unchanged but for the lens tables.
    let after = CalibrationProfile::load(&prof).unwrap();
    assert_eq!(after.camera, before.camera);
    assert_eq!(after.flat_field(), before.flat_field());
    let (lens, scale) = store::from_tables(&after.flat.metadata, "profile").unwrap();
    let lens = lens.expect("a [lens] table");
    let scale = scale.expect("px_per_mm");
    // The simulated webcam: 5.6 px/mm, k1 -0.09 at f = 320 (see tests/lens_calibration.rs for
    // the bounds' measurements).
    assert!((scale - 5.6).abs() < 0.01, "{scale}");
    assert!((lens.k1 + 0.09).abs() < 0.01, "{}", lens.k1);
    let (l2, s2) = store::from_tables(
        &std::fs::read_to_string(&lens_file)
            .unwrap()
            .parse()
            .unwrap(),
        "lens.toml",
    )
    .unwrap();
    assert_eq!((l2, s2), (Some(lens), Some(scale)));
    // The console applies the active profile when its engine starts: gain map and lens.
    brushcam::calibration::profile::set_active(dir.path(), &prof.join("calibration.toml")).unwrap();
    let mut app = console_support::console(
        dir.path().join("sessions"),
        console_support::Sim {
            calibration: Some(dir.path().to_path_buf()),
            ..console_support::Sim::default()
        },
    );
    app.start_engine().unwrap();
    app.settle();
    let notice = app
        .state
        .notice
        .clone()
        .expect("a notice about the profile");
    assert!(
        notice.text.contains("applied: gain map and lens"),
        "{notice:?}"
    );
    app.shutdown();
    // No profile and no --output: refused, saying so.
    let none = brushcam(&[
        "calibrate",
        "lens",
        "--mock",
        "webcam",
        "--profile",
        "/nonexistent/p.toml",
    ]);
    assert!(!none.status.success());
    assert!(String::from_utf8_lossy(&none.stderr).contains("does not exist"));
}

#[test]
fn script_step_calibrates_the_lens_and_writes_it() {
    let dir = tempfile::tempdir().unwrap();
    let lens_file = dir.path().join("lens.toml");
    let script = dir.path().join("lens.bscr");
    std::fs::write(
        &script,
        format!(
            "calibrate lens views 6 to {}\ngrab 1 frames to {}\n",
            lens_file.display(),
            dir.path().join("after").display()
        ),
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_brushcam"))
        .env("XDG_DATA_HOME", dir.path().join("data"))
        .current_dir(dir.path())
        .args(["script", "lens.bscr", "--mock"])
        .output()
        .unwrap();
    let stdout = ok(&out);
    assert!(stdout.contains("lens from 6 views"), "{stdout}");
    assert!(stdout.contains("lens correction in force"), "{stdout}");
    let tables: toml::Table = std::fs::read_to_string(&lens_file)
        .unwrap()
        .parse()
        .unwrap();
    let (lens, scale) = store::from_tables(&tables, "lens.toml").unwrap();
    println!("{stdout}");
    // The scripts' simulated camera is the webcam: 5.6 px/mm, k1 -0.09 at f = 320 (k3 fitted
    // here; bounds measured in tests/lens_calibration.rs: 5.5992 px/mm in this run).
    assert!((scale.unwrap() - 5.6).abs() < 0.01, "{scale:?}");
    assert!((lens.unwrap().k1 + 0.09).abs() < 0.015, "{lens:?}");
}

#[test]
fn lens_from_a_recorded_sequence_folder() {
    // The stored OpenCV fixture views as a gray8 sequence folder, as `camera grab` records one.
    let dir = tempfile::tempdir().unwrap();
    let seq = dir.path().join("seq");
    std::fs::create_dir_all(seq.join("frames")).unwrap();
    std::fs::write(
        seq.join("sequence.toml"),
        "width = 320\nheight = 240\npixel_format = \"gray8\"\nfps = 30.0\n",
    )
    .unwrap();
    let fixtures = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/lens");
    for k in 0..9 {
        std::fs::copy(
            fixtures.join(format!("view_{k:02}.pgm")),
            seq.join("frames").join(format!("{k:06}.pgm")),
        )
        .unwrap();
    }
    let out = dir.path().join("lens.toml");
    let stdout = ok(&brushcam(&[
        "calibrate",
        "lens",
        "--frames",
        seq.to_str().unwrap(),
        "--focal",
        "320",
        "--output",
        out.to_str().unwrap(),
    ]));
    assert!(
        stdout.contains("lens from 9 views (0 rejected)"),
        "{stdout}"
    );
    let tables: toml::Table = std::fs::read_to_string(&out).unwrap().parse().unwrap();
    let (lens, scale) = store::from_tables(&tables, "lens.toml").unwrap();
    // The same fit as tests/lens_opencv.rs: 5.59989 px/mm, k1 -0.0928.
    assert!((scale.unwrap() - 5.6).abs() < 0.01, "{scale:?}");
    assert!((lens.unwrap().k1 + 0.09).abs() < 0.01, "{lens:?}");
    // --output is not overwritten without --force.
    let again = brushcam(&[
        "calibrate",
        "lens",
        "--frames",
        seq.to_str().unwrap(),
        "--output",
        out.to_str().unwrap(),
    ]);
    assert!(!again.status.success());
}
