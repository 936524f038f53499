//! `brushcam script` as a process (issue 13 point 4): the JUnit report is written on every way
//! out (a parse error, a missing file, SIGINT/SIGTERM), a deep `expect fail` chain is a clear
//! error instead of a stack overflow, and the outputs of a run land in a fresh run folder so an
//! example runs twice in a row in the same folder.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn brushcam() -> Command {
    Command::new(env!("CARGO_BIN_EXE_brushcam"))
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn ten_thousand_nested_expect_fail_is_a_parse_error_with_a_report() {
    let dir = tempfile::tempdir().unwrap();
    let script = dir.path().join("deep.bscr");
    std::fs::write(
        &script,
        format!("echo before\n{}echo hi\n", "expect fail ".repeat(10_000)),
    )
    .unwrap();
    let report = dir.path().join("report.xml");
    let out = brushcam()
        .current_dir(dir.path())
        .args(["script", "deep.bscr", "--report"])
        .arg(&report)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    // Exit 1 with a message, not an abort (134) from a stack overflow.
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("deep.bscr:2:") && stderr.contains("nested more than 4 deep"),
        "{stderr}"
    );
    let xml = read(&report);
    assert!(xml.contains("errors=\"1\""), "{xml}");
    assert!(xml.contains("nested more than 4 deep"), "{xml}");
    assert!(xml.contains("line 2"), "{xml}");
}

#[test]
fn a_missing_script_still_gets_a_report() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("report.xml");
    let out = brushcam()
        .current_dir(dir.path())
        .args(["script", "missing.bscr", "--report"])
        .arg(&report)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let xml = read(&report);
    assert!(
        xml.contains("<testsuite name=\"missing.bscr\"") && xml.contains("cannot read"),
        "{xml}"
    );
}

#[test]
fn a_parse_error_in_the_second_file_runs_nothing_and_reports_it() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("a.bscr"), "echo fine\n").unwrap();
    std::fs::write(dir.path().join("b.bscr"), "echo fine\nwait frames lots\n").unwrap();
    let report = dir.path().join("r.xml");
    let out = brushcam()
        .current_dir(dir.path())
        .args(["script", "a.bscr", "b.bscr", "--report"])
        .arg(&report)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(!String::from_utf8_lossy(&out.stdout).contains("ok "));
    let xml = read(&report);
    assert!(xml.contains("b.bscr:2:13"), "{xml}");
}

#[test]
fn the_report_never_replaces_a_script() {
    let dir = tempfile::tempdir().unwrap();
    let script = dir.path().join("a.bscr");
    std::fs::write(&script, "echo fine\n").unwrap();
    let out = brushcam()
        .current_dir(dir.path())
        .args(["script", "a.bscr", "--report", "a.bscr"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert_eq!(read(&script), "echo fine\n");
}

/// Runs a long script, waits until it has printed the step before the long one (the
/// handshake), sends `signal` and checks the report and the exit status.
fn interrupted_by(signal: i32) {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("long.bscr"),
        "connect mock\necho ready\nwait frames 10000000\necho never\n",
    )
    .unwrap();
    let report = dir.path().join("report.xml");
    let mut child = brushcam()
        .current_dir(dir.path())
        .args(["script", "long.bscr", "--report"])
        .arg(&report)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    for line in lines.by_ref() {
        if line.unwrap().contains("echo ready") {
            break;
        }
    }
    // SAFETY: kill(2) on our own child's pid; no memory is involved.
    let rc = unsafe { libc::kill(child.id() as libc::pid_t, signal) };
    assert_eq!(rc, 0);
    let rest: Vec<String> = lines.map_while(Result::ok).collect();
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(128 + signal), "{rest:#?}");
    let xml = read(&report);
    assert!(
        xml.contains(&format!("interrupted by signal {signal}")),
        "{xml}"
    );
    // The long step is the error and the step after it is reported as not run; or, when the
    // signal lands between the two steps (the handshake only says the echo was printed), both
    // are reported as not run.
    assert!(
        (xml.contains("errors=\"1\"") && xml.contains("skipped=\"1\""))
            || (xml.contains("errors=\"0\"") && xml.contains("skipped=\"2\"")),
        "{xml}"
    );
    assert!(rest.iter().any(|l| l.starts_with("FAILED")), "{rest:#?}");
}

#[test]
fn sigint_writes_the_report() {
    interrupted_by(libc::SIGINT);
}

#[test]
fn sigterm_writes_the_report() {
    interrupted_by(libc::SIGTERM);
}

fn example(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/scripts")
        .join(name)
}

#[test]
fn white_level_runs_twice_in_a_row_in_the_same_folder() {
    let dir = tempfile::tempdir().unwrap();
    for run in 1..=2 {
        let out = brushcam()
            .current_dir(dir.path())
            .arg("script")
            .arg(example("white_level.bscr"))
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "run {run}:\n{stdout}");
        let folder = dir.path().join(format!("script-runs/white_level-{run}"));
        assert!(
            folder.join("white_profile/calibration.toml").is_file(),
            "run {run}: no profile in {}\n{stdout}",
            folder.display()
        );
    }
}
