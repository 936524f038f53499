//! The idle console's CPU (issue 16 point 2: under 10 % of a core): the real `brushcam console` on
//! its simulated devices (FO323C at 30 fr/s, simulated LED controller), in a detached 160x48 tmux
//! session, left alone; the CPU time of each of its threads (`/proc/PID/task/*/stat`, utime +
//! stime) over a window, as a share of one core. Two states: as it starts (mosaic panel, paused),
//! and with the live view on (`v`). Then `q`, and the console must exit. Once on the FO323C and
//! once on the webcam.
//!
//! `cargo bench --profile test --bench idle`. Environment: `IDLE_SECONDS` (window, default 20),
//! `IDLE_CAMERAS` (default `fo323c,webcam`).
//! Needs tmux. Wall time here only sets the window; what is measured is CPU time.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

#[path = "../tests/support/tmux.rs"]
mod tmux_support;
use tmux_support::{capture, pane_pid, poll, process_exited, tmux};

/// CPU ticks (utime + stime) per thread name of process `pid`.
fn thread_ticks(pid: &str) -> BTreeMap<String, u64> {
    let mut out = BTreeMap::new();
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return out;
    };
    for t in tasks.flatten() {
        let Ok(stat) = std::fs::read_to_string(t.path().join("stat")) else {
            continue;
        };
        // "tid (comm) state ppid ...": utime and stime are fields 14 and 15.
        let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else {
            continue;
        };
        let name = stat[open + 1..close].to_string();
        let fields: Vec<&str> = stat[close + 2..].split_whitespace().collect();
        let ticks = fields
            .get(11)
            .and_then(|u| u.parse::<u64>().ok())
            .unwrap_or(0)
            + fields
                .get(12)
                .and_then(|s| s.parse::<u64>().ok())
                .unwrap_or(0);
        *out.entry(name).or_insert(0) += ticks;
    }
    out
}

fn measure(pid: &str, window: Duration) -> (BTreeMap<String, f64>, f64) {
    // SAFETY: sysconf only reads a constant.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64;
    let a = thread_ticks(pid);
    let t0 = Instant::now();
    std::thread::sleep(window);
    let b = thread_ticks(pid);
    let secs = t0.elapsed().as_secs_f64();
    let mut shares = BTreeMap::new();
    let mut total = 0.0;
    for (name, tb) in &b {
        let d = tb.saturating_sub(a.get(name).copied().unwrap_or(0)) as f64 / hz / secs;
        total += d;
        shares.insert(name.clone(), d);
    }
    (shares, total)
}

fn wait_for(name: &str, text: &str, seconds: u64) -> bool {
    poll(seconds, || capture(name).contains(text).then_some(())).is_some()
}

fn report(state: &str, shares: &BTreeMap<String, f64>, total: f64) {
    println!("idle console, {state}: {:.1} % of a core", 100.0 * total);
    for (name, s) in shares {
        println!("  {name:<18} {:5.1} %", 100.0 * s);
    }
}

fn main() -> anyhow::Result<()> {
    if std::env::args()
        .skip(1)
        .any(|a| !a.starts_with('-') && a != "idle")
    {
        return Ok(());
    }
    anyhow::ensure!(tmux(&["-V"]).is_some(), "the idle bench needs tmux");
    let window = Duration::from_secs_f64(
        std::env::var("IDLE_SECONDS")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(20.0),
    );
    // The FO323C (1024x768 Bayer) and the cheaper scanner's webcam (320x240 YUV420P, lens).
    let cameras = std::env::var("IDLE_CAMERAS").unwrap_or_else(|_| "fo323c,webcam".into());
    for camera in cameras.split(',').filter(|c| !c.is_empty()) {
        run(camera, window)?;
    }
    Ok(())
}

/// One console on the simulated `camera`, measured in both states, then quit.
fn run(camera: &str, window: Duration) -> anyhow::Result<()> {
    let home = tempfile::tempdir()?;
    let name = format!("brushcam-idle-{}", std::process::id());
    let bin = env!("CARGO_BIN_EXE_brushcam");
    let cmd = format!(
        "exec env HOME={} {bin} console --mock-camera {camera} --sessions {}",
        home.path().display(),
        home.path().join("sessions").display()
    );
    tmux(&[
        "new-session",
        "-d",
        "-s",
        &name,
        "-x",
        "160",
        "-y",
        "48",
        &cmd,
    ])
    .ok_or_else(|| anyhow::anyhow!("tmux new-session failed"))?;
    let kill = || {
        let _ = tmux(&["kill-session", "-t", &name]);
    };
    if !wait_for(&name, "mosaic empty", 60) {
        kill();
        anyhow::bail!("the console did not come up");
    }
    let pid = pane_pid(&name).unwrap_or_default();
    // Past the start (profile load, first frames).
    std::thread::sleep(Duration::from_secs(3));
    let (shares, total) = measure(&pid, window);
    report(&format!("{camera}, paused, mosaic panel"), &shares, total);
    tmux(&["send-keys", "-t", &name, "v"]);
    std::thread::sleep(Duration::from_secs(2));
    let (shares, total) = measure(&pid, window);
    report(&format!("{camera}, paused, live view"), &shares, total);
    tmux(&["send-keys", "-t", &name, "q"]);
    let deadline = Instant::now() + Duration::from_secs(30);
    // Exited, or a zombie tmux has not reaped yet (it reaps late while other sessions run:
    // counting zombies as running failed this check one time in two beside another console).
    while Instant::now() < deadline && !process_exited(&pid) {
        std::thread::sleep(Duration::from_millis(100));
    }
    let exited = process_exited(&pid);
    kill();
    anyhow::ensure!(exited, "the console did not exit on q");
    Ok(())
}
