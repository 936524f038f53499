//! `brushcam calibrate --mock`: the headless run prints every step's result, writes the profile,
//! refuses to overwrite it, and lists it.

use std::process::Command;

fn brushcam() -> Command {
    Command::new(env!("CARGO_BIN_EXE_brushcam"))
}

#[test]
fn headless_calibration_of_the_simulated_scanner() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("webcam");
    let run = || {
        brushcam()
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .args([
                "calibrate",
                "--mock",
                "webcam",
                "--snapshots",
                "4",
                "--no-activate",
            ])
            .arg("--output")
            .arg(&out)
            .output()
            .unwrap()
    };
    let first = run();
    let stdout = String::from_utf8_lossy(&first.stdout);
    assert!(
        first.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&first.stderr)
    );
    for n in 1..=8 {
        assert!(
            stdout.contains(&format!("\n{n}. ")) || stdout.starts_with("1. "),
            "step {n} missing:\n{stdout}"
        );
    }
    assert!(
        stdout.contains("level") && stdout.contains("profile written to"),
        "{stdout}"
    );
    assert!(out.join("calibration.toml").is_file() && out.join("gains.png").is_file());

    // Never overwritten.
    let second = run();
    assert!(!second.status.success());
    let err = String::from_utf8_lossy(&second.stderr);
    assert!(err.contains("exists"), "{err}");

    let list = brushcam()
        .args(["calibrate", "--list", "--output"])
        .arg(dir.path())
        .output()
        .unwrap();
    let listed = String::from_utf8_lossy(&list.stdout);
    assert!(
        list.status.success() && listed.contains("mock webcam"),
        "{listed}"
    );
}
