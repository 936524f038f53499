//! `brushcam light` as a user runs it, against the simulated controller.

use std::process::Command;

fn light(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_brushcam"))
        .arg("light")
        .args(args)
        .output()
        .expect("run brushcam");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn identify_status_set_and_all_off_on_the_mock() {
    let (ok, out, err) = light(&["identify", "--mock"]);
    assert!(ok, "{err}");
    assert!(
        out.contains("protocol  1") && out.contains("channels  5") && out.contains("ring   max 15"),
        "{out}"
    );

    let (ok, out, err) = light(&["--mock", "status"]);
    assert!(ok, "{err}");
    assert_eq!(
        out.lines().filter(|l| l.contains(" mA ")).count(),
        5,
        "{out}"
    );
    assert!(out.contains("watchdog off"), "{out}");

    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/devices/mock.toml");
    let (ok, out, err) = light(&["set", "west", "9", "--config", config]);
    assert!(ok, "{err}");
    assert_eq!(out.trim(), "west (channel 3) set to 9");

    let (ok, out, _) = light(&["all-off", "--mock"]);
    assert!(ok && out.contains("all channels off"), "{out}");
}

#[test]
fn errors_name_the_device_and_the_refusal() {
    let (ok, _, err) = light(&["set", "ring", "16", "--mock"]);
    assert!(!ok);
    assert!(
        err.contains("level 16 above channel 4's maximum 15") && err.contains("#"),
        "{err}"
    );

    let (ok, _, err) = light(&["status", "--port", "/dev/brushcam-absent"]);
    assert!(!ok);
    assert!(err.contains("/dev/brushcam-absent"), "{err}");

    let (ok, _, err) = light(&["set", "up", "3", "--mock"]);
    assert!(!ok && err.contains("unknown light segment"), "{err}");

    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("dev.toml");
    std::fs::write(
        &bad,
        "[camera]\nx = 1\n[light]\nport = \"mock\"\nretry = 3\n",
    )
    .unwrap();
    let (ok, _, err) = light(&["status", "--config", bad.to_str().unwrap()]);
    assert!(
        !ok && err.contains("dev.toml:5:") && err.contains("retry"),
        "{err}"
    );
}
