//! The console's linearity overlay (key `n`) on the simulated FO323C, headless: the simulated
//! scanner is put on the white paper stack, the chart is drawn with its axes, grows step by step
//! as the shutter doubles, and the fit names the onset once the response has bent; the sweep
//! ends saturated, its CSV and PNG are saved in the sessions folder, Esc closes it and the
//! shutter is put back.

#[path = "support/console.rs"]
mod console_support;
use console_support::Sim;

use brushcam::console::app::App;
use brushcam::console::devices::MockModel;
use brushcam::device::camera::Feature;
use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};

fn until_shown(app: &mut App, want: &str) -> String {
    console_support::until_shown(app, want, 3000)
        .unwrap_or_else(|last| panic!("`{want}` never shown:\n{last}"))
}

#[test]
fn linearity_chart_draws_axes_and_finds_the_bend() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = console_support::console(
        dir.path().to_path_buf(),
        Sim {
            model: MockModel::Fo323c,
            ..Sim::default()
        },
    );
    let before = app.rig().camera.get_raw(Feature::Shutter).unwrap();
    app.start_engine().unwrap();
    app.settle();
    app.handle_key(KeyEvent::new(KeyCode::Char('n'), KeyModifiers::NONE));
    app.settle();
    assert!(app.overlay_open());
    let text = until_shown(&mut app, "response (DN)");
    assert!(text.contains("shutter (log2 s)"), "{text}");
    assert!(text.contains("50 us"), "{text}");
    // On the white target every pixel reaches the 160 DN full well: the sweep ends saturated
    // (on the printed page it ran to the shutter's 40.95 ms: the dark print kept rising).
    let text = until_shown(&mut app, "Esc: close");
    assert!(text.contains("done (saturated)"), "{text}");
    assert!(text.contains("green slope"), "{text}");
    assert!(text.contains("onset (> 2 % off the line)"), "{text}");
    // Saved where the operator's sessions go, never over an earlier run's files.
    let saved = dir.path().join("linearity-1");
    let csv = std::fs::read_to_string(saved.join("linearity.csv")).expect("linearity.csv");
    let rows: Vec<&str> = csv
        .lines()
        .filter(|l| l.starts_with("shutter_s,"))
        .collect();
    assert!(rows.len() >= 6, "{csv}");
    // The first step is the 50 us the camera reported taking.
    let first: f64 = rows[0].split(',').nth(1).unwrap().parse().unwrap();
    assert!((first - 50e-6).abs() < 1e-9, "{csv}");
    assert!(csv.contains("fit,shutter_s,green,"), "{csv}");
    let png = image::open(saved.join("linearity.png")).expect("linearity.png decodes");
    assert_eq!((png.width(), png.height()), (800, 500));
    app.handle_key(KeyEvent::new(KeyCode::Esc, KeyModifiers::NONE));
    app.settle();
    assert!(!app.overlay_open());
    assert_eq!(app.rig().camera.get_raw(Feature::Shutter).unwrap(), before);
}

/// The script step: the test on the white target, its files written, the shutter and the lights
/// as they were before the step.
#[test]
fn script_step_writes_the_linearity_files_and_puts_the_camera_back() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("lin.bscr"),
        "connect mock fo323c surface white\n\
         set light all 6 6 6 6 0\n\
         set camera shutter 200 raw\n\
         calibrate linearity level 8 to lin\n\
         expect camera shutter raw equals 200\n\
         expect light north equals 6\n\
         calibrate linearity to lin\n",
    )
    .unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_brushcam"))
        .env("XDG_DATA_HOME", dir.path().join("data"))
        .current_dir(dir.path())
        .args(["script", "lin.bscr", "--keep-going", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stdout.contains("linearity over"), "{stdout}\n{stderr}");
    assert!(stdout.contains("green"), "{stdout}");
    let csv = std::fs::read_to_string(dir.path().join("lin/linearity.csv")).unwrap();
    assert!(
        csv.lines()
            .filter(|l| l.starts_with("light_level,"))
            .count()
            == 15,
        "{csv}"
    );
    assert!(csv.contains("fit,shutter_s,green,"), "{csv}");
    image::open(dir.path().join("lin/linearity.png")).expect("the plot decodes");
    // The second run into the same folder is refused (nothing is overwritten), and says why.
    assert!(
        !out.status.success(),
        "the repeated step must fail: {stdout}"
    );
    assert!(stdout.contains("exists"), "{stdout}\n{stderr}");
}
