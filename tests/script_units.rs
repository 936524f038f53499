//! One meaning for a typed feature value (issue 13 point 5): `5` is 5 ms of shutter in a script
//! as in the console and `camera set`, every spelling of it sets the same register, and a value
//! out of range is refused in the unit typed. Also the parser's nesting bound (point 4).

use std::path::Path;

use brushcam::script::run::StepFailure;
use brushcam::script::{parse, RunOptions, Runner};

fn runner(dir: &Path) -> Runner {
    Runner::new(RunOptions {
        work_dir: dir.to_path_buf(),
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

#[test]
fn every_spelling_of_five_milliseconds_sets_the_same_register() {
    let dir = tempfile::tempdir().unwrap();
    let mut r = runner(dir.path());
    ok(&mut r, "connect mock fo323c");
    // The simulated FO323C: 10 us per raw step, so 5 ms is raw 500.
    for spelling in [
        "5", "5ms", "5 ms", "0.005s", "5000us", "5.0", "raw:500", "500 raw",
    ] {
        ok(&mut r, "set camera shutter raw:1");
        let msg = ok(&mut r, &format!("set camera shutter {spelling}"));
        ok(&mut r, "expect camera shutter raw equals 500");
        ok(&mut r, "expect camera shutter equals 5");
        assert!(
            msg.contains("5 ms") || msg.contains("raw 500"),
            "{spelling}: {msg}"
        );
    }
}

#[test]
fn out_of_range_speaks_the_unit_typed() {
    let dir = tempfile::tempdir().unwrap();
    let mut r = runner(dir.path());
    ok(&mut r, "connect mock fo323c");
    let err = |r: &mut Runner, line: &str| match step(r, line) {
        Err(StepFailure::Error(e)) => e.to_string(),
        other => panic!("{line}: {other:?}"),
    };
    assert_eq!(
        err(&mut r, "set camera shutter 100"),
        "shutter 100 is out of range: 0.01 ms to 40.95 ms"
    );
    assert_eq!(
        err(&mut r, "set camera shutter 1s"),
        "shutter 1s is out of range: 0.00001 s to 0.04095 s"
    );
    assert_eq!(
        err(&mut r, "set camera shutter raw:5000"),
        "shutter raw:5000 is out of range: raw 1 to raw 4095"
    );
    assert!(err(&mut r, "set camera shutter 6dB").contains("not dB"));
    // `expect fail out_of_range` recognises the refusal.
    ok(&mut r, "expect fail out_of_range set camera shutter 100");
    // Nothing changed: the default 1 ms the rig starts with.
    ok(&mut r, "expect camera shutter equals 1");
}

#[test]
fn a_camera_without_an_absolute_shutter_asks_for_a_raw_value() {
    let dir = tempfile::tempdir().unwrap();
    let mut r = runner(dir.path());
    ok(&mut r, "connect mock webcam");
    match step(&mut r, "set camera shutter 5") {
        Err(StepFailure::Error(e)) => {
            assert!(e.to_string().contains("raw:N"), "{e}")
        }
        other => panic!("{other:?}"),
    }
    ok(&mut r, "expect fail not_supported set camera shutter 5ms");
    ok(&mut r, "set camera shutter raw:1200");
    ok(&mut r, "expect camera shutter raw equals 1200");
}

#[test]
fn bad_values_are_parse_errors_naming_the_column() {
    let e = parse("set camera shutter 5parsecs\n", Path::new("u.bscr"))
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("u.bscr:1:20: `5parsecs` is not a value"),
        "{e}"
    );
}

#[test]
fn expect_fail_nests_four_deep_and_no_deeper() {
    let four = format!("{}echo hi\n", "expect fail ".repeat(4));
    assert!(parse(&four, Path::new("n.bscr")).is_ok());
    let e = parse(
        &format!("{}echo hi\n", "expect fail ".repeat(100_000)),
        Path::new("n.bscr"),
    )
    .unwrap_err();
    assert_eq!(e.line, 1);
    assert!(e.message.contains("nested more than 4 deep"), "{e}");
}
