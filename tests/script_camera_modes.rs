//! Script steps for camera modes (issue 15 point 5): the example `camera_modes.bscr` runs on the
//! simulated scanner, bad values are parse errors naming the column, refused settings name the
//! bound, a software-triggered camera gives no frame without a fire, and a frame-size change is
//! refused while scanning.

use std::path::{Path, PathBuf};
use std::time::Duration;

use brushcam::script::run::StepFailure;
use brushcam::script::{load, parse, RunOptions, Runner, StepStatus};

fn runner(dir: &Path, frame_timeout: Duration) -> Runner {
    Runner::new(RunOptions {
        work_dir: dir.to_path_buf(),
        frame_timeout,
        ..RunOptions::default()
    })
}

fn step(r: &mut Runner, line: &str) -> Result<String, StepFailure> {
    let script = parse(line, Path::new("t.bscr")).unwrap_or_else(|e| panic!("{e}"));
    r.step(&script.steps[0].command)
}

fn ok(r: &mut Runner, line: &str) -> String {
    step(r, line).unwrap_or_else(|e| panic!("{line}: {e:?}"))
}

fn failure(r: &mut Runner, line: &str) -> String {
    match step(r, line) {
        Ok(m) => panic!("{line} passed: {m}"),
        Err(e) => format!("{e:?}"),
    }
}

#[test]
fn the_example_runs() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/scripts/camera_modes.bscr");
    let script = load(&path).expect("example script parses");
    let out = tempfile::tempdir().unwrap();
    let mut r = runner(out.path(), Duration::from_secs(30));
    let report = r.run(&script, &mut |s| {
        eprintln!("{:?} {}: {} -- {}", s.status, s.line, s.text, s.message)
    });
    let failed: Vec<String> = report
        .failures()
        .map(|s| format!("line {}: {} -- {}", s.line, s.text, s.message))
        .collect();
    assert!(failed.is_empty(), "{failed:#?}");
    assert!(report.steps.iter().all(|s| s.status == StepStatus::Passed));
}

#[test]
fn bad_words_are_parse_errors_naming_the_column() {
    for (line, col, what) in [
        ("camera roi 64x", 12, "WxH+X+Y"),
        (
            "camera trigger sometimes",
            16,
            "free-run, external, software",
        ),
        ("camera mode big", 13, "mode number or size"),
        ("camera focus", 8, "mode, roi, trigger"),
        ("expect frame size 64", 19, "frame size WxH"),
    ] {
        let e = parse(&format!("{line}\n"), Path::new("u.bscr"))
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with(&format!("u.bscr:1:{col}:")) && e.contains(what),
            "{line}: {e}"
        );
    }
}

#[test]
fn refusals_name_the_bound_and_triggers_gate_frames() {
    let dir = tempfile::tempdir().unwrap();
    // A short frame timeout: the step without a fire must fail, and quickly.
    let mut r = runner(dir.path(), Duration::from_millis(500));
    ok(&mut r, "connect mock fo323c");
    let e = failure(&mut r, "camera roi 2048x64+0+0");
    assert!(e.contains("width 2048 outside 16..1024"), "{e}");
    let e = failure(&mut r, "camera mode 9");
    assert!(e.contains("offered: 0: 1024x768"), "{e}");
    let e = failure(&mut r, "camera trigger external line 6");
    assert!(e.contains("trigger source line6"), "{e}");

    let m = ok(&mut r, "camera trigger software");
    assert!(m.contains("software"), "{m}");
    let e = failure(&mut r, "wait frames 1");
    assert!(e.contains("NoFrame"), "{e}");
    ok(&mut r, "camera trigger fire");
    ok(&mut r, "wait frames 1");
    ok(&mut r, "expect frame size 1024x768");
    ok(&mut r, "camera trigger free-run");
    ok(&mut r, "wait frames 1");
    let e = failure(&mut r, "expect frame size 640x480");
    assert!(e.contains("frame size 1024x768, expected 640x480"), "{e}");

    ok(&mut r, "scan start");
    let e = failure(&mut r, "camera roi 640x480+0+0");
    assert!(e.contains("during a scan"), "{e}");
    ok(&mut r, "scan stop");
    ok(&mut r, "camera roi 640x480+0+0");
    ok(&mut r, "wait frames 1");
    ok(&mut r, "expect frame size 640x480");
}
