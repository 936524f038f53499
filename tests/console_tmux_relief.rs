//! End to end: the real `brushcam console` on the simulated FO323C over the relief sheet, in a
//! tmux pane: `d` opens the relief capture, which asks for the white target (no calibration
//! profile in this data folder), `w` takes it, the resting scanner's first set is taken, the
//! terminal's bell rings (tmux's bell flag) and the set is saved as `relief-1/` and shown; a
//! move with the steering keys and a rest gives `relief-2/`, a strobed run while moving
//! `relief-3/`; Esc closes, q quits.

use std::path::Path;

#[path = "support/tmux.rs"]
mod tmux_support;
use tmux_support::{capture, poll, start_brushcam_with_env, tmux, Pane};

fn keys(name: &str, k: &str) {
    tmux(&["send-keys", "-t", name, k]).expect("tmux send-keys");
}

fn shown(name: &str, want: &str, seconds: u64) -> String {
    poll(seconds, || {
        let t = capture(name);
        t.contains(want).then_some(t)
    })
    .unwrap_or_else(|| panic!("`{want}` never shown:\n{}", capture(name)))
}

fn bell(name: &str) -> bool {
    tmux(&["display-message", "-p", "-t", name, "#{window_bell_flag}"])
        .is_some_and(|f| f.trim() == "1")
}

fn maps_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|f| f.file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn relief_capture_in_tmux_takes_white_target_then_a_set_per_rest() {
    assert!(
        tmux(&["-V"]).is_some(),
        "tmux is not installed: the end-to-end console test needs it (apt-get install tmux)"
    );
    let dir = tempfile::tempdir().unwrap();
    let sessions = dir.path().join("sessions");
    let data = dir.path().join("data");
    let name = format!("brushcam-relief-{}", std::process::id());
    let args = format!(
        "console --mock-sheet relief --colors 256 --preview halfblock --sessions {} --log-file {}",
        sessions.display(),
        dir.path().join("console.log").display()
    );
    let _session = start_brushcam_with_env(
        &name,
        &args,
        Pane::Shell,
        &[("XDG_DATA_HOME", data.to_str().unwrap())],
    );
    shown(&name, "fps", 60);
    keys(&name, "d");
    shown(&name, "no light calibration", 60);
    assert!(!bell(&name), "no bell before a set");
    keys(&name, "w");
    shown(&name, "white target taken here", 120);
    shown(&name, "set 1 saved in", 120);
    assert!(bell(&name), "the terminal's bell for the set");
    let want = [
        "albedo.png",
        "height.png",
        "normals.png",
        "relief.toml",
        "shaded.png",
    ];
    assert_eq!(maps_in(&sessions.join("relief-1")), want);
    keys(&name, "l");
    keys(&name, "l");
    keys(&name, "l");
    shown(&name, "set 2 saved in", 120);
    assert_eq!(maps_in(&sessions.join("relief-2")), want);
    keys(&name, "Tab");
    shown(&name, "set 2: normals", 30);
    // While moving: the strobed run (the simulated scanner glides).
    keys(&name, "m");
    shown(&name, "set 3 saved in", 120);
    let mut strobed: Vec<String> = want.iter().map(|s| s.to_string()).collect();
    for l in ["all-on", "east", "north", "south", "west"] {
        strobed.push(format!("mosaic-{l}.png"));
    }
    for m in want {
        strobed.push(format!("mosaic-{m}"));
    }
    strobed.sort();
    assert_eq!(maps_in(&sessions.join("relief-3")), strobed);
    keys(&name, "Escape");
    poll(30, || {
        (!capture(&name).contains("relief capture")).then_some(())
    })
    .expect("Esc closes the relief capture");
    keys(&name, "q");
    shown(&name, "exit status 0", 60);
}
