//! Stream recording (issue 15): a script's `grab` records the raw stream while it scans, and
//! `brushcam mosaic` on that recording reproduces the poses the live scan found; the console
//! records with `r`, and `camera grab --frames N` streams to disk.

#[path = "support/console.rs"]
mod console_support;
use console_support::Sim;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use brushcam::script::{parse, RunOptions, Runner, StepStatus};
use brushcam::sequence::Sequence;
use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};

/// `(x, y, theta)` of every row of a pose CSV of either layout (the columns found by name).
fn poses(path: &Path) -> Vec<(f64, f64, f64)> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("no {name} in {header:?}"))
    };
    let (cx, cy, ct) = (col("x"), col("y"), col("theta"));
    lines
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let c: Vec<f64> = l
                .split(',')
                .map(|v| v.trim().parse().unwrap_or(f64::NAN))
                .collect();
            (c[cx], c[cy], c[ct])
        })
        .collect()
}

#[test]
fn mosaic_on_a_recording_reproduces_the_live_poses() {
    let tmp = tempfile::tempdir().unwrap();
    let text = "connect mock webcam seed 3\nset light all 8 8 8 8 0\nmove path raster frames 60\n\
                scan start\ngrab 60 to rec\nexpect frames equals 60\nscan save live\nscan stop\n";
    let script = parse(text, Path::new("record.bscr")).expect("parses");
    let mut runner = Runner::new(RunOptions {
        work_dir: tmp.path().to_path_buf(),
        ..RunOptions::default()
    });
    let report = runner.run(&script, &mut |s| {
        eprintln!("{:?} {} -- {}", s.status, s.text, s.message)
    });
    assert!(report.steps.iter().all(|s| s.status == StepStatus::Passed));
    let rec = Sequence::open(&tmp.path().join("rec")).expect("a sequence folder");
    assert_eq!(rec.len(), 60);
    assert_eq!(rec.truth().unwrap().map(|t| t.len()), Some(60));
    let out = Command::new(env!("CARGO_BIN_EXE_brushcam"))
        .arg("mosaic")
        .arg("--input")
        .arg(tmp.path().join("rec"))
        .arg("--poses")
        .arg(tmp.path().join("replay.csv"))
        .arg("--output")
        .arg(tmp.path().join("replay.png"))
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let live = poses(&tmp.path().join("live/poses.csv"));
    let replay = poses(&tmp.path().join("replay.csv"));
    assert_eq!(live.len(), 60);
    assert_eq!(replay.len(), live.len());
    let worst = live
        .iter()
        .zip(&replay)
        .map(|(a, b)| (a.0 - b.0).abs().max((a.1 - b.1).abs()))
        .fold(0.0f64, f64::max);
    let worst_theta = live
        .iter()
        .zip(&replay)
        .map(|(a, b)| (a.2 - b.2).abs())
        .fold(0.0f64, f64::max);
    eprintln!("live vs replay: worst {worst} px, {worst_theta} rad");
    // The same frames through the same engine: equal up to the scan log's rounding (4 decimals
    // in px, 6 in radians).
    assert!(worst <= 5.1e-5, "{worst}");
    assert!(worst_theta <= 5.1e-7, "{worst_theta}");
}

#[test]
fn the_console_records_with_r_and_counts_what_it_wrote() {
    let tmp = tempfile::tempdir().unwrap();
    let mut app = console_support::console(
        tmp.path().to_path_buf(),
        Sim {
            scripted: true,
            ..Sim::default()
        },
    );
    app.start_engine().unwrap();
    app.settle();
    let r = KeyEvent::new(KeyCode::Char('r'), KeyModifiers::NONE);
    app.handle_key(r);
    app.settle();
    assert!(app.state.recording.is_some(), "recording");
    let mut written = 0;
    for _ in 0..1500 {
        app.tick(Instant::now());
        app.settle();
        written = app.state.recording.as_ref().map_or(0, |s| s.written);
        if written >= 15 {
            break;
        }
        // The capture and writer threads run on their own; give them the core.
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(written >= 15, "{written}");
    let bar: String = brushcam::console::ui::bar_line(&app.state)
        .spans
        .iter()
        .map(|s| s.content.as_ref())
        .collect();
    assert!(bar.contains("REC"), "{bar}");
    app.handle_key(r);
    app.settle();
    assert!(app.state.recording.is_none());
    let seq = Sequence::open(&tmp.path().join("recording-1")).expect("recorded sequence");
    assert!(seq.len() >= 15, "{}", seq.len());
    // Every recorded frame has its true pose (the simulated camera knows them).
    assert_eq!(seq.truth().unwrap().map(|t| t.len()), Some(seq.len()));
    let note = app
        .state
        .notice
        .as_ref()
        .map(|n| n.text.clone())
        .unwrap_or_default();
    assert!(
        note.contains("recorded") && note.contains("dropped"),
        "{note}"
    );
}

#[test]
fn camera_grab_streams_frames_to_a_sequence() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("grab");
    let out = Command::new(env!("CARGO_BIN_EXE_brushcam"))
        .args(["camera", "--mock", "grab", "--frames", "20", "--output"])
        .arg(&dir)
        .output()
        .expect("runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("dropped"), "{stdout}");
    let seq = Sequence::open(&dir).expect("a sequence folder");
    // 20 frames offered; what the writer could not take is counted (none on an idle disk,
    // but the count, not the total, is what the test can rely on).
    let dropped: u64 = stdout
        .split("recorder dropped ")
        .nth(1)
        .and_then(|s| s.split(|c: char| !c.is_ascii_digit()).next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no drop count in {stdout}"));
    assert_eq!(seq.len() as u64 + dropped, 20);
}
