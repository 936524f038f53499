//! The example scripts of `tests/scripts/` run on the simulated scanner, in-process (the CLI is
//! covered by `script_cli.rs`).

use std::path::{Path, PathBuf};

use brushcam::script::{load, RunOptions, Runner, StepStatus};

fn run(name: &str) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/scripts")
        .join(name);
    let script = load(&path).expect("example script parses");
    let out = tempfile::tempdir().unwrap();
    let mut runner = Runner::new(RunOptions {
        work_dir: out.path().to_path_buf(),
        ..RunOptions::default()
    });
    let report = runner.run(&script, &mut |s| {
        eprintln!(
            "{:?} {}:{} {} -- {}",
            s.status, name, s.line, s.text, s.message
        )
    });
    let failed: Vec<String> = report
        .failures()
        .map(|s| format!("line {}: {} -- {}", s.line, s.text, s.message))
        .collect();
    assert!(failed.is_empty(), "{name}: {failed:#?}");
    assert!(report.steps.iter().all(|s| s.status == StepStatus::Passed));
    assert_eq!(report.steps.len(), script.steps.len());
}

#[test]
fn smoke_test_of_every_device() {
    run("smoke.bscr");
}

#[test]
fn white_level_adjustment() {
    run("white_level.bscr");
}

#[test]
fn full_scan() {
    run("full_scan.bscr");
}

#[test]
fn focus_aid() {
    run("focus.bscr");
}

#[test]
fn relief_map() {
    run("relief.bscr");
}

#[test]
fn faults_survived() {
    run("faults.bscr");
}

#[test]
fn every_example_is_documented() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scripts");
    let readme = std::fs::read_to_string(dir.join("README.md")).unwrap();
    for e in std::fs::read_dir(&dir).unwrap().flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        if name.ends_with(".bscr") {
            assert!(
                readme.contains(&name),
                "{name} is not described in README.md"
            );
        }
    }
}
