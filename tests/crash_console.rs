//! Console scans are crash-safe: while mosaicking, the engine thread journals every frame's pose
//! and checkpoints the covered tiles into a session folder of the sessions folder; a save writes
//! the mosaic into that folder and finishes the session. The console on start restores a scan
//! that was killed mid-way (files under `recovered/`), tells the operator, continues onto the
//! restored mosaic and journals into the same session. The end-to-end test SIGKILLs the real
//! console in tmux mid-scan (skipped, with a message, without tmux).

#[path = "support/console.rs"]
mod console_support;
use console_support::Sim;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use brushcam::console::app::App;
use brushcam::geometry::Pose;
use brushcam::mosaic::config::BlendMode;
use brushcam::mosaic::{Canvas, EngineConfig, FrameReport};
use brushcam::session::{recover, Checkpoint, ScanSession, SessionInfo, SessionOptions};

#[path = "support/tmux.rs"]
mod tmux_support;
use tmux_support::{capture, mosaic_size, start_brushcam, tmux, Pane, TmuxSession};

#[test]
fn the_console_restores_a_killed_scan_on_start() {
    let root = tempfile::tempdir().unwrap();
    let (w, h) = (320u32, 240u32);
    let config = EngineConfig::default();
    // A killed scan of the webcam's frame size: checkpointed, never finished.
    let dir = root.path().join("2024-01-01T00-00-00Z");
    let mut session = ScanSession::create(
        &dir,
        SessionInfo {
            frame_width: w,
            frame_height: h,
            tile_size: config.mosaic.tile_size,
            px_per_mm: Some(5.6),
            started: "2024-01-01T00:00:00Z".into(),
            source: "test".into(),
        },
        SessionOptions::default(),
    )
    .unwrap();
    let mut canvas = Canvas::new(config.mosaic.tile_size);
    let rgb: Vec<u8> = (0..w * h * 3).map(|i| (i % 253) as u8).collect();
    for k in 0..3 {
        let p = Pose::new(40.0 * k as f64, 10.0 * k as f64, 0.0);
        canvas.paste(&rgb, w, h, p, BlendMode::Overwrite, 0);
        session.record(k, &FrameReport::idle(k, p)).unwrap();
    }
    session.checkpoint(&mut canvas).unwrap();
    drop(session);

    let mut app = console_support::console(
        root.path().to_path_buf(),
        Sim {
            engine: config,
            ..Sim::default()
        },
    );
    app.start_engine().unwrap();
    app.settle();
    let notice = app.state.notice.clone().expect("the operator is told");
    assert!(notice.text.contains("restored killed scan"), "{notice:?}");
    assert!(app.state.unsaved, "the restored mosaic is unsaved work");
    assert!(dir.join("recovered/mosaic.png").is_file());
    assert!(dir.join("recovered/poses.csv").is_file());
    // The engine holds the restored mosaic (it starts paused, so nothing has been added).
    let export = app
        .engine()
        .unwrap()
        .export(Duration::from_secs(30))
        .unwrap();
    assert!(
        export.canvas.to_image() == canvas.to_image(),
        "restored mosaic differs"
    );
    app.shutdown();
}

/// Polls `f` every 20 ms until it gives a value, for at most `seconds`.
fn poll<T>(seconds: u64, mut f: impl FnMut() -> Option<T>) -> Option<T> {
    let deadline = Instant::now() + Duration::from_secs(seconds);
    loop {
        if let Some(v) = f() {
            return Some(v);
        }
        if Instant::now() > deadline {
            return None;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn console(root: &Path, every: Duration) -> App {
    let mut app = console_support::console(
        root.to_path_buf(),
        Sim {
            scripted: true,
            ..Sim::default()
        },
    );
    app.set_checkpoint_every(every);
    app.start_engine().unwrap();
    app.settle();
    app
}

#[test]
fn a_console_scan_is_checkpointed_as_the_engine_holds_it_and_a_save_finishes_it() {
    let root = tempfile::tempdir().unwrap();
    let mut app = console(root.path(), Duration::from_millis(50));
    assert!(app.engine().unwrap().session_dir().is_none(), "no scan yet");
    app.perform(brushcam::console::action::Action::ToggleMosaicking);
    // Mosaicking: a session opens with the first frame and checkpoints come every 50 ms.
    let dir = poll(60, || {
        app.tick(Instant::now());
        let dir = app.engine().unwrap().session_dir()?;
        let c = Checkpoint::load(&dir).ok()??;
        (c.generation >= 3 && c.frames >= 20).then_some(dir)
    })
    .expect("checkpoints of a console scan");
    assert!(dir.starts_with(root.path()));
    // Paused, the next checkpoint covers every processed frame; it is the engine's mosaic.
    app.perform(brushcam::console::action::Action::ToggleMosaicking);
    let engine = app.engine().unwrap();
    let export = engine.export(Duration::from_secs(30)).unwrap();
    assert_eq!(export.session.as_deref(), Some(dir.as_path()));
    let processed = export.poses.len() as u64;
    poll(60, || {
        let c = Checkpoint::load(&dir).ok()??;
        (c.frames == processed).then_some(())
    })
    .expect("a checkpoint of every processed frame");
    let r = recover(&dir).unwrap();
    assert!(!r.finished, "still scanning: not finished");
    assert!(
        r.canvas.to_image() == export.canvas.to_image(),
        "checkpointed mosaic differs"
    );
    assert_eq!(r.poses.len(), export.poses.len());
    for (row, (seq, pose, status)) in r.poses.iter().zip(&export.poses) {
        assert_eq!((row.sequence, row.pose, row.status), (*seq, *pose, *status));
    }
    assert!(app.engine().unwrap().stats().checkpoints >= 3);
    assert_eq!(app.engine().unwrap().stats().session_errors, 0);

    // A save writes beside the session and finishes it.
    let saved = app.save().unwrap();
    assert_eq!(saved.dir, dir);
    for f in [
        "mosaic.png",
        "poses.csv",
        "settings.toml",
        "session.toml",
        "poses.journal",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    poll(60, || dir.join("finished").is_file().then_some(())).expect("session finished");
    assert!(app.engine().unwrap().session_dir().is_none());
    let r = recover(&dir).unwrap();
    assert!(r.canvas.to_image() == export.canvas.to_image());
    app.shutdown();
    assert!(brushcam::session::unfinished_sessions(root.path()).is_empty());
}

#[test]
fn a_save_that_fails_leaves_the_session_unfinished_for_the_next_start() {
    let root = tempfile::tempdir().unwrap();
    let mut app = console(root.path(), Duration::from_millis(50));
    app.perform(brushcam::console::action::Action::ToggleMosaicking);
    let dir = poll(60, || {
        app.tick(Instant::now());
        let dir = app.engine().unwrap().session_dir()?;
        let c = Checkpoint::load(&dir).ok()??;
        (c.generation >= 1).then_some(dir)
    })
    .expect("a checkpointed console scan");
    app.perform(brushcam::console::action::Action::ToggleMosaicking);
    // The mosaic cannot be written: a folder stands where the file goes.
    std::fs::create_dir(dir.join("mosaic.png")).unwrap();
    assert!(app.save().is_err(), "the save fails");
    app.shutdown();
    assert!(
        !dir.join("finished").exists(),
        "a failed save finishes nothing"
    );
    assert!(
        brushcam::session::unfinished_sessions(root.path()).contains(&dir),
        "the next start restores it"
    );
    let r = recover(&dir).unwrap();
    assert!(!r.finished && r.canvas.tile_count() > 0);
}

// ---- the real console in tmux, killed mid-scan ----------------------------------------------

/// Starts the console in a detached tmux session; the pane's process is the console.
fn start_console(name: &str, sessions: &Path, log: &Path) -> TmuxSession {
    let args = format!(
        "console --mock-camera webcam --scripted --colors 256 --sessions {} --log-file {} --checkpoint-every 0.2",
        sessions.display(),
        log.display()
    );
    start_brushcam(name, &args, Pane::Exec)
}

fn session_dirs(root: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(root)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.join("session.toml").is_file())
        .collect();
    v.sort();
    v
}

/// The mosaic a checkpoint names, read tile file by tile file.
fn checkpointed_mosaic(dir: &Path, c: &Checkpoint, tile_size: usize) -> Canvas {
    let mut canvas = Canvas::new(tile_size as u32);
    for &[x, y, g] in &c.tiles {
        let path = dir.join("tiles").join(format!("{x}_{y}.{g}.tile"));
        let bytes = std::fs::read(&path).unwrap();
        let tile =
            brushcam::session::checkpoint::decode_tile(&bytes, (x, y), tile_size, &path).unwrap();
        assert!(canvas.insert_tile((x, y), tile));
    }
    canvas
}

#[test]
fn sigkill_of_the_console_mid_scan_then_recover_and_restart_restore_the_checkpoint() {
    // A test that cannot run must not pass: scripts/test.sh installs tmux.
    assert!(
        tmux(&["-V"]).is_some(),
        "tmux is not installed: the console SIGKILL test needs it (apt-get install tmux)"
    );
    let tmp = tempfile::tempdir().unwrap();
    let sessions = tmp.path().join("sessions");
    let name = format!("brushcam-crash-{}", std::process::id());
    let guard = start_console(&name, &sessions, &tmp.path().join("console.log"));
    poll(30, || capture(&name).contains("mosaic empty").then_some(()))
        .unwrap_or_else(|| panic!("console did not come up:\n{}", capture(&name)));
    tmux(&["send-keys", "-t", &name, "Space"]).unwrap();
    let dir = poll(90, || {
        let dir = session_dirs(&sessions).pop()?;
        let c = Checkpoint::load(&dir).ok()??;
        (c.generation >= 3).then_some(dir)
    })
    .unwrap_or_else(|| panic!("no checkpoints while mosaicking:\n{}", capture(&name)));
    let pid = tmux(&["display-message", "-p", "-t", &name, "#{pane_pid}"])
        .unwrap()
        .trim()
        .to_string();
    let killed = Command::new("kill").args(["-KILL", &pid]).status().unwrap();
    assert!(killed.success());
    poll(30, || {
        tmux(&["has-session", "-t", &name]).is_none().then_some(())
    })
    .expect("the killed console's pane closes");
    drop(guard);

    // What had been committed when the process died.
    assert!(!dir.join("finished").exists(), "killed, not finished");
    let checkpoint = Checkpoint::load(&dir).unwrap().unwrap();
    let info = brushcam::session::recover::load_info(&dir).unwrap();
    let expected = checkpointed_mosaic(&dir, &checkpoint, info.tile_size as usize);
    assert!(checkpoint.frames > 0 && expected.covered_pixels() > 0);

    let out = Command::new(env!("CARGO_BIN_EXE_brushcam"))
        .args(["--log", "warn", "recover"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("killed scan"));
    let png = image::open(dir.join("recovered/mosaic.png"))
        .unwrap()
        .to_rgba8();
    let (rgb, mask, _) = expected.to_image().unwrap();
    assert_eq!(png.dimensions(), rgb.dimensions());
    for ((g, r), m) in png.pixels().zip(rgb.pixels()).zip(mask.pixels()) {
        assert_eq!(g[3], m[0], "coverage differs");
        if m[0] != 0 {
            assert_eq!(&g.0[..3], &r.0[..], "pixel differs");
        }
    }
    // Every checkpointed frame's pose is in the journal, the checkpoint's last one among them.
    let r = recover(&dir).unwrap();
    assert!(r.poses.len() as u64 >= checkpoint.frames);
    let last = &r.poses[checkpoint.frames as usize - 1];
    assert_eq!(Some((last.sequence, last.pose)), checkpoint.last());

    eprintln!(
        "killed at checkpoint {} ({} frames, {} tiles, {} journalled); recovered {}x{}",
        checkpoint.generation,
        checkpoint.frames,
        checkpoint.tiles.len(),
        r.poses.len(),
        png.width(),
        png.height()
    );
    // The console on restart restores the same mosaic, goes on in the same session, saves there.
    let name2 = format!("{name}-2");
    let _guard2 = start_console(&name2, &sessions, &tmp.path().join("console2.log"));
    let shown = poll(30, || mosaic_size(&capture(&name2)))
        .unwrap_or_else(|| panic!("restored mosaic not shown:\n{}", capture(&name2)));
    let (pw, ph) = png.dimensions();
    let near = |a: u32, b: u32| (a as i64 - b as i64).unsigned_abs() <= 2 + b as u64 / 50;
    assert!(
        near(shown.0, pw) && near(shown.1, ph),
        "console shows {shown:?}, recovered {pw}x{ph}"
    );
    tmux(&["send-keys", "-t", &name2, "Space"]).unwrap();
    poll(90, || {
        let c = Checkpoint::load(&dir).ok()??;
        (c.generation > checkpoint.generation && c.frames > r.poses.len() as u64).then_some(())
    })
    .unwrap_or_else(|| {
        panic!(
            "the restored scan is not checkpointed on:\n{}",
            capture(&name2)
        )
    });
    assert_eq!(
        session_dirs(&sessions),
        vec![dir.clone()],
        "no second session"
    );
    tmux(&["send-keys", "-t", &name2, "s"]).unwrap();
    poll(60, || dir.join("finished").is_file().then_some(()))
        .unwrap_or_else(|| panic!("save did not finish the session:\n{}", capture(&name2)));
    assert!(dir.join("mosaic.png").is_file());
    let saved = image::open(dir.join("mosaic.png")).unwrap();
    assert!(
        saved.width() >= pw && saved.height() >= ph,
        "the saved mosaic holds the restored one"
    );
}
