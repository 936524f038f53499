//! Bad input everywhere gets a clear error naming the file (and line, and for scripts the column)
//! and changes nothing: script files, device configurations, engine configurations, camera
//! profiles, sequence folders. Property tests: the script, configuration, sequence and journal
//! parsers never panic on random input.

use std::path::Path;

use brushcam::device::camera::config::CameraConfig;
use brushcam::device::camera::CameraProfile;
use brushcam::device::light::LightConfig;
use brushcam::mosaic::EngineConfig;
use brushcam::script::parse;
use brushcam::sequence::{Sequence, SequenceInfo};
use proptest::prelude::*;

fn script_error(text: &str) -> String {
    parse(text, Path::new("bad.bscr")).unwrap_err().to_string()
}

#[test]
fn script_errors_name_file_line_and_column() {
    assert_eq!(
        script_error("connect mock\nset light north eight\n"),
        "bad.bscr:2:17: `eight`: expected a light level (0..=255 on the wire; the controller has 16 steps)"
    );
    assert!(script_error("wait frames\n").starts_with("bad.bscr:1:12: expected a count"));
    assert!(script_error("# ok\n\n  jump 3\n").starts_with("bad.bscr:3:3: `jump`: expected one of"));
    assert!(script_error("set camera exposur 3\n")
        .starts_with("bad.bscr:1:12: unknown camera feature `exposur`"));
    assert!(script_error("expect histogram green mean between 5 1\n").starts_with("bad.bscr:1:37:"));
    assert!(
        script_error("scan save \"unterminated\n").starts_with("bad.bscr:1:11: unterminated quote")
    );
    assert!(
        script_error("wait frames 3 please\n").starts_with("bad.bscr:1:15: unexpected `please`")
    );
    assert!(script_error("fault light corrupt 1.5\n").contains("outside 0..=1"));
    assert!(script_error("set light ring 300\n").starts_with("bad.bscr:1:16:"));
}

#[test]
fn calibrate_steps_parse_with_their_options_and_errors_name_the_word() {
    use brushcam::script::parse::{CalibrateOptions, CalibrationMeasure, Compare, Expectation};
    use brushcam::script::Command;
    let s = parse(
        "calibrate white\ncalibrate white snapshots 8 to \"my profile\" speed 80 target 240 dark\n\
         calibrate white frames 4\nexpect calibration wb_red between 0.99 1.01\n",
        Path::new("c.bscr"),
    )
    .unwrap();
    let cmds: Vec<&Command> = s.steps.iter().map(|s| &s.command).collect();
    assert_eq!(cmds[0], &Command::Calibrate(CalibrateOptions::default()));
    assert_eq!(
        cmds[1],
        &Command::Calibrate(CalibrateOptions {
            snapshots: 8,
            output: Some("my profile".into()),
            max_speed_mm_s: Some(80.0),
            target: Some(240),
            dark: true,
        })
    );
    assert_eq!(
        cmds[2],
        &Command::Calibrate(CalibrateOptions {
            snapshots: 4,
            ..CalibrateOptions::default()
        })
    );
    assert_eq!(
        cmds[3],
        &Command::Expect(Expectation::Calibration(
            CalibrationMeasure::WbRed,
            Compare::Between(0.99, 1.01)
        ))
    );
    assert!(script_error("calibrate white snapshots 1\n")
        .starts_with("bad.bscr:1:17: a flat field needs at least 2 snapshots"));
    assert!(script_error("calibrate white speed 0\n").starts_with("bad.bscr:1:23: speed 0 mm/s"));
    assert!(script_error("calibrate white target 0\n").starts_with("bad.bscr:1:24: target 0"));
    assert!(script_error("calibrate white quickly\n").starts_with("bad.bscr:1:17: `quickly`"));
    assert!(script_error("calibrate black\n").starts_with("bad.bscr:1:11: `black`"));
    assert!(script_error("expect calibration flatness below 1\n").starts_with("bad.bscr:1:20:"));
    assert!(script_error("expect frame blurriness below 1\n").starts_with("bad.bscr:1:14:"));
    // The focus figure: the mean or one of the nine areas; the simulated lens' bounds.
    let ok = parse(
        "expect frame sharpness top_left above 0.2\nexpect frame sharpness below 1\nlens focus 2 tilt 1 -1\n",
        Path::new("ok.bscr"),
    )
    .expect("focus steps parse");
    assert_eq!(ok.steps.len(), 3);
    assert!(script_error("expect frame sharpness middle above 1\n").starts_with("bad.bscr:1:24:"));
    assert!(script_error("lens focus 100\n").contains("expected -64 to 64"));
    assert!(script_error("lens tilt 1 1\n").starts_with("bad.bscr:1:6:"));
}

#[test]
fn a_bad_script_runs_nothing() {
    // The CLI parses every file first: a typo in the second file leaves the devices untouched.
    let tmp = tempfile::tempdir().unwrap();
    let good = tmp.path().join("a.bscr");
    let bad = tmp.path().join("b.bscr");
    std::fs::write(&good, "connect mock webcam\ngrab 2 to grabbed\n").unwrap();
    std::fs::write(&bad, "wait frames 2\nexpect tracking fine\n").unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_brushcam"))
        .args(["--log", "warn", "script"])
        .arg(&good)
        .arg(&bad)
        .arg("--out")
        .arg(tmp.path())
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(&format!("{}:2:17:", bad.display())), "{err}");
    assert!(
        !tmp.path().join("grabbed").exists(),
        "the good script must not have run"
    );
}

#[test]
fn the_cli_prints_a_line_per_step_exits_non_zero_and_writes_junit() {
    let tmp = tempfile::tempdir().unwrap();
    let a = tmp.path().join("a.bscr");
    let b = tmp.path().join("b.bscr");
    std::fs::write(&a, "connect mock webcam\nwait frames 2\nexpect frames equals 3 # wrong on purpose\nexpect frames equals 2\n").unwrap();
    std::fs::write(&b, "echo second & <script>\n").unwrap();
    let report = tmp.path().join("junit.xml");
    let run = |keep: bool| {
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_brushcam"));
        c.args(["--log", "warn", "script"])
            .arg(&a)
            .arg(&b)
            .arg("--report")
            .arg(&report);
        if keep {
            c.arg("--keep-going");
        }
        c.output().unwrap()
    };
    let out = run(false);
    assert_eq!(out.status.code(), Some(1));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("FAIL"),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains(":3 expect frames equals 3"), "{text}");
    assert!(text.contains("frames = 2, expected equal to 3"), "{text}");
    assert!(
        text.contains("skip"),
        "the step after the failure is skipped: {text}"
    );
    assert!(
        !text.contains("second"),
        "stops at the first failure: {text}"
    );
    let xml = std::fs::read_to_string(&report).unwrap();
    assert!(
        xml.contains("<failure message=\"frames = 2, expected equal to 3\""),
        "{xml}"
    );
    assert!(xml.contains("failures=\"1\""), "{xml}");
    let out = run(true);
    assert_eq!(out.status.code(), Some(1));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("second & <script>"),
        "--keep-going runs every script: {text}"
    );
    let xml = std::fs::read_to_string(&report).unwrap();
    assert_eq!(xml.matches("<testsuite ").count(), 2);
    assert!(xml.contains("echo second &amp; &lt;script&gt;"), "{xml}");
}

#[test]
fn device_configuration_errors_name_file_and_line() {
    let p = Path::new("dev.toml");
    // Unknown key.
    let e = LightConfig::from_toml("[light]\nport = \"mock\"\nbaudrate = 9600\n", p).unwrap_err();
    assert!(e.to_string().starts_with("dev.toml:3:"), "{e}");
    // Wrong type.
    let e = LightConfig::from_toml("[light]\nretries = \"three\"\n", p).unwrap_err();
    assert!(e.to_string().starts_with("dev.toml:2:"), "{e}");
    // Out of range: an address the wire cannot carry, a channel the controller lacks.
    let e = LightConfig::from_toml("[light]\naddress = 300\n", p).unwrap_err();
    assert!(e.to_string().starts_with("dev.toml:2:"), "{e}");
    let e = LightConfig::from_toml(
        "[light]\nchannels = 4\n[light.segments]\nnorth = 0\neast = 1\nsouth = 2\nwest = 3\nring = 4\n",
        p,
    )
    .unwrap_err();
    assert!(e.to_string().starts_with("dev.toml:3:"), "{e}");
    let e = CameraConfig::parse(p, "[camera]\ncamera = \"mock\"\nqueue = -1\n").unwrap_err();
    assert!(e.to_string().starts_with("dev.toml:3:"), "{e}");
    let e = CameraConfig::parse(p, "[camera]\ncamera = \"mock\"\nexposure = 1\n").unwrap_err();
    assert!(e.to_string().contains("exposure"), "{e}");
}

#[test]
fn a_bad_device_configuration_in_a_script_is_an_error_naming_it() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("devices.toml");
    std::fs::write(
        &cfg,
        "[light]\nport = \"mock\"\nspeed = 3\n\n[camera]\ncamera = \"mock:webcam\"\n",
    )
    .unwrap();
    let s = parse(
        &format!("connect config \"{}\"\n", cfg.display()),
        Path::new("s"),
    )
    .unwrap();
    let mut r = brushcam::script::Runner::new(Default::default());
    let report = r.run(&s, &mut |_| {});
    let step = &report.steps[0];
    assert_eq!(step.status, brushcam::script::StepStatus::Error);
    assert!(
        step.message.contains(&format!("{}:3:", cfg.display())),
        "{}",
        step.message
    );
    assert!(r.rig().is_none(), "nothing connected");
}

#[test]
fn engine_configuration_errors_name_file_and_key() {
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("engine.toml");
    for (text, needle) in [
        ("[tracker]\ntemplate_sise = 11\n", "template_sise"),
        ("[tracker]\ntemplate_size = \"big\"\n", "line 2"),
        ("[mosaic]\ntile_size = 100\n", "tile_size"),
        ("[ransac]\ninlier_threshold = -1.0\n", "inlier_threshold"),
    ] {
        std::fs::write(&p, text).unwrap();
        let e = EngineConfig::load(&p).unwrap_err().to_string();
        assert!(e.contains("engine.toml"), "{text}: {e}");
        assert!(e.contains(needle), "{text}: {e}");
    }
}

#[test]
fn camera_profile_errors_name_file_and_line() {
    let p = Path::new("cam.toml");
    let e = CameraProfile::parse(p, "[profile]\nname = \"x\"\nvendr = \"y\"\n");
    let e = e.unwrap_err().to_string();
    assert!(e.starts_with("cam.toml:"), "{e}");
    let e = CameraProfile::parse(p, "this is not toml")
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("cam.toml:1"), "{e}");
}

#[test]
fn bad_sequence_folders_are_refused_with_the_file_named() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let e = Sequence::open(d).unwrap_err().to_string();
    assert!(e.contains("sequence.toml"), "{e}");
    std::fs::write(
        d.join("sequence.toml"),
        "width = 8\nheight = 8\npixel_format = \"gray9\"\nfps = 30\n",
    )
    .unwrap();
    let e = Sequence::open(d).unwrap_err().to_string();
    assert!(e.contains("gray9"), "{e}");
    std::fs::write(
        d.join("sequence.toml"),
        "width = 8\nheight = 8\npixel_format = \"gray8\"\nfps = -1\n",
    )
    .unwrap();
    assert!(Sequence::open(d).unwrap_err().to_string().contains("fps"));
    std::fs::write(
        d.join("sequence.toml"),
        "width = 8\nheight = 8\npixel_format = \"gray8\"\nfps = 30\n",
    )
    .unwrap();
    let e = Sequence::open(d).unwrap_err().to_string();
    assert!(e.contains("frames"), "{e}");
    std::fs::create_dir(d.join("frames")).unwrap();
    std::fs::write(d.join("frames/000000.pgm"), b"P5\n8 8\n255\nshort").unwrap();
    std::fs::write(d.join("frames/000002.pgm"), b"P5\n8 8\n255\n").unwrap();
    let e = Sequence::open(d).unwrap_err().to_string();
    assert!(e.contains("000001"), "a gap in the numbering is named: {e}");
}

#[test]
fn the_recover_cli_refuses_a_folder_without_sessions() {
    let tmp = tempfile::tempdir().unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_brushcam"))
        .args(["--log", "warn", "recover"])
        .arg(tmp.path())
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(&tmp.path().display().to_string()), "{err}");
}

const WORDS: &[&str] = &[
    "connect",
    "mock",
    "webcam",
    "config",
    "set",
    "camera",
    "light",
    "north",
    "ring",
    "all",
    "off",
    "shutter",
    "gain",
    "raw",
    "wait",
    "frames",
    "seconds",
    "grab",
    "to",
    "expect",
    "histogram",
    "green",
    "mean",
    "between",
    "below",
    "above",
    "equals",
    "fail",
    "timeout",
    "scan",
    "start",
    "session",
    "checkpoint",
    "stop",
    "save",
    "move",
    "path",
    "raster",
    "line",
    "by",
    "fault",
    "drop",
    "corrupt",
    "hang",
    "slow",
    "queue",
    "reconnect",
    "pose_error",
    "max",
    "tracking",
    "ok",
    "calibrate",
    "white",
    "snapshots",
    "speed",
    "target",
    "dark",
    "calibration",
    "flat_rms",
    "wb_red",
    "frame",
    "flatness",
    "channel_spread",
    "sharpness",
    "top_left",
    "lens",
    "focus",
    "tilt",
    "3",
    "-2.5",
    "0.002",
    "1e400",
    "NaN",
    "\"",
    "#",
    "\"a b\"",
    "",
    "\t",
    "é",
];

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn the_script_parser_never_panics_on_random_text(text in "\\PC{0,200}") {
        let _ = parse(&text, Path::new("fuzz.bscr"));
    }

    #[test]
    fn the_script_parser_never_panics_on_random_word_salad(
        lines in prop::collection::vec(prop::collection::vec(0..WORDS.len(), 0..8), 0..6)
    ) {
        let text: String = lines
            .iter()
            .map(|l| l.iter().map(|&i| WORDS[i]).collect::<Vec<_>>().join(" "))
            .collect::<Vec<_>>()
            .join("\n");
        if let Err(e) = parse(&text, Path::new("fuzz.bscr")) {
            // Errors always point into the text.
            prop_assert!(e.line >= 1 && e.line <= lines.len().max(1));
            prop_assert!(e.column >= 1);
        }
    }

    #[test]
    fn configuration_parsers_never_panic(text in "\\PC{0,160}", table in 0usize..3) {
        let head = ["[light]\n", "[camera]\n", "[tracker]\n"][table];
        let doc = format!("{head}{text}");
        let _ = LightConfig::from_toml(&doc, Path::new("f.toml"));
        let _ = CameraConfig::parse(Path::new("f.toml"), &doc);
        let _ = CameraProfile::parse(Path::new("f.toml"), &doc);
        let _ = toml::from_str::<EngineConfig>(&doc);
    }

    #[test]
    fn sequence_and_journal_parsers_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..256)) {
        let text = String::from_utf8_lossy(&bytes);
        let _ = SequenceInfo::parse(&text, Path::new("sequence.toml"));
        let _ = brushcam::sequence::pose_csv::parse(&bytes, Path::new("truth.csv"));
        let _ = brushcam::sequence::pgm::decode(&bytes, Path::new("f.pgm"));
        let _ = brushcam::session::journal::parse(&bytes, Path::new("poses.journal"));
        let _ = brushcam::session::checkpoint::decode_tile(&bytes, (0, 0), 16, Path::new("t.tile"));
    }
}
