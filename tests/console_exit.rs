//! Safe lights on every exit of the real console (issue 12 point 4), in tmux, with the simulated
//! LED controller on a pseudo-terminal in this test process: after SIGINT, SIGTERM and SIGHUP
//! the console saves the unsaved mosaic, writes the final checkpoint, sets the lights to their
//! safe levels and restores the terminal; after SIGKILL the controller's watchdog (armed by the
//! console on connect) does it. Every wait is a poll of the state with a deadline; no sleep
//! decides pass or fail. Without tmux the tests fail: they cannot run.

#![cfg(unix)]

use std::path::{Path, PathBuf};
use std::process::Command;

use brushcam::device::light::mock::MockOptions;
use brushcam::device::light::{FaultPlan, PtyMock};

#[path = "support/tmux.rs"]
mod tmux_support;
use tmux_support::{
    capture, console_pid, mosaic_size, poll, process_exited, start_brushcam, tmux, Pane,
    TmuxSession,
};

fn start_console(name: &str, config: &Path, sessions: &Path, log: &Path) -> TmuxSession {
    let args = format!(
        "console --config {} --colors 256 --sessions {} --log-file {} --checkpoint-every 0.2 --scripted",
        config.display(),
        sessions.display(),
        log.display()
    );
    // A shell around the console: its last words and its exit status stay on a live pane.
    start_brushcam(name, &args, Pane::Shell)
}

fn pane(name: &str, format: &str) -> String {
    tmux(&["display-message", "-p", "-t", name, format])
        .unwrap_or_default()
        .trim()
        .to_string()
}

struct Run {
    _tmp: tempfile::TempDir,
    mock: PtyMock,
    name: String,
    guard: Option<TmuxSession>,
    sessions: PathBuf,
}

/// The console up on the pty controller, mosaicking (so there is unsaved work).
fn console_up(tag: &str) -> Run {
    let (mock, host_end) =
        PtyMock::spawn(MockOptions::default(), FaultPlan::default()).expect("pseudo-terminal pair");
    let tmp = tempfile::tempdir().unwrap();
    let config = tmp.path().join("devices.toml");
    std::fs::write(
        &config,
        format!(
            "[light]\nport = \"{}\"\ntimeout_ms = 300\nretries = 3\n\n[camera]\ncamera = \"mock:webcam\"\n",
            mock.port_name()
        ),
    )
    .unwrap();
    let sessions = tmp.path().join("sessions");
    let name = format!("brushcam-exit-{tag}-{}", std::process::id());
    let guard = start_console(&name, &config, &sessions, &tmp.path().join("console.log"));
    poll(60, || capture(&name).contains("mosaic empty").then_some(()))
        .unwrap_or_else(|| panic!("console did not come up:\n{}", capture(&name)));
    // The console has the port open by now: the spawn's own end may go.
    drop(host_end);
    assert_eq!(mock.device().levels().as_slice(), &[8, 8, 8, 8, 0]);
    let st = mock.device().status();
    assert!(st.flags & brushcam::device::light::Status::WATCHDOG_ENABLED != 0);
    tmux(&["send-keys", "-t", &name, "Space"]).unwrap();
    // Mosaicking, with more than one frame pasted: the mosaic is wider than the 320 px frame
    // (a capture taken mid-redraw can miss the "mosaic empty" of an empty one).
    poll(60, || {
        mosaic_size(&capture(&name))
            .filter(|&(w, _)| w > 330)
            .map(|_| ())
    })
    .unwrap_or_else(|| panic!("no mosaic:\n{}", capture(&name)));
    Run {
        _tmp: tmp,
        mock,
        name,
        guard: Some(guard),
        sessions,
    }
}

/// What every orderly exit leaves: the lights safe, set by the console (the watchdog did not
/// trip), and the unsaved mosaic saved into its one session folder, finished.
fn assert_left_safe_and_saved(run: &Run, what: &str, screen: &str) {
    assert_eq!(
        run.mock.device().levels().as_slice(),
        &[0; 5],
        "{what}: lights safe"
    );
    assert!(
        run.mock.device().status().flags & brushcam::device::light::Status::WATCHDOG_TRIPPED == 0,
        "{what}: set safe by the console, not left to the watchdog"
    );
    let dirs: Vec<PathBuf> = std::fs::read_dir(&run.sessions)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.join("session.toml").is_file())
        .collect();
    assert_eq!(dirs.len(), 1, "{what}: {dirs:?}");
    for f in ["mosaic.png", "poses.csv", "settings.toml", "finished"] {
        assert!(
            dirs[0].join(f).exists(),
            "{what}: {f} in {}:\n{screen}\n{}",
            dirs[0].display(),
            std::fs::read_to_string(run._tmp.path().join("console.log")).unwrap_or_default()
        );
    }
}

/// A test that cannot run must not pass: scripts/test.sh installs tmux.
fn require_tmux() {
    assert!(
        tmux(&["-V"]).is_some(),
        "tmux is not installed: the console exit tests need it (apt-get install tmux)"
    );
}

#[test]
fn sigint_sigterm_and_sighup_save_checkpoint_set_safe_lights_and_restore_the_terminal() {
    require_tmux();
    for (sig, num) in [("TERM", 15), ("INT", 2), ("HUP", 1)] {
        let mut run = console_up(&sig.to_lowercase());
        let pid = console_pid(&run.name).expect("the console runs under the pane's shell");
        assert!(Command::new("kill")
            .args([&format!("-{sig}"), &pid])
            .status()
            .unwrap()
            .success());
        let status = format!("exit status {}", 128 + num);
        poll(60, || {
            capture(&run.name).contains("exit status ").then_some(())
        })
        .unwrap_or_else(|| {
            panic!(
                "SIG{sig}: the console did not exit:\n{}",
                capture(&run.name)
            )
        });
        let text = capture(&run.name);
        assert!(
            text.contains(&status),
            "SIG{sig}: {status} expected:\n{text}"
        );
        // Off the alternate screen, raw mode off: the shell's screen with the console's last words.
        assert_eq!(
            pane(&run.name, "#{alternate_on}"),
            "0",
            "SIG{sig}: terminal left on the alternate screen"
        );
        assert!(
            text.contains(&format!(
                "stopped by signal {num}; lights at their safe levels"
            )),
            "SIG{sig}:\n{text}"
        );
        // The unsaved mosaic was saved into its session, which is finished (final checkpoint).
        assert_left_safe_and_saved(&run, &format!("SIG{sig}"), &text);
        drop(run.guard.take());
    }
}

#[test]
fn sigkill_of_the_console_leaves_the_lights_to_the_watchdog() {
    require_tmux();
    let mut run = console_up("kill");
    let pid = console_pid(&run.name).expect("the console runs under the pane's shell");
    assert!(Command::new("kill")
        .args(["-KILL", &pid])
        .status()
        .unwrap()
        .success());
    poll(30, || {
        capture(&run.name).contains("exit status 137").then_some(())
    })
    .unwrap_or_else(|| panic!("the killed console is gone:\n{}", capture(&run.name)));
    // Nothing on the host side set them: the controller's watchdog must (its timeout is 10 s).
    poll(30, || {
        (run.mock.device().levels().as_slice() == [0; 5]).then_some(())
    })
    .unwrap_or_else(|| {
        panic!(
            "lights still {:?} after SIGKILL",
            run.mock.device().levels()
        )
    });
    assert!(
        run.mock.device().status().flags & brushcam::device::light::Status::WATCHDOG_TRIPPED != 0
    );
    drop(run.guard.take());
}

/// The terminal itself goes away (the tmux session is killed, as a closed window or a lost ssh
/// link would): crossterm's reader spins on a hung-up tty and never returned to the loop, so the
/// console kept running at most of a core, saved nothing and left the lights to the watchdog
/// (seen in session 3 as consoles outliving their tests). Now it must leave as on SIGHUP.
#[test]
fn a_terminal_that_hangs_up_ends_the_console_with_its_work_saved_and_the_lights_safe() {
    require_tmux();
    let mut run = console_up("hangup");
    let pid = console_pid(&run.name).expect("the console runs under the pane's shell");
    let shell = tmux_support::pane_pid(&run.name).expect("the pane's shell");
    // Closing the session closes the pseudo-terminal's master: the console's tty hangs up. The
    // guard must not kill the processes afterwards (it would hide a console that stayed).
    tmux(&["kill-session", "-t", &run.name]).expect("tmux kill-session");
    std::mem::forget(run.guard.take());
    let gone = poll(60, || process_exited(&pid).then_some(()));
    if gone.is_none() {
        // Leave nothing spinning behind for the rest of the run, then fail.
        let _ = Command::new("kill").args(["-KILL", &pid]).status();
        let _ = Command::new("kill").args(["-KILL", &shell]).status();
        panic!("the console {pid} still runs 60 s after its terminal hung up");
    }
    assert_left_safe_and_saved(&run, "after the hang-up", "");
    let log = std::fs::read_to_string(run._tmp.path().join("console.log")).unwrap_or_default();
    assert!(
        log.contains("the terminal hung up") || log.contains("signal received"),
        "{log}"
    );
}
