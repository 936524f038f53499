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
        // The loop's 400 frames squeezed into 60 move fast: frames are lost, which is not what
        // this test is about (the exit status for it is tested below).
        let out = brushcam()
            .args([
                "mosaic",
                "--force",
                "--max-lost",
                "60",
                "--preset",
                preset,
                "--input",
            ])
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
        // bounds about 1.5-2x. The thesis preset without motion prediction (24 px window around
        // the previous position): 0.6212 / 1.2983 px; the default measured 0.0138 / 0.053 px then.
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

/// Observed failure, reproduced: on the 60-frame loop (about 52 px a frame from the first frame
/// on) the default preset lost frame 1 and about half of the rest, and frames re-acquired
/// afterwards were reported tracked about 1000 px from the truth (28 lost, position RMSE
/// 1010 px). Fixed by registering a frame the keyframe no longer holds against the previous
/// frame (`mosaic::keyframe`).
#[test]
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

/// `brushcam mosaic` with these poses and output paths (and extra arguments).
fn mosaic(seq: &Path, poses: &Path, png: &Path, extra: &[&str]) -> std::process::Output {
    brushcam()
        .args(["mosaic", "--input"])
        .arg(seq)
        .arg("--poses")
        .arg(poses)
        .arg("--output")
        .arg(png)
        .args(extra)
        .output()
        .expect("runs")
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> Vec<(std::path::PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((p.clone(), std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

fn partials(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".partial"))
        .collect()
}

#[test]
fn no_output_is_an_input_or_the_other_output_even_with_force() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("seq");
    simulate(&seq, "stationary", 6);
    let before = snapshot(&seq);
    let good_png = tmp.path().join("m.png");
    let good_csv = tmp.path().join("p.csv");
    // --poses X --output X: refused, and X (the operator's) untouched, with or without --force.
    let x = tmp.path().join("x");
    std::fs::write(&x, b"operator's poses").unwrap();
    for force in [&[][..], &["--force"][..]] {
        let out = mosaic(&seq, &x, &x, force);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{err}");
        assert!(err.contains("same file"), "{err}");
        assert_eq!(std::fs::read(&x).unwrap(), b"operator's poses");
    }
    let x2 = tmp.path().join("new");
    let out = mosaic(&seq, &x2, &tmp.path().join("./new"), &[]);
    assert!(!out.status.success());
    assert!(!x2.exists());
    // Files of the sequence, with --force, as either output.
    for input in [
        seq.join("sequence.toml"),
        seq.join("truth.csv"),
        seq.join("frames/000005.pgm"),
    ] {
        for (poses, png) in [(&input, &good_png), (&good_csv, &input)] {
            let out = mosaic(&seq, poses, png, &["--force"]);
            let err = String::from_utf8_lossy(&out.stderr);
            assert!(!out.status.success(), "{}: {err}", input.display());
            assert!(err.contains("input"), "{err}");
            assert!(
                !String::from_utf8_lossy(&out.stdout).contains("mosaicking"),
                "refused before any work"
            );
        }
    }
    // The engine config named with --config is an input too.
    let cfg = tmp.path().join("engine.toml");
    std::fs::write(&cfg, "").unwrap();
    let out = mosaic(
        &seq,
        &good_csv,
        &cfg,
        &["--force", "--config", cfg.to_str().unwrap()],
    );
    assert!(!out.status.success());
    assert_eq!(std::fs::read(&cfg).unwrap(), b"");
    assert_eq!(snapshot(&seq), before, "the sequence is as it was");
    assert!(!good_png.exists() && !good_csv.exists());
    assert!(partials(tmp.path()).is_empty());
    // A new file inside the sequence folder is fine.
    let out = mosaic(&seq, &seq.join("poses.csv"), &seq.join("mosaic.png"), &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn a_missing_output_folder_is_named_before_the_run() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("seq");
    simulate(&seq, "stationary", 4);
    let out = mosaic(
        &seq,
        &tmp.path().join("p.csv"),
        &tmp.path().join("no/such/m.png"),
        &[],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("no/such") && err.contains("does not exist"),
        "{err}"
    );
    assert!(
        !String::from_utf8_lossy(&out.stdout).contains("mosaicking"),
        "noticed before the engine ran"
    );
    assert!(!tmp.path().join("p.csv").exists());
    assert!(partials(tmp.path()).is_empty());
}

#[test]
fn sigint_mid_run_removes_the_temporaries_and_keeps_the_old_outputs() {
    use std::io::BufRead;
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("seq");
    simulate(&seq, "speedramp", 120);
    let (poses, png) = (tmp.path().join("p.csv"), tmp.path().join("m.png"));
    std::fs::write(&poses, b"old poses").unwrap();
    std::fs::write(&png, b"old mosaic").unwrap();
    let mut child = brushcam()
        .args(["mosaic", "--force", "--input"])
        .arg(&seq)
        .arg("--poses")
        .arg(&poses)
        .arg("--output")
        .arg(&png)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Handshake: the run announces itself once its temporaries are open.
    let mut stdout = std::io::BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    loop {
        line.clear();
        assert!(
            stdout.read_line(&mut line).unwrap() > 0,
            "ended before the run"
        );
        if line.starts_with("mosaicking") {
            break;
        }
    }
    assert_eq!(partials(tmp.path()).len(), 2, "both temporaries open");
    // SAFETY: kill(2) on our own child's pid.
    let sent = unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) };
    assert_eq!(sent, 0);
    let status = child.wait().unwrap();
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert!(!status.success(), "interrupted: {status}");
    assert_eq!(status.code(), Some(130), "{err}");
    assert!(err.contains("interrupted"), "{err}");
    assert!(
        partials(tmp.path()).is_empty(),
        "{:?}",
        partials(tmp.path())
    );
    assert_eq!(std::fs::read(&poses).unwrap(), b"old poses");
    assert_eq!(std::fs::read(&png).unwrap(), b"old mosaic");
}

#[test]
fn too_many_lost_frames_is_a_failure_status_with_the_outputs_written() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("seq");
    simulate(&seq, "stationary", 6);
    for k in [1, 3] {
        std::fs::write(
            seq.join(format!("frames/00000{k}.pgm")),
            b"P5\n1024 768\n255\n",
        )
        .unwrap();
    }
    let (poses, png) = (tmp.path().join("p.csv"), tmp.path().join("m.png"));
    let out = mosaic(&seq, &poses, &png, &["--max-lost", "1"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{stdout}\n{err}");
    assert!(err.contains("more than --max-lost 1"), "{err}");
    assert!(stdout.contains("pasted at a doubtful pose"), "{stdout}");
    assert!(poses.is_file() && png.is_file(), "nothing made is lost");
    // Within the bound the same run succeeds.
    let out = mosaic(&seq, &poses, &png, &["--max-lost", "2", "--force"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn a_loop_closing_figure_only_for_a_path_that_closes() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |path: &str, frames: u32| {
        let seq = tmp.path().join(path);
        simulate(&seq, path, frames);
        let out = mosaic(
            &seq,
            &tmp.path().join(format!("{path}.csv")),
            &tmp.path().join(format!("{path}.png")),
            &["--max-lost", "1000"],
        );
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    // A camera held still ends where it began; a straight run does not.
    let still = run("stationary", 5);
    assert!(
        still.contains("position RMSE") && still.contains("loop-closing error"),
        "{still}"
    );
    let line = run("speedramp", 20);
    assert!(line.contains("position RMSE"), "{line}");
    assert!(!line.contains("loop-closing error"), "{line}");
    assert!(line.contains("does not close"), "{line}");
}

/// The simulated white target's frames as a sequence of their own, with its white frames.
fn white_target_sequence(tmp: &Path) -> std::path::PathBuf {
    let src = tmp.join("src");
    let out = brushcam()
        .args([
            "simulate",
            "--path",
            "stationary",
            "--frames",
            "2",
            "--white",
            "12",
            "--seed",
            "2",
            "--output",
        ])
        .arg(&src)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let seq = tmp.join("white_seq");
    std::fs::create_dir_all(seq.join("frames")).unwrap();
    std::fs::copy(src.join("sequence.toml"), seq.join("sequence.toml")).unwrap();
    std::fs::create_dir_all(seq.join("white")).unwrap();
    for e in std::fs::read_dir(src.join("white")).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, seq.join("white").join(p.file_name().unwrap())).unwrap();
    }
    for k in 0..2 {
        let name = format!("{:06}.pgm", k + 10);
        std::fs::copy(
            src.join("white").join(&name),
            seq.join(format!("frames/{k:06}.pgm")),
        )
        .unwrap();
    }
    seq
}

#[test]
fn the_white_target_renders_neutral_through_its_own_flat_field() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = white_target_sequence(tmp.path());
    let png = tmp.path().join("white.png");
    let out = mosaic(&seq, &tmp.path().join("p.csv"), &png, &["--max-lost", "10"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("white balance against the white target: R x"),
        "{stdout}"
    );
    let img = image::open(&png).unwrap().to_rgba8();
    let (mut sum, mut n) = ([0f64; 3], 0f64);
    for p in img.pixels().filter(|p| p[3] == 255) {
        for c in 0..3 {
            sum[c] += p[c] as f64;
        }
        n += 1.0;
    }
    assert!(n > 100_000.0, "{n} covered pixels");
    let mean = sum.map(|s| s / n);
    let grey = (mean[0] + mean[1] + mean[2]) / 3.0;
    for c in 0..3 {
        assert!(
            (mean[c] - grey).abs() <= 0.02 * grey,
            "channel {c}: {mean:?} is not neutral within 2 %"
        );
    }
    // The sensor's raw channel levels of the white differ by far more than that: the balance,
    // not the sensor, made the target neutral.
    let raw: Vec<f64> = stdout
        .split("white channel means ")
        .nth(1)
        .expect("white channel means printed")
        .split_whitespace()
        .filter_map(|t| t.trim_end_matches(')').parse::<f64>().ok())
        .take(3)
        .collect();
    assert_eq!(raw.len(), 3, "{stdout}");
    let spread =
        raw.iter().cloned().fold(f64::MIN, f64::max) / raw.iter().cloned().fold(f64::MAX, f64::min);
    assert!(spread > 1.1, "raw white {raw:?}");
}

#[test]
fn lens_none_means_no_correction_and_an_unmodelled_term_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("seq");
    simulate(&seq, "stationary", 3);
    let toml = std::fs::read_to_string(seq.join("sequence.toml")).unwrap();
    std::fs::write(
        seq.join("sequence.toml"),
        format!("{toml}\n[lens]\nmodel = \"none\"\n"),
    )
    .unwrap();
    let out = mosaic(
        &seq,
        &tmp.path().join("p.csv"),
        &tmp.path().join("m.png"),
        &[],
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!stdout.contains("lens correction from"), "{stdout}");
    std::fs::write(
        seq.join("sequence.toml"),
        format!("{toml}\n[lens]\nmodel = \"opencv_radial\"\nfx = 900.0\nfy = 900.0\ncx = 511.5\ncy = 383.5\nk1 = -0.01\nk4 = 0.003\n"),
    )
    .unwrap();
    let out = mosaic(
        &seq,
        &tmp.path().join("p2.csv"),
        &tmp.path().join("m2.png"),
        &[],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("sequence.toml") && err.contains("k4"), "{err}");
    // k3 is applied: the summary names it.
    std::fs::write(
        seq.join("sequence.toml"),
        format!("{toml}\n[lens]\nmodel = \"opencv_radial\"\nfx = 900.0\nfy = 900.0\ncx = 511.5\ncy = 383.5\nk3 = -0.02\n"),
    )
    .unwrap();
    let out = mosaic(
        &seq,
        &tmp.path().join("p3.csv"),
        &tmp.path().join("m3.png"),
        &[],
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("k3 -0.02"), "{stdout}");
}
