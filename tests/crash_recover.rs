//! Crash safety: the real `brushcam` binary runs a long scripted scan with a crash-safe session,
//! is killed with SIGKILL once checkpoints exist, and `brushcam recover` rebuilds a mosaic equal,
//! pixel for pixel, to the mosaic a fresh in-process run has after the checkpoint's frame count.
//! Plus recovery from a checkpoint interrupted half-way and from a torn journal, in-process, and
//! best-effort recovery of damaged sessions: every intact tile and pose back, each loss named,
//! the exit status non-zero when anything was lost.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use brushcam::geometry::Pose;
use brushcam::mosaic::config::BlendMode;
use brushcam::mosaic::{Canvas, FrameReport, TrackStatus};
use brushcam::script::{parse, RunOptions, Runner};
use brushcam::session::{recover, Checkpoint, ScanSession, SessionInfo, SessionOptions};

fn scan_script(session: &Path, frames: u64) -> String {
    format!(
        "connect mock webcam seed 5\nmove path line 2.5 0.7\nscan start session \"{}\" checkpoint 0.2\nwait frames {frames}\n",
        session.display()
    )
}

/// Same pixels where covered, same coverage: `png` is the RGBA the recovery wrote.
fn assert_same_mosaic(canvas: &Canvas, png: &Path) {
    let (rgb, mask, _) = canvas.to_image().expect("reference mosaic is not empty");
    let got = image::open(png)
        .expect("recovered mosaic decodes")
        .to_rgba8();
    assert_eq!(got.dimensions(), rgb.dimensions(), "mosaic size");
    let mut covered = 0u64;
    for ((g, r), m) in got.pixels().zip(rgb.pixels()).zip(mask.pixels()) {
        assert_eq!(g[3], m[0], "coverage differs");
        if m[0] != 0 {
            assert_eq!(&g.0[..3], &r.0[..], "pixel differs");
            covered += 1;
        }
    }
    assert_eq!(covered, canvas.covered_pixels());
}

#[test]
fn sigkill_mid_scan_then_recover_matches_the_checkpoint() {
    let tmp = tempfile::tempdir().unwrap();
    let session = tmp.path().join("session");
    let script = tmp.path().join("long_scan.bscr");
    std::fs::write(&script, scan_script(&session, 1_000_000)).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_brushcam"))
        .args(["--log", "warn", "script"])
        .arg(&script)
        .arg("--out")
        .arg(tmp.path())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("brushcam starts");
    // Wait (bounded) until at least three checkpoints have been committed.
    let mut generation = 0;
    for _ in 0..1200 {
        if let Ok(Some(c)) = Checkpoint::load(&session) {
            generation = c.generation;
            if generation >= 3 {
                break;
            }
        }
        if let Ok(Some(status)) = child.try_wait() {
            panic!("brushcam ended before it was killed: {status}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    child.kill().expect("SIGKILL");
    let status = child.wait().unwrap();
    assert!(!status.success(), "killed, not finished: {status}");
    assert!(generation >= 3, "only {generation} checkpoints in time");
    assert!(!session.join("finished").exists());

    let out = Command::new(env!("CARGO_BIN_EXE_brushcam"))
        .args(["--log", "warn", "recover"])
        .arg(&session)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("killed scan"), "{stdout}");
    let checkpoint = Checkpoint::load(&session).unwrap().unwrap();
    let frames = checkpoint.frames;
    assert!(frames > 0);

    // Reference: the same scan, in-process, frozen after the checkpoint's frame count.
    let reference_dir = tmp.path().join("reference");
    let text = scan_script(&reference_dir, frames);
    let parsed = parse(&text, Path::new("reference.bscr")).unwrap();
    let mut runner = Runner::new(RunOptions {
        work_dir: tmp.path().to_path_buf(),
        stop_scan_after: Some(frames),
        ..RunOptions::default()
    });
    let report = runner.run(&parsed, &mut |_| {});
    assert!(report.passed(), "{report:?}");
    assert_same_mosaic(
        runner.canvas().unwrap(),
        &session.join("recovered/mosaic.png"),
    );

    // Every pose up to the checkpoint was journalled, bit for bit.
    let recovered = recover(&session).unwrap();
    assert!(recovered.poses.len() as u64 >= frames);
    for (row, (seq, pose, status)) in recovered.poses.iter().zip(runner.scan_poses()) {
        assert_eq!((row.sequence, row.pose, row.status), (*seq, *pose, *status));
    }
    let csv = std::fs::read_to_string(session.join("recovered/poses.csv")).unwrap();
    assert_eq!(csv.lines().count(), recovered.poses.len() + 1);
}

fn frame(w: usize, h: usize, seed: u32) -> Vec<u8> {
    let mut s = seed;
    (0..w * h * 3)
        .map(|_| {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            (s >> 24) as u8
        })
        .collect()
}

fn report(pose: Pose) -> FrameReport {
    FrameReport::idle(0, pose)
}

fn info() -> SessionInfo {
    SessionInfo {
        frame_width: 40,
        frame_height: 30,
        tile_size: 16,
        px_per_mm: Some(5.6),
        started: "2024-01-01T00:00:00Z".into(),
        source: "test".into(),
    }
}

#[test]
fn a_checkpoint_killed_half_way_leaves_the_previous_one_whole() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("s");
    let mut session = ScanSession::create(&dir, info(), SessionOptions::default()).unwrap();
    let mut canvas = Canvas::new(16);
    for k in 0..5 {
        let p = Pose::new(7.0 * k as f64, 3.0 * k as f64, 0.0);
        canvas.paste(&frame(40, 30, k), 40, 30, p, BlendMode::Overwrite, 0);
        session.record(k as u64, &report(p)).unwrap();
    }
    session.checkpoint(&mut canvas).unwrap();
    let committed = canvas.clone();
    // More frames, then a checkpoint that dies after writing some new tiles but before its
    // manifest: simulated by writing the next generation's files by hand.
    for k in 5..9 {
        let p = Pose::new(7.0 * k as f64, 3.0 * k as f64, 0.1);
        canvas.paste(&frame(40, 30, k), 40, 30, p, BlendMode::Overwrite, 0);
        session.record(k as u64, &report(p)).unwrap();
    }
    let size = canvas.tile_size();
    for (&key, tile) in canvas.tiles().filter(|(_, t)| t.dirty).take(3) {
        let bytes = brushcam::session::checkpoint::encode_tile(key, 2, size, tile);
        let path = dir
            .join("tiles")
            .join(format!("{}_{}.2.tile", key.0, key.1));
        std::fs::write(path, bytes).unwrap();
    }
    std::fs::write(dir.join("checkpoint.toml.partial"), "generation = 2\nfra").unwrap();
    drop(session);
    let r = recover(&dir).unwrap();
    assert_eq!(r.checkpoint.as_ref().unwrap().generation, 1);
    assert_eq!(r.checkpoint.as_ref().unwrap().frames, 5);
    assert_eq!(r.canvas.to_image(), committed.to_image());
    assert_eq!(r.poses.len(), 9, "the journal holds every frame");
    assert_eq!(r.frames_after_checkpoint(), 4);
    assert!(!r.finished);
}

#[test]
fn a_torn_journal_row_is_dropped_and_the_session_resumes() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("s");
    let mut session = ScanSession::create(
        &dir,
        info(),
        SessionOptions {
            fsync_every: 1,
            ..SessionOptions::default()
        },
    )
    .unwrap();
    let mut canvas = Canvas::new(16);
    for k in 0..4 {
        let p = Pose::new(5.0 * k as f64, 0.0, 0.0);
        canvas.paste(&frame(40, 30, k), 40, 30, p, BlendMode::Overwrite, 0);
        session.record(k as u64, &report(p)).unwrap();
    }
    session.checkpoint(&mut canvas).unwrap();
    drop(session);
    let journal = dir.join("poses.journal");
    let mut bytes = std::fs::read(&journal).unwrap();
    bytes.extend_from_slice(b"4,20.0,0.");
    std::fs::write(&journal, bytes).unwrap();
    let r = recover(&dir).unwrap();
    assert!(r.torn_tail);
    assert_eq!(r.poses.len(), 4);
    assert_eq!(r.last_pose(), Some(Pose::new(15.0, 0.0, 0.0)));
    // Resuming appends after the last whole row and builds on the recovered checkpoint.
    let mut canvas = r.canvas.clone();
    let mut resumed = ScanSession::resume(&dir, &r, SessionOptions::default()).unwrap();
    let p = Pose::new(30.0, 0.0, 0.0);
    canvas.paste(&frame(40, 30, 9), 40, 30, p, BlendMode::Overwrite, 0);
    resumed.record(4, &report(p)).unwrap();
    let stats = resumed.finish(&mut canvas).unwrap();
    assert_eq!(stats.generation, 2);
    assert!(
        stats.tiles_written < stats.tiles_total,
        "only the new frame's tiles are rewritten"
    );
    let again = recover(&dir).unwrap();
    assert!(again.finished && !again.torn_tail);
    assert_eq!(again.poses.len(), 5);
    assert_eq!(again.poses[4].status, TrackStatus::Ok);
    assert_eq!(again.canvas.to_image(), canvas.to_image());
    // Superseded tile files are gone: one file per tile.
    let files = std::fs::read_dir(dir.join("tiles")).unwrap().count();
    assert_eq!(files, again.canvas.tile_count());
}

fn brushcam_recover(dir: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_brushcam"))
        .args(["--log", "warn", "recover"])
        .arg(dir)
        .output()
        .unwrap()
}

/// A checkpointed session of a few frames spread over several tiles.
fn several_tiles(dir: &Path) -> Canvas {
    let mut session = ScanSession::create(dir, info(), SessionOptions::default()).unwrap();
    let mut canvas = Canvas::new(16);
    for k in 0..6 {
        let p = Pose::new(9.0 * k as f64, 5.0 * k as f64, 0.0);
        canvas.paste(&frame(40, 30, k), 40, 30, p, BlendMode::Overwrite, 0);
        session.record(k as u64, &report(p)).unwrap();
    }
    session.checkpoint(&mut canvas).unwrap();
    assert!(canvas.tile_count() >= 6);
    canvas
}

#[test]
fn a_folder_that_is_no_session_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let e = recover(tmp.path()).unwrap_err();
    assert!(e.to_string().contains("not a scan session"), "{e}");
    let dir = tmp.path().join("s");
    let _ = several_tiles(&dir);
    assert!(ScanSession::create(&dir, info(), SessionOptions::default()).is_err());
}

#[test]
fn one_flipped_byte_in_one_tile_costs_that_tile_only_and_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("s");
    let canvas = several_tiles(&dir);
    let tile = std::fs::read_dir(dir.join("tiles"))
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    let mut bytes = std::fs::read(&tile).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0x10;
    std::fs::write(&tile, &bytes).unwrap();
    let r = recover(&dir).unwrap();
    assert_eq!(r.canvas.tile_count(), canvas.tile_count() - 1);
    assert_eq!(r.poses.len(), 6, "every pose recovered");
    assert_eq!(r.damaged.len(), 1, "{:?}", r.damaged);
    assert_eq!(r.damaged[0].path, tile);
    assert!(
        r.damaged[0].message.contains("checksum"),
        "{}",
        r.damaged[0]
    );
    assert!(!r.is_complete());
    // Every intact tile is the checkpointed one.
    for (key, t) in r.canvas.tiles() {
        let orig = canvas.tiles().find(|(k, _)| *k == key).unwrap().1;
        assert_eq!((&t.rgb, &t.covered), (&orig.rgb, &orig.covered));
    }
    // The binary writes what it recovered, names the loss and says so in its exit status.
    let out = brushcam_recover(&dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&tile.display().to_string()) && err.contains("checksum"),
        "{err}"
    );
    assert!(dir.join("recovered/mosaic.png").is_file());
    let csv = std::fs::read_to_string(dir.join("recovered/poses.csv")).unwrap();
    assert_eq!(csv.lines().count(), 7);
}

#[test]
fn a_tile_key_far_out_in_a_damaged_manifest_is_named_not_allocated() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("s");
    let canvas = several_tiles(&dir);
    let manifest = dir.join("checkpoint.toml");
    let text = std::fs::read_to_string(&manifest).unwrap();
    // A tile key of 100000 spans a 1.6-million-pixel-wide mosaic, petabytes as an image.
    let text = text.replacen("tiles = [", "tiles = [[100000, 100000, 1], ", 1);
    assert!(text.contains("100000"), "{text}");
    std::fs::write(&manifest, text).unwrap();
    let r = recover(&dir).unwrap();
    assert_eq!(r.canvas.tile_count(), canvas.tile_count());
    assert_eq!(r.damaged.len(), 1, "{:?}", r.damaged);
    assert!(r.damaged[0].message.contains("100000"), "{}", r.damaged[0]);
    let out = brushcam_recover(&dir);
    assert_eq!(out.status.code(), Some(2));
    let png = image::open(dir.join("recovered/mosaic.png")).unwrap();
    let (rgb, _, _) = canvas.to_image().unwrap();
    assert_eq!((png.width(), png.height()), rgb.dimensions());
}

#[test]
fn an_unreadable_manifest_falls_back_to_the_newest_tile_files() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("s");
    let canvas = several_tiles(&dir);
    std::fs::write(
        dir.join("checkpoint.toml"),
        "generation = 1\nframes = 1\ncolour = 3\n",
    )
    .unwrap();
    let r = recover(&dir).unwrap();
    assert_eq!(r.damaged.len(), 1, "{:?}", r.damaged);
    assert!(r.damaged[0].message.contains("line 3"), "{}", r.damaged[0]);
    assert!(
        r.canvas.to_image() == canvas.to_image(),
        "tiles from tiles/"
    );
    assert_eq!(r.poses.len(), 6);
}

#[test]
fn a_missing_journal_is_a_loss_not_zero_poses() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("s");
    let canvas = several_tiles(&dir);
    std::fs::remove_file(dir.join("poses.journal")).unwrap();
    let r = recover(&dir).unwrap();
    assert!(
        r.canvas.to_image() == canvas.to_image(),
        "the mosaic is intact"
    );
    assert_eq!(r.damaged.len(), 1, "{:?}", r.damaged);
    assert!(r.damaged[0].path.ends_with("poses.journal"));
    let out = brushcam_recover(&dir);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("poses.journal") && err.contains("no poses"),
        "{err}"
    );
}

#[test]
fn a_damaged_journal_row_costs_that_pose_only() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("s");
    let _ = several_tiles(&dir);
    let journal = dir.join("poses.journal");
    let text = std::fs::read_to_string(&journal).unwrap();
    let damaged: String = text
        .lines()
        .enumerate()
        .map(|(k, l)| if k == 2 { l.replace(',', ";") } else { l.to_string() } + "\n")
        .collect();
    std::fs::write(&journal, damaged).unwrap();
    let r = recover(&dir).unwrap();
    assert_eq!(r.poses.len(), 5);
    assert_eq!(r.pose_frames, vec![0, 1, 3, 4, 5]);
    assert_eq!(r.journalled, 6);
    assert!(r.damaged[0].message.contains("line 3"), "{}", r.damaged[0]);
    let out = brushcam_recover(&dir);
    assert_eq!(out.status.code(), Some(2));
    let csv = std::fs::read_to_string(dir.join("recovered/poses.csv")).unwrap();
    let frames: Vec<&str> = csv.lines().skip(1).map(|l| &l[..1]).collect();
    assert_eq!(
        frames,
        ["0", "1", "3", "4", "5"],
        "frame numbers keep the gap"
    );
}

#[test]
fn an_intact_session_recovers_with_success() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("s");
    let _ = several_tiles(&dir);
    let r = recover(&dir).unwrap();
    assert!(r.is_complete(), "{:?}", r.damaged);
    let out = brushcam_recover(&dir);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
