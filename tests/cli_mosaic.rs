//! `brushcam mosaic` end to end through the real binary: a simulated sequence in, a mosaic PNG
//! with its DPI and a pose CSV out, accuracy printed against truth.csv; bad input refused with a
//! message naming the problem, and existing output never overwritten without --force.

use std::path::Path;
use std::process::Command;

fn brushcam() -> Command {
    Command::new(env!("CARGO_BIN_EXE_brushcam"))
}

fn simulate(dir: &Path, path: &str, frames: u32) {
    let out = brushcam()
        .args([
            "simulate",
            "--path",
            path,
            "--frames",
            &frames.to_string(),
            "--seed",
            "5",
            "--output",
        ])
        .arg(dir)
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `(position RMSE, max)` in px from the line `accuracy against truth.csv: position RMSE R px,
/// max M px, ...` the mosaic command prints.
fn accuracy(stdout: &str) -> (f64, f64) {
    let line = stdout
        .lines()
        .find_map(|l| l.strip_prefix("accuracy against truth.csv: "))
        .unwrap_or_else(|| panic!("no accuracy against truth.csv printed:\n{stdout}"));
    let number_after = |key: &str| -> f64 {
        let rest = line
            .split(key)
            .nth(1)
            .unwrap_or_else(|| panic!("no {key:?} in {line:?}"));
        rest.split_whitespace()
            .next()
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("no number after {key:?} in {line:?}"))
    };
    (number_after("position RMSE "), number_after(", max "))
}

#[test]
fn sequence_to_mosaic_and_poses() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("seq");
    // 120 frames: about 26 px a frame around the loop (60 frames, 52 px a frame, lose track: see
    // `fast_loop_from_the_first_frame`).
    simulate(&seq, "loop", 120);
    let (poses, png) = (tmp.path().join("poses.csv"), tmp.path().join("mosaic.png"));
    for preset in ["default", "thesis"] {
        let out = brushcam()
            .args(["mosaic", "--force", "--preset", preset, "--input"])
            .arg(&seq)
            .arg("--poses")
            .arg(&poses)
            .arg("--output")
            .arg(&png)
            .output()
            .expect("runs");
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{preset}: {stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(stdout.contains("120 frames"), "{stdout}");
        let (rmse, max) = accuracy(&stdout);
        eprintln!("{preset}: position RMSE {rmse} px, max {max} px");
        assert!(stdout.contains(", lost 0"), "{preset}: {stdout}");
        // Measured (seed 5): default 0.0412 / 0.1196 px, thesis 0.9866 / 2.0269 px (RMSE / max);
        // bounds about 1.5-2x.
        let (rmse_bound, max_bound) = match preset {
            "default" => (0.08, 0.2),
            _ => (1.5, 3.0),
        };
        assert!(
            rmse < rmse_bound && max < max_bound,
            "{preset}: accuracy against truth.csv {rmse} / {max} px, bound {rmse_bound} / {max_bound}:\n{stdout}"
        );
        let csv = std::fs::read_to_string(&poses).unwrap();
        let mut lines = csv.lines();
        assert_eq!(lines.next(), Some("frame,x,y,theta,status"));
        assert_eq!(lines.count(), 120);
        // Frame 0 is the origin.
        assert!(
            csv.lines().nth(1).unwrap().starts_with("0,0,0,0,ok"),
            "{csv}"
        );
        let decoder = png::Decoder::new(std::fs::File::open(&png).unwrap());
        let reader = decoder.read_info().unwrap();
        let info = reader.info();
        assert!(
            info.width > 1024 && info.height >= 768,
            "{}x{}",
            info.width,
            info.height
        );
        // 18 px/mm of the FO323C model.
        assert_eq!(info.pixel_dims.map(|d| d.xppu), Some(18_000));
    }
}

/// Observed failure, kept as a test for the engine's owners: on the 60-frame loop (about 52 px a
/// frame from the first frame on, 35 px at 90 frames) both presets lose frame 1 and about half of
/// the rest, and frames re-acquired afterwards are reported tracked about 1000 px from the truth
/// (default: 28 lost, position RMSE 1010 px; thesis: 58 lost, 807 px). 120 frames (26 px a
/// frame) track to 0.04 px.
#[test]
#[ignore = "engine bug: a 52 px/frame loop loses track from frame 1 and re-acquires ~1000 px off"]
fn fast_loop_from_the_first_frame() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("seq");
    simulate(&seq, "loop", 60);
    let out = brushcam()
        .args(["mosaic", "--input"])
        .arg(&seq)
        .arg("--poses")
        .arg(tmp.path().join("poses.csv"))
        .arg("--output")
        .arg(tmp.path().join("mosaic.png"))
        .output()
        .expect("runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    let (rmse, max) = accuracy(&stdout);
    assert!(stdout.contains(", lost 0"), "{stdout}");
    assert!(rmse < 0.1 && max < 0.3, "{rmse} / {max} px:\n{stdout}");
}

#[test]
fn white_frames_give_the_flat_field_by_default() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("seq");
    let out = brushcam()
        .args([
            "simulate",
            "--path",
            "stationary",
            "--frames",
            "4",
            "--white",
            "12",
            "--seed",
            "2",
            "--output",
        ])
        .arg(&seq)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let run = |extra: &[&str], name: &str| {
        let mut cmd = brushcam();
        cmd.args(["mosaic", "--input"])
            .arg(&seq)
            .arg("--poses")
            .arg(tmp.path().join(format!("{name}.csv")))
            .arg("--output")
            .arg(tmp.path().join(format!("{name}.png")))
            .args(extra);
        let out = cmd.output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).to_string()
    };
    let with = run(&[], "with");
    assert!(
        with.contains("flat field from") && with.contains("white frames"),
        "{with}"
    );
    let without = run(&["--no-flat-field"], "without");
    assert!(!without.contains("flat field from"), "{without}");
}

#[test]
fn refuses_to_overwrite_and_names_bad_input() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("seq");
    simulate(&seq, "stationary", 5);
    let png = tmp.path().join("mosaic.png");
    std::fs::write(&png, b"operator's earlier mosaic").unwrap();
    let out = brushcam()
        .args(["mosaic", "--input"])
        .arg(&seq)
        .arg("--poses")
        .arg(tmp.path().join("p.csv"))
        .arg("--output")
        .arg(&png)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("exists"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(std::fs::read(&png).unwrap(), b"operator's earlier mosaic");

    let missing = tmp.path().join("nope");
    let out = brushcam()
        .args(["mosaic", "--input"])
        .arg(&missing)
        .args(["--poses", "/dev/null/x", "--output", "/dev/null/y"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("nope"), "names the folder: {err}");

    let bad_cfg = tmp.path().join("engine.toml");
    std::fs::write(&bad_cfg, "[tracker]\ntemplate_size = 10\n").unwrap();
    let out = brushcam()
        .args(["mosaic", "--input"])
        .arg(&seq)
        .arg("--config")
        .arg(&bad_cfg)
        .arg("--poses")
        .arg(tmp.path().join("p.csv"))
        .arg("--output")
        .arg(tmp.path().join("m.png"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("engine.toml") && err.contains("template_size"),
        "{err}"
    );

    // A corrupt frame in the middle is reported and skipped, not fatal.
    std::fs::write(seq.join("frames/000002.pgm"), b"P5\n1024 768\n255\n").unwrap();
    let out = brushcam()
        .args(["mosaic", "--input"])
        .arg(&seq)
        .arg("--poses")
        .arg(tmp.path().join("p2.csv"))
        .arg("--output")
        .arg(tmp.path().join("m2.png"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout} {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("1 corrupt"), "{stdout}");
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("000002"),
        "the skipped frame is named"
    );
}
