//! `brushcam calibrate --output`: checked before the calibration runs (a missing folder, an
//! existing profile file), and profiles saved as `NAME.toml` name their images after themselves,
//! so that two profiles share a folder.

use std::path::Path;
use std::process::Command;

use brushcam::calibration::CalibrationProfile;

fn calibrate(output: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_brushcam"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "calibrate",
            "--mock",
            "webcam",
            "--snapshots",
            "4",
            "--no-activate",
            "--output",
        ])
        .arg(output)
        .output()
        .unwrap()
}

#[test]
fn two_profiles_share_a_folder() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["a", "b"] {
        let out = calibrate(&dir.path().join(format!("{name}.toml")));
        assert!(
            out.status.success(),
            "{name}: {}\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(dir.path().join(format!("{name}.gains.png")).is_file());
    }
    assert!(!dir.path().join("gains.png").exists());
    let a = CalibrationProfile::load(&dir.path().join("a.toml")).unwrap();
    let b = CalibrationProfile::load(&dir.path().join("b.toml")).unwrap();
    assert_eq!(a.flat_field().width(), b.flat_field().width());
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".partial") || n.starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn a_bad_output_is_refused_before_the_calibration() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("no/such/p.toml");
    let out = calibrate(&missing);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("no/such") && err.contains("does not exist"),
        "{err}"
    );
    assert!(!stdout.contains("1. "), "no step ran: {stdout}");

    let taken = dir.path().join("p.toml");
    std::fs::write(&taken, b"operator's profile").unwrap();
    let out = calibrate(&taken);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("exists") && err.contains("never overwritten"),
        "{err}"
    );
    assert!(!String::from_utf8_lossy(&out.stdout).contains("1. "));
    assert_eq!(std::fs::read(&taken).unwrap(), b"operator's profile");
}
