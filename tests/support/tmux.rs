//! Driving the real `brushcam console` in a detached tmux session, for the end-to-end tests:
//! the session guard, commands, pane captures and the status-bar fields the tests read.

#![allow(dead_code)]

use std::process::Command;

/// A tmux session, killed when dropped (also when the test fails).
pub struct TmuxSession(pub String);

impl Drop for TmuxSession {
    fn drop(&mut self) {
        // The pane's process is killed outright as well: a console that outlived its session's
        // hang-up (seen: spinning at half a core after the test) must not load the rest of the run.
        let pid = tmux(&["display-message", "-p", "-t", &self.0, "#{pane_pid}"]);
        let _ = Command::new("tmux")
            .args(["kill-session", "-t", &self.0])
            .output();
        if let Some(pid) = pid.map(|p| p.trim().to_string()).filter(|p| !p.is_empty()) {
            let _ = Command::new("kill").args(["-KILL", &pid]).output();
        }
    }
}

/// Runs `tmux ARGS`; its stdout when it succeeded.
pub fn tmux(args: &[&str]) -> Option<String> {
    let out = Command::new("tmux").args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).into_owned())
}

/// The pane's text now.
pub fn capture(name: &str) -> String {
    tmux(&["capture-pane", "-p", "-t", name]).unwrap_or_default()
}

/// `Mosaic 441x241 px` -> (441, 241).
pub fn mosaic_size(text: &str) -> Option<(u32, u32)> {
    let i = text.find("Mosaic ")? + 7;
    let rest = &text[i..];
    let end = rest.find(" px")?;
    let (w, h) = rest[..end].split_once('x')?;
    Some((w.parse().ok()?, h.parse().ok()?))
}
