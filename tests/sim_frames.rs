//! `brushcam simulate --frames` (issue 13 point 5): a path keeps its own speed whatever the frame
//! count (a 60-frame loop used to be the 400-frame loop squeezed into 60 frames, 53 px/frame,
//! and the engine lost 59 of them), and fewer than 2 frames are refused instead of writing 2.

use std::process::Command;

use brushcam::geometry::Pose;
use brushcam::sequence::Sequence;
use brushcam::sim::path;

fn simulate(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_brushcam"))
        .arg("simulate")
        .args(args)
        .output()
        .expect("the brushcam binary runs")
}

/// Mean distance between consecutive poses, px per frame (rigid motions keep it, so it is the
/// same for the relative truth as for the world path).
fn mean_step(poses: &[Pose]) -> f64 {
    let n = poses.len().saturating_sub(1).max(1);
    poses
        .windows(2)
        .map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y))
        .sum::<f64>()
        / n as f64
}

#[test]
fn a_short_loop_keeps_the_loop_speed() {
    // The reference: the default 400-frame loop, scaled to the webcam as the CLI does.
    let d = path::ClosedLoop::default();
    let k = 320.0 / 1024.0;
    let reference = path::closed_loop(&path::ClosedLoop {
        radius_x: d.radius_x * k,
        radius_y: d.radius_y * k,
        wobble_px: d.wobble_px * k,
        ..d.clone()
    });
    let want = mean_step(&reference);

    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("loop60");
    let run = simulate(&[
        "--path",
        "loop",
        "--camera",
        "webcam",
        "--frames",
        "60",
        "--no-blur",
        "--output",
        out.to_str().unwrap(),
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let s = Sequence::open(&out).unwrap();
    assert_eq!(s.len(), 60);
    let truth = s.truth().unwrap().unwrap();
    let got = mean_step(&truth);
    // The loop (wobble and all) is scaled with the frame count, so the speed is the same;
    // squeezed, the 60-frame loop moved 399/59 = 6.8 times faster.
    assert!(
        (got / want - 1.0).abs() < 0.01,
        "60-frame loop: {got:.2} px/frame, the loop's own speed {want:.2}"
    );
    // Still a closed loop.
    let (first, last) = (truth[0], truth[truth.len() - 1]);
    assert!((first.x - last.x).hypot(first.y - last.y) < 1e-6);
}

#[test]
fn fewer_than_two_frames_are_refused_and_nothing_is_written() {
    let dir = tempfile::tempdir().unwrap();
    for n in ["0", "1"] {
        let out = dir.path().join(format!("seq{n}"));
        let run = simulate(&[
            "--path",
            "loop",
            "--camera",
            "webcam",
            "--frames",
            n,
            "--output",
            out.to_str().unwrap(),
        ]);
        assert_eq!(run.status.code(), Some(2), "--frames {n}");
        let err = String::from_utf8_lossy(&run.stderr);
        assert!(err.contains("--frames") && err.contains("2.."), "{err}");
        assert!(!out.exists(), "--frames {n} wrote {}", out.display());
    }
}
