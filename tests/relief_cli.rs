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
