//! Driving the real `brushcam console` in a detached tmux session, for the end-to-end tests:
//! the session guard, commands, pane captures and the status-bar fields the tests read.

#![allow(dead_code)]

use std::process::Command;

/// A tmux session, killed when dropped (also when the test fails).
pub struct TmuxSession(pub String);

impl Drop for TmuxSession {
    fn drop(&mut self) {
        // The pane's processes are killed outright as well: a console that failed to leave on its
        // terminal's hang-up (the bug tests/console_exit.rs now guards against) must not load the
        // rest of the run.
        let pid = pane_pid(&self.0);
        let child = console_pid(&self.0);
        let _ = Command::new("tmux")
            .args(["kill-session", "-t", &self.0])
            .output();
        for pid in [child, pid].into_iter().flatten() {
            let _ = Command::new("kill").args(["-KILL", &pid]).output();
        }
    }
}

/// How `brushcam` runs in its pane.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pane {
    /// `exec`: the pane's process is brushcam; the pane dies with it.
    Exec,
    /// A shell runs brushcam, then prints `exit status N` and stays. A process's last words are
    /// read from a live pane: tmux may not have read the output of a pane process that already
    /// exited, and then shows a blank screen.
    Shell,
}

/// Starts `brushcam ARGS` in a detached 120x40 tmux session `name`.
pub fn start_brushcam(name: &str, args: &str, pane: Pane) -> TmuxSession {
    start_brushcam_with_env(name, args, pane, &[])
}

/// [`start_brushcam`] with these environment variables set for it (`tmux new-session -e`).
pub fn start_brushcam_with_env(
    name: &str,
    args: &str,
    pane: Pane,
    env: &[(&str, &str)],
) -> TmuxSession {
    let bin = env!("CARGO_BIN_EXE_brushcam");
    let cmd = match pane {
        Pane::Exec => format!("exec {bin} {args}"),
        Pane::Shell => format!("{bin} {args}; echo \"exit status $?\"; exec sleep 3600"),
    };
    let vars: Vec<String> = env.iter().map(|(k, v)| format!("{k}={v}")).collect();
    let mut argv: Vec<&str> = vec!["new-session", "-d", "-s", name, "-x", "120", "-y", "40"];
    for v in &vars {
        argv.push("-e");
        argv.push(v);
    }
    argv.push(&cmd);
    tmux(&argv).expect("tmux session");
    TmuxSession(name.to_string())
}

/// The pane's process id.
pub fn pane_pid(name: &str) -> Option<String> {
    tmux(&["display-message", "-p", "-t", name, "#{pane_pid}"])
        .map(|p| p.trim().to_string())
        .filter(|p| !p.is_empty())
}

/// Under [`Pane::Shell`]: brushcam's process id (the shell's child), while it runs.
pub fn console_pid(name: &str) -> Option<String> {
    let shell = pane_pid(name)?;
    let children = std::fs::read_to_string(format!("/proc/{shell}/task/{shell}/children")).ok()?;
    children.split_whitespace().next().map(str::to_string)
}

/// Polls `f` every 20 ms until it gives a value, for at most `seconds` (a bounded wait on the
/// state; no sleep decides pass or fail).
pub fn poll<T>(seconds: u64, mut f: impl FnMut() -> Option<T>) -> Option<T> {
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(seconds);
    loop {
        if let Some(v) = f() {
            return Some(v);
        }
        if std::time::Instant::now() > deadline {
            return None;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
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

/// Whether process `pid` is gone or a zombie: it has exited and its parent (tmux's server, which
/// may reap it late while other sessions run) has not yet been told. `/proc/PID` alone is still
/// there for a zombie.
pub fn process_exited(pid: &str) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        // "pid (comm) S ...": the state follows the command's closing parenthesis.
        Ok(stat) => stat
            .rsplit_once(") ")
            .is_some_and(|(_, rest)| rest.starts_with('Z') || rest.starts_with('X')),
    }
}
