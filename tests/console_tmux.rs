//! End to end: the real `brushcam console` binary in a tmux pane on the simulated devices. Start
//! mosaicking, watch the preview grow and the frame rate show, save, find the saved files, quit
//! through the unsaved-mosaic question. Skips (with a message) when tmux is not installed.

use std::path::Path;
use std::time::Duration;

#[path = "support/tmux.rs"]
mod tmux_support;
use tmux_support::{capture, mosaic_size, tmux, TmuxSession};

/// Polls the pane until `pred` holds: at most `tries` captures, 100 ms apart.
fn wait_for(name: &str, tries: usize, pred: impl Fn(&str) -> bool) -> Option<String> {
    for _ in 0..tries {
        let text = capture(name);
        if pred(&text) {
            return Some(text);
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    None
}

/// The engine rate from `fps capture 9.9 engine 3.0 preview ...`.
fn engine_fps(text: &str) -> Option<f64> {
    let i = text.find("engine ")? + 7;
    text[i..].split_whitespace().next()?.parse().ok()
}

fn saved_files(root: &Path) -> Vec<String> {
    let mut v = Vec::new();
    for d in std::fs::read_dir(root).into_iter().flatten().flatten() {
        for f in std::fs::read_dir(d.path()).into_iter().flatten().flatten() {
            v.push(f.file_name().to_string_lossy().into_owned());
        }
    }
    v.sort();
    v
}

#[test]
fn console_in_tmux_mosaics_saves_and_quits() {
    // A test that cannot run must not pass: scripts/test.sh installs tmux.
    assert!(
        tmux(&["-V"]).is_some(),
        "tmux is not installed: the end-to-end console test needs it (apt-get install tmux)"
    );
    let dir = tempfile::tempdir().unwrap();
    let sessions = dir.path().join("sessions");
    let name = format!("brushcam-e2e-{}", std::process::id());
    let cmd = format!(
        "{} console --mock-camera webcam --scripted --colors 256 --sessions {} --log-file {}",
        env!("CARGO_BIN_EXE_brushcam"),
        sessions.display(),
        dir.path().join("console.log").display()
    );
    tmux(&[
        "new-session",
        "-d",
        "-s",
        &name,
        "-x",
        "120",
        "-y",
        "40",
        &cmd,
    ])
    .expect("tmux session");
    let _guard = TmuxSession(name.clone());

    let first = wait_for(&name, 200, |t| t.contains("mosaic empty"));
    assert!(
        first.is_some(),
        "console did not come up:\n{}",
        capture(&name)
    );
    // `--preview auto` (the default) does not query inside tmux (a detached one answers nothing and
    // the query's reader would hold stdin), so half-blocks, and the keys below reach the console.
    assert!(
        first
            .as_deref()
            .is_some_and(|t| t.contains("b: half-blocks")),
        "{}",
        capture(&name)
    );
    tmux(&["send-keys", "-t", &name, "Space"]).unwrap();
    let started = wait_for(&name, 300, |t| {
        t.contains("MOSAICKING")
            && mosaic_size(t).is_some()
            && engine_fps(t).is_some_and(|f| f > 0.0)
    })
    .unwrap_or_else(|| panic!("no mosaic or frame rate:\n{}", capture(&name)));
    let (w0, h0) = mosaic_size(&started).unwrap();
    let grown = wait_for(&name, 300, |t| {
        mosaic_size(t).is_some_and(|(w, h)| w as u64 * h as u64 > w0 as u64 * h0 as u64)
    });
    assert!(
        grown.is_some(),
        "the mosaic did not grow from {w0}x{h0}:\n{}",
        capture(&name)
    );
    assert!(grown.unwrap().contains('▀'), "no half-block preview");

    tmux(&["send-keys", "-t", &name, "s"]).unwrap();
    let saved = wait_for(&name, 200, |t| {
        t.contains("saved ") && t.contains("poses to")
    });
    assert!(saved.is_some(), "no save message:\n{}", capture(&name));
    // One save; the folders also hold the scans' crash-safe sessions (journal, tiles).
    let files = saved_files(&sessions);
    for f in ["mosaic.png", "poses.csv", "settings.toml"] {
        assert_eq!(files.iter().filter(|n| *n == f).count(), 1, "{files:?}");
    }

    // Still mosaicking, so the mosaic is unsaved again by now or soon: quit asks, `y` discards.
    tmux(&["send-keys", "-t", &name, "q"]).unwrap();
    let asked = wait_for(&name, 100, |t| {
        t.contains("Quit?") || !t.contains("Tracking")
    });
    assert!(asked.is_some(), "{}", capture(&name));
    if asked.unwrap().contains("Quit?") {
        tmux(&["send-keys", "-t", &name, "y"]).unwrap();
    }
    let mut gone = false;
    for _ in 0..100 {
        if tmux(&["has-session", "-t", &name]).is_none() {
            gone = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(gone, "console did not exit:\n{}", capture(&name));
}
