//! `brushcam camera` from any folder (issue 13 point 5): `set` takes the same typed values as
//! the console and scripts (`5` is 5 ms, `5.0` too, not 5 s), errors speak the unit typed, and
//! the quirk profiles are found from the search path rather than the current folder.

use std::process::{Command, Output};

fn camera(dir: &std::path::Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_brushcam"))
        .current_dir(dir)
        .arg("camera")
        .args(args)
        .output()
        .expect("the brushcam binary runs")
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn a_bare_shutter_is_milliseconds_and_errors_speak_the_unit_typed() {
    let dir = tempfile::tempdir().unwrap();
    for value in ["5", "5.0", "5ms", "0.005s", "5000us", "raw:500"] {
        let o = camera(
            dir.path(),
            &["--camera", "mock:fo323c", "set", "shutter", value],
        );
        let (out, err) = text(&o);
        assert!(o.status.success(), "{value}: {err}");
        assert!(
            out.contains("shutter = 5 ms") || out.contains("shutter = raw 500"),
            "{value}: {out}"
        );
    }
    let o = camera(
        dir.path(),
        &["--camera", "mock:fo323c", "set", "shutter", "100"],
    );
    let (_, err) = text(&o);
    assert!(!o.status.success());
    assert!(
        err.contains("shutter 100 is out of range: 0.01 ms to 40.95 ms"),
        "{err}"
    );
}

#[test]
fn the_fo323c_profile_applies_when_run_from_another_folder() {
    let dir = tempfile::tempdir().unwrap();
    let o = camera(dir.path(), &["--camera", "mock:fo323c", "features"]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        out.lines()
            .any(|l| l.starts_with("profile") && l.contains("foculus-fo323c.toml")),
        "{out}"
    );
    assert!(!err.contains("believing"), "{err}");
    // The quirk is applied: white balance (claimed absent) is corrected to present.
    assert!(
        out.lines().any(|l| l.starts_with("white_balance_ub")),
        "{out}"
    );
}

#[test]
fn an_unmatched_camera_is_named_in_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let profiles = dir.path().join("profiles");
    std::fs::create_dir(&profiles).unwrap();
    // Hides the shipped mock.toml (same name) with one that matches nobody.
    std::fs::write(
        profiles.join("mock.toml"),
        "description = \"nobody\"\n[match]\nvendor = \"nobody at all\"\n",
    )
    .unwrap();
    let o = camera(
        dir.path(),
        &[
            "--camera",
            "mock:webcam",
            "--profiles",
            profiles.to_str().unwrap(),
            "features",
        ],
    );
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("no quirk profile matches camera") && err.contains("webcam"),
        "{err}"
    );
    assert!(out.contains("profile neutral"), "{out}");
    // A --profiles folder that does not exist is an error, not a silent fallback.
    let o = camera(
        dir.path(),
        &[
            "--camera",
            "mock:webcam",
            "--profiles",
            "nowhere",
            "features",
        ],
    );
    assert!(!o.status.success());
    assert!(text(&o).1.contains("nowhere"), "{:?}", text(&o));
}
