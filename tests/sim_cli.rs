//! `brushcam simulate` end to end: writes a readable sequence with relative truth and white frames,
//! and refuses to overwrite a non-empty folder without --force.

use std::process::Command;

use brushcam::geometry::Pose;
use brushcam::imaging::PixelFormat;
use brushcam::sequence::Sequence;

fn simulate(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_brushcam"))
        .arg("simulate")
        .args(args)
        .output()
        .expect("the brushcam binary runs")
}

#[test]
fn writes_a_sequence_and_guards_operator_data() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("seq");
    let out_s = out.to_str().unwrap();
    let args = [
        "--path",
        "figure8",
        "--camera",
        "webcam_barrel",
        "--frames",
        "4",
        "--white",
        "2",
        "--seed",
        "5",
        "--output",
        out_s,
    ];
    let run = simulate(&args);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let s = Sequence::open(&out).unwrap();
    assert_eq!((s.len(), s.white_len()), (4, 2));
    assert_eq!(s.info().pixel_format, PixelFormat::Yuv420p);
    assert!(
        s.info().lens.is_some(),
        "the barrel lens is recorded in [lens]"
    );
    let truth = s.truth().unwrap().unwrap();
    assert_eq!(truth.len(), 4);
    assert_eq!(truth[0], Pose::ORIGIN);
    assert!(s.frames().all(|f| f.is_ok()));

    // A second run into the same folder is refused and leaves the data alone.
    let before = std::fs::read(out.join("frames/000000.yuv")).unwrap();
    let again = simulate(&args);
    assert!(!again.status.success());
    let err = String::from_utf8_lossy(&again.stderr);
    assert!(
        err.contains("not empty") && err.contains("--force"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(out.join("frames/000000.yuv")).unwrap(),
        before
    );

    // With --force it replaces the frames: no stale frame survives a shorter run.
    let mut forced: Vec<&str> = args.to_vec();
    forced[5] = "2";
    forced.push("--force");
    let run = simulate(&forced);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert_eq!(Sequence::open(&out).unwrap().len(), 2);

    let bad = simulate(&[
        "--path", "loop", "--camera", "fo999", "--output", out_s, "--force",
    ]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("unknown camera \"fo999\""));
}
