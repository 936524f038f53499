//! `brushcam relief --mock` writes the relief maps, 16-bit with px/mm, and says how many frames
//! the set took; with `--profile` it uses a calibration's per-light fields and says so.

use std::process::Command;

#[test]
fn relief_on_the_mock_writes_16_bit_maps() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_brushcam"))
        .args(["relief", "--mock", "--white-frames", "2", "--output"])
        .arg(dir.path())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout} {}",
        String::from_utf8_lossy(&out.stderr)
    );
    // At rest from the first frame: 1 settling + 3 still frames + the set of 10.
    assert!(stdout.contains("frames (10 in the set)"), "{stdout}");
    for f in ["albedo.png", "height.png", "normals.png", "shaded.png"] {
        let dec = png::Decoder::new(std::fs::File::open(dir.path().join(f)).unwrap());
        let r = dec.read_info().unwrap();
        assert_eq!(r.info().bit_depth, png::BitDepth::Sixteen, "{f}");
        assert_eq!(r.info().pixel_dims.unwrap().xppu, 18000, "{f}");
    }
    let meta = std::fs::read_to_string(dir.path().join("relief.toml")).unwrap();
    assert!(meta.contains("px_per_mm = 18"), "{meta}");
}

/// A second run into the same folder is refused before it captures, naming the map that is
/// there, and leaves it as it was; `--force` replaces the maps. Counts out of range are refused
/// with the range.
#[test]
fn maps_are_not_replaced_without_force_and_counts_are_bounded() {
    let dir = tempfile::tempdir().unwrap();
    let run = |extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_brushcam"))
            .args(["relief", "--mock", "--output"])
            .arg(dir.path())
            .args(extra)
            .output()
            .unwrap()
    };
    let one = ["--white-frames", "1"];
    assert!(run(&one).status.success());
    let before = std::fs::read(dir.path().join("albedo.png")).unwrap();
    let again = run(&one);
    let err = String::from_utf8_lossy(&again.stderr);
    assert!(!again.status.success());
    assert!(
        err.contains("albedo.png") && err.contains("--force"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(dir.path().join("albedo.png")).unwrap(),
        before
    );
    assert!(run(&["--white-frames", "1", "--force"]).status.success());
    for (flag, value) in [
        ("--strobed", "100000"),
        ("--strobed", "2"),
        ("--white-frames", "0"),
    ] {
        let out = run(&["--force", flag, value]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{flag} {value}");
        assert!(
            err.contains(flag) && err.contains(value),
            "{flag} {value}: {err}"
        );
    }
}

/// A headless calibration of the simulated FO323C, then a relief from its profile: no white
/// frames are taken (the set alone: 1 settling + 3 still frames + 10), the maps are written.
#[test]
fn relief_from_a_calibration_profile_uses_its_light_fields() {
    let dir = tempfile::tempdir().unwrap();
    let profile = dir.path().join("fo323c");
    let cal = Command::new(env!("CARGO_BIN_EXE_brushcam"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "calibrate",
            "--mock",
            "--snapshots",
            "4",
            "--no-activate",
            "--output",
        ])
        .arg(&profile)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&cal.stdout);
    assert!(
        cal.status.success(),
        "{text} {}",
        String::from_utf8_lossy(&cal.stderr)
    );
    assert!(text.contains("8. directional light"), "{text}");
    assert!(profile.join("light-west.png").is_file());
    let maps = dir.path().join("maps");
    let out = Command::new(env!("CARGO_BIN_EXE_brushcam"))
        .args(["relief", "--mock", "--profile"])
        .arg(&profile)
        .arg("--output")
        .arg(&maps)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout} {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("using the profile's flat fields and positions of 4 lights"),
        "{stdout}"
    );
    assert!(stdout.contains("frames (10 in the set)"), "{stdout}");
    for f in ["albedo.png", "height.png", "normals.png", "shaded.png"] {
        let dec = png::Decoder::new(std::fs::File::open(maps.join(f)).unwrap());
        assert_eq!(
            dec.read_info().unwrap().info().bit_depth,
            png::BitDepth::Sixteen
        );
    }
}
