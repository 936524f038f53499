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
    // Every step's heading on a line of its own, in order, each followed by its result lines
    // (indented). The titles are written out here, not taken from `Step`, so that a renamed or
    // renumbered step shows.
    const STEPS: [&str; 9] = [
        "1. neutral camera",
        "2. illumination (last linear level)",
        "3. gain",
        "4. white balance",
        "5. exposure bound (Eq. 22)",
        "6. white balance recheck",
        "7. flat field",
        "8. directional light",
        "9. save profile",
    ];
    let lines: Vec<&str> = stdout.lines().collect();
    // First the thesis' manual set-up: with no terminal, each printed with its instruction and
    // skipped with a note, before step 1.
    const MANUAL: [(&str, &str); 3] = [
        ("a. open the aperture", "aperture completely"),
        ("b. focus on texture", "textured target"),
        ("c. polariser to its dimmest", "dimmest"),
    ];
    let mut at = 0;
    for (step, words) in MANUAL {
        let Some(k) = lines[at..].iter().position(|l| *l == step) else {
            panic!("manual step {step:?} missing or out of order after line {at}:\n{stdout}");
        };
        at += k + 1;
        assert!(
            lines
                .get(at)
                .is_some_and(|l| l.starts_with("    ") && l.contains(words)),
            "{step:?} printed no instruction:\n{stdout}"
        );
        assert!(
            lines
                .get(at + 1)
                .is_some_and(|l| l.starts_with("    skipped (non-interactive run)")
                    && l.contains("not confirmed")),
            "{step:?} printed no note:\n{stdout}"
        );
    }
    for step in STEPS {
        let Some(k) = lines[at..].iter().position(|l| *l == step) else {
            panic!("step {step:?} missing or out of order after line {at}:\n{stdout}");
        };
        at += k + 1;
        assert!(
            lines
                .get(at)
                .is_some_and(|l| l.starts_with("    ") && !l.trim().is_empty()),
            "step {step:?} printed no result:\n{stdout}"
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

/// Runs `brushcam calibrate --mock MODEL --snapshots 4 --no-activate --output OUT` with `extra`.
fn calibrate(model: &str, out: &std::path::Path, extra: &[&str]) -> (bool, String, String) {
    let o = brushcam()
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "calibrate",
            "--mock",
            model,
            "--snapshots",
            "4",
            "--no-activate",
        ])
        .args(extra)
        .arg("--output")
        .arg(out)
        .output()
        .unwrap();
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// The result line printed under step 8's heading.
fn step8_line(stdout: &str) -> String {
    let lines: Vec<&str> = stdout.lines().collect();
    let k = lines
        .iter()
        .position(|l| *l == "8. directional light")
        .unwrap_or_else(|| panic!("no step 8 heading:\n{stdout}"));
    lines.get(k + 1).map_or(String::new(), |l| l.to_string())
}

/// `--no-directional` leaves step 8 out: the step says it was skipped and the profile has no
/// `[directional]` table (nor light images); without the flag the simulated FO323C's profile
/// keeps one (the webcam's lights light its target alike, so it would store none either way).
#[test]
fn no_directional_leaves_step_8_out_of_the_profile() {
    let dir = tempfile::tempdir().unwrap();
    let without = dir.path().join("without");
    let (ok, stdout, stderr) = calibrate("fo323c", &without, &["--no-directional"]);
    assert!(ok, "{stdout}\n{stderr}");
    let line = step8_line(&stdout);
    assert!(
        line.starts_with("    skipped") && line.contains("directional light not calibrated"),
        "step 8 not reported skipped: {line:?}\n{stdout}"
    );
    assert!(stdout.contains("profile written to"), "{stdout}");
    let toml = std::fs::read_to_string(without.join("calibration.toml")).unwrap();
    assert!(!toml.contains("[directional"), "{toml}");
    let profile = brushcam::calibration::CalibrationProfile::load(&without).unwrap();
    assert!(profile.directional.is_empty());
    assert!(!without.join("light-north.png").exists());

    // As before without the flag: the step runs and the table is kept.
    let with = dir.path().join("with");
    let (ok, stdout, stderr) = calibrate("fo323c", &with, &[]);
    assert!(ok, "{stdout}\n{stderr}");
    let line = step8_line(&stdout);
    assert!(
        !line.contains("skipped") && line.contains("lights alone at level"),
        "{line:?}\n{stdout}"
    );
    let toml = std::fs::read_to_string(with.join("calibration.toml")).unwrap();
    assert!(toml.contains("[directional"), "{toml}");
    let profile = brushcam::calibration::CalibrationProfile::load(&with).unwrap();
    assert_eq!(profile.directional.len(), 4);
}
