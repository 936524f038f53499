//! `brushcam mosaic --refine` end to end through the real binary on a short simulated closed
//! loop: the pose graph over the run's keyframes lowers the position error and closes the loop,
//! both for the thesis' method (own keyframes by footprint overlap, frame-to-frame drift) and for
//! the keyframe method with live loop closure switched off (the engine's keyframes); the refined
//! pose CSV and mosaic are written.

use std::path::Path;
use std::process::Command;

fn brushcam() -> Command {
    Command::new(env!("CARGO_BIN_EXE_brushcam"))
}

/// Figures of the "refined against truth.csv" line: (RMSE before, after, final error before,
/// after).
fn refined_figures(stdout: &str) -> (f64, f64, f64, f64) {
    let line = stdout
        .lines()
        .find(|l| l.starts_with("refined against truth.csv"))
        .unwrap_or_else(|| panic!("no refined accuracy line: {stdout}"));
    let pair = |key: &str| -> (f64, f64) {
        let rest = &line[line.find(key).unwrap_or_else(|| panic!("{key}: {line}")) + key.len()..];
        let mut it = rest.split_whitespace();
        let a: f64 = it.next().unwrap().parse().unwrap();
        assert_eq!(it.next(), Some("->"), "{line}");
        let b: f64 = it.next().unwrap().parse().unwrap();
        (a, b)
    };
    let (rb, ra) = pair("position RMSE ");
    let (fb, fa) = pair("loop-closing error ");
    (rb, ra, fb, fa)
}

fn mosaic(seq: &Path, out: &Path, name: &str, extra: &[&str]) -> String {
    let output = brushcam()
        .args(["mosaic", "--force", "--refine", "--input"])
        .arg(seq)
        .arg("--poses")
        .arg(out.join(format!("{name}.csv")))
        .arg("--output")
        .arg(out.join(format!("{name}.png")))
        .args(extra)
        .output()
        .expect("runs");
    let stdout = String::from_utf8_lossy(&output.stdout).to_string();
    assert!(
        output.status.success(),
        "{name}: {stdout}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    stdout
}

#[test]
fn refine_closes_the_loop() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("loop");
    let frames = 160;
    let out = brushcam()
        .args([
            "simulate",
            "--path",
            "loop",
            "--frames",
            &frames.to_string(),
            "--seed",
            "7",
            "--output",
        ])
        .arg(&seq)
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let thesis = mosaic(&seq, tmp.path(), "thesis", &["--preset", "thesis"]);
    eprintln!("{thesis}");
    assert!(thesis.contains("refinement: "), "{thesis}");
    let (rb, ra, fb, fa) = refined_figures(&thesis);
    // Measured (seed 7): RMSE 0.98 -> 0.13 px, loop-closing error 1.38 -> 0.0007 px; with the
    // preset's search around the previous position (no prediction): 0.58 -> 0.18 px, 1.11 ->
    // 0.0008 px.
    assert!(ra <= rb, "thesis RMSE {rb} -> {ra}");
    assert!(ra < 0.6 * rb, "thesis RMSE {rb} -> {ra}");
    assert!(fa * 10.0 < fb, "thesis loop-closing error {fb} -> {fa}");
    let csv = std::fs::read_to_string(tmp.path().join("thesis.csv")).unwrap();
    assert_eq!(csv.lines().count(), frames + 1);
    assert!(
        csv.lines().nth(1).unwrap().starts_with("0,0,0,0,ok"),
        "{csv}"
    );
    let png = png::Decoder::new(std::fs::File::open(tmp.path().join("thesis.png")).unwrap());
    let info = png.read_info().unwrap().info().clone();
    assert!(info.width > 1024 && info.height > 768);

    // The keyframe method without live loop closure: its drift is small already, refinement
    // still lowers it (measured before relocalisation: RMSE 0.105 -> 0.027 px, loop-closing error
    // 0.173 -> 0.021 px; now the run itself is at 0.017 / 0.017 px).
    let cfg = tmp.path().join("open.toml");
    std::fs::write(&cfg, "[keyframes]\nloop_every = 0\n").unwrap();
    let open = mosaic(
        &seq,
        tmp.path(),
        "open",
        &["--config", cfg.to_str().unwrap()],
    );
    eprintln!("{open}");
    let (rb, ra, fb, fa) = refined_figures(&open);
    // With relocalisation's keyframe links the run itself is at 0.017 px and the refinement
    // holds it there (measured 0.0172 -> 0.0186 px): bounded absolutely, not by the run.
    assert!(ra <= rb.max(0.03), "keyframe RMSE {rb} -> {ra}");
    // Measured 0.0166 -> 0.0107 px: the run already closes the loop; the refinement keeps it.
    assert!(
        fa <= fb.max(0.03),
        "keyframe loop-closing error {fb} -> {fa}"
    );
}

#[test]
fn refine_keeps_a_stationary_run_still() {
    // A camera held still: the first and the last frame are the keyframes (the last one pins
    // the end of the chained track); refinement keeps the origin and changes nothing measurable.
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("still");
    let out = brushcam()
        .args([
            "simulate",
            "--path",
            "stationary",
            "--frames",
            "6",
            "--seed",
            "3",
            "--output",
        ])
        .arg(&seq)
        .output()
        .unwrap();
    assert!(out.status.success());
    let stdout = mosaic(&seq, tmp.path(), "still", &["--preset", "thesis"]);
    let (_, ra, _, fa) = refined_figures(&stdout);
    assert!(ra < 0.05 && fa < 0.05, "{stdout}");
    assert!(
        stdout.contains("2 keyframes of 6 frames, 1 overlapping pairs, 1 edges"),
        "{stdout}"
    );
}
