//! `brushcam relief --mock` writes the relief maps, 16-bit with px/mm, and says how many frames
//! the set took.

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
