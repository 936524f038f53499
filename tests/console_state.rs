//! One truth for device state (issue 12 point 2): the console's panels, `settings.toml` and the
//! wizard all render from the device-state store, which holds only what the devices read back.
//! Reproduces the observed failures: after the calibration wizard (finished, or left with Esc
//! after three steps) the panels showed stale values, the next Right stepped from the stale one,
//! `settings.toml` saved stale values without naming the profile, and Esc did not put back the
//! settings from before the wizard.

#[path = "support/console.rs"]
mod console_support;
use console_support::Sim;
use std::time::Instant;

use brushcam::calibration::{Step, WorkflowOptions};
use brushcam::console::action::Focus;
use brushcam::console::app::App;
use brushcam::console::panels::calibration::CalibrationOverlay;
use brushcam::console::ui::Ui;
use brushcam::device::camera::Feature;
use brushcam::device::light::{LightController, SegmentLevels};
use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;

fn key(code: KeyCode) -> KeyEvent {
    KeyEvent::new(code, KeyModifiers::NONE)
}

fn console(dir: &std::path::Path, calibration: Option<std::path::PathBuf>) -> App {
    let mut app = console_support::console(
        dir.join("sessions"),
        Sim {
            calibration,
            ..Sim::default()
        },
    );
    app.start_engine().unwrap();
    app.settle();
    app
}

fn overlay_text(app: &mut App) -> String {
    let area = Rect::new(0, 0, 120, 40);
    let mut buf = Buffer::empty(area);
    app.draw_overlay(area, &mut buf);
    buf_text(&buf)
}

fn buf_text(buf: &Buffer) -> String {
    let a = buf.area;
    (0..a.height)
        .map(|y| {
            (0..a.width)
                .map(|x| buf[(x, y)].symbol())
                .collect::<String>()
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn screen(app: &mut App) -> String {
    let area = Rect::new(0, 0, 160, 50);
    let mut buf = Buffer::empty(area);
    Ui::new().draw(app, area, &mut buf);
    buf_text(&buf)
}

/// What the devices themselves say, asked directly (not through the store).
#[derive(Debug, Clone, PartialEq)]
struct DeviceReadBack {
    features: Vec<(Feature, Option<u32>, Option<String>)>,
    light: SegmentLevels,
}

fn read_devices(app: &mut App) -> DeviceReadBack {
    // The lights first: the camera read-back below is some 30 slow calls, and under load they can
    // outlast the controller's watchdog, which would then (rightly) put the lights at their
    // safe levels before this reads them.
    let light = app.rig().light.get().unwrap();
    let mut features = Vec::new();
    for f in Feature::ALL {
        if !app.rig().camera.feature_info(f).is_ok_and(|i| i.present) {
            continue;
        }
        let raw = app.rig().camera.get_raw(f).ok();
        let mode = app
            .rig()
            .camera
            .get_mode(f)
            .ok()
            .map(|m| m.name().to_string());
        features.push((f, raw, mode));
    }
    DeviceReadBack { features, light }
}

/// Every panel value, the drawn screen and `settings()` equal the devices' own read-back.
fn assert_views_match_devices(app: &mut App) {
    app.tick(Instant::now());
    app.settle();
    let dev = read_devices(app);
    let rows: Vec<_> = app
        .state
        .camera_rows
        .iter()
        .map(|r| (r.feature, r.raw, r.mode.map(|m| m.name().to_string())))
        .collect();
    assert_eq!(
        rows, dev.features,
        "camera panel rows vs the camera's read-back"
    );
    assert_eq!(
        app.state.light.levels, dev.light,
        "light panel vs the controller"
    );
    let settings = app.settings();
    for (f, raw, mode) in &dev.features {
        let saved = &settings.camera.features[f.name()];
        assert_eq!(&saved.raw, raw, "settings.toml {f}");
        assert_eq!(Some(&saved.mode), mode.as_ref(), "settings.toml {f} mode");
    }
    for (s, level) in dev.light.iter() {
        assert_eq!(settings.light.levels[s.name()], level, "settings.toml {s}");
    }
    // The drawn camera panel shows the gain the camera has.
    let gain = app
        .state
        .camera_rows
        .iter()
        .find(|r| r.feature == Feature::Gain)
        .cloned()
        .unwrap();
    if !app.overlay_open() {
        let text = screen(app);
        let shown = brushcam::console::panels::camera::value_text(&gain);
        assert!(
            text.lines()
                .any(|l| l.contains("gain") && l.contains(&shown)),
            "the drawn camera panel should show gain {shown}:\n{text}"
        );
    }
}

/// Selects the gain row and presses Right: the camera must end one fine step above what it had.
fn assert_right_steps_from_the_real_gain(app: &mut App) {
    app.state.focus = Focus::Camera;
    let i = app
        .state
        .camera_rows
        .iter()
        .position(|r| r.feature == Feature::Gain)
        .unwrap();
    app.state.camera_selected = i;
    let info = app.rig().camera.feature_info(Feature::Gain).unwrap();
    let before = app.rig().camera.get_raw(Feature::Gain).unwrap();
    let step = ((info.raw_max - info.raw_min) / 1000).max(1);
    app.handle_key(key(KeyCode::Right));
    app.settle();
    let after = app.rig().camera.get_raw(Feature::Gain).unwrap();
    assert_eq!(
        after,
        (before + step).min(info.raw_max),
        "Right from raw {before}"
    );
    assert_eq!(app.state.camera_rows[i].raw, Some(after));
}

fn wizard(app: &App, dir: &std::path::Path) -> CalibrationOverlay {
    CalibrationOverlay::with_options(WorkflowOptions {
        snapshots: 4,
        px_per_mm: app.state.px_per_mm,
        output: Some(dir.join("profiles").join("webcam")),
        frame_timeout: std::time::Duration::from_millis(20),
        ..WorkflowOptions::default()
    })
    .with_profiles_dir(dir.join("profiles"))
}

/// Ticks the wizard, accepting every step's result, until `accepted` steps were accepted or it
/// closes; returns how many were.
fn run_wizard(app: &mut App, accepted: usize) -> usize {
    let mut n = 0;
    let mut ticks = 0u32;
    while app.overlay_open() && n < accepted {
        ticks += 1;
        assert!(ticks < 200_000, "the wizard did not finish");
        app.tick(Instant::now());
        app.settle();
        let text = overlay_text(app);
        if text.contains("Enter when done") {
            // The manual set-up before step 1: the operator did it.
            app.handle_key(key(KeyCode::Enter));
            app.settle();
        } else if text.contains("result (Enter accept") {
            app.handle_key(key(KeyCode::Enter));
            app.settle();
            n += 1;
        } else if text.contains("calibrated: Enter applies") {
            app.handle_key(key(KeyCode::Enter));
            app.settle();
        } else if text.contains("failed:") {
            panic!("{text}");
        }
    }
    n
}

#[test]
fn after_the_finished_wizard_every_view_shows_what_the_devices_have() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = console(dir.path(), None);
    assert_views_match_devices(&mut app);
    app.open_overlay(Box::new(wizard(&app, dir.path())));
    assert_eq!(run_wizard(&mut app, usize::MAX), Step::ALL.len());
    assert!(!app.overlay_open());
    // The wizard changed gain, white balance and lights: the panels follow the devices.
    assert_views_match_devices(&mut app);
    let settings = app.settings();
    let saved = dir.path().join("profiles/webcam/calibration.toml");
    assert_eq!(
        settings.profile.as_deref(),
        Some(saved.display().to_string().as_str()),
        "settings.toml names the profile in force"
    );
    let text = toml::to_string(&settings).unwrap();
    assert!(text.contains("profile = "), "{text}");
    assert_right_steps_from_the_real_gain(&mut app);
    assert_views_match_devices(&mut app);
    app.shutdown();
}

#[test]
fn leaving_the_wizard_with_esc_after_three_steps_restores_the_settings_from_before() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = console(dir.path(), None);
    // The operator's own settings, distinct from anything the wizard sets.
    app.rig()
        .light
        .set_all(SegmentLevels::new(5, 6, 7, 9, 2))
        .unwrap();
    app.rig().camera.set_raw(Feature::Gain, 1234).unwrap();
    app.tick(Instant::now());
    app.settle();
    let before = read_devices(&mut app);
    app.open_overlay(Box::new(wizard(&app, dir.path())));
    assert_eq!(run_wizard(&mut app, 3), 3);
    // Three steps in, the devices hold the wizard's settings, and the panels show them.
    let during = read_devices(&mut app);
    assert_ne!(during, before, "the wizard changed nothing to restore");
    assert_views_match_devices(&mut app);
    app.handle_key(key(KeyCode::Esc));
    app.settle();
    assert!(!app.overlay_open());
    assert_eq!(read_devices(&mut app), before, "Esc restores the devices");
    let notice = app.state.notice.clone().unwrap();
    assert!(notice.text.contains("restored"), "{notice:?}");
    assert_views_match_devices(&mut app);
    assert_eq!(app.settings().profile, None);
    assert_right_steps_from_the_real_gain(&mut app);
    app.shutdown();
}

#[test]
fn a_new_console_applies_the_whole_active_profile_and_names_it() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = console(dir.path(), None);
    app.open_overlay(Box::new(wizard(&app, dir.path())));
    run_wizard(&mut app, usize::MAX);
    let saved = dir.path().join("profiles/webcam/calibration.toml");
    let profile = brushcam::calibration::CalibrationProfile::load(&saved).unwrap();
    app.shutdown();
    drop(app);

    // A fresh console starts from the rig's neutral settings; the active profile's settings and
    // lights, not only its gain map, must end on the devices.
    let mut again = console(dir.path(), Some(dir.path().join("profiles")));
    let notice = again.state.notice.clone().unwrap();
    assert!(notice.text.contains("applied"), "{notice:?}");
    let mut checked = 0;
    for (name, v) in &profile.settings {
        let (Some(f), Some(raw), true) = (Feature::from_name(name), v.raw, v.settable) else {
            continue;
        };
        assert_eq!(
            again.rig().camera.get_raw(f).unwrap(),
            raw,
            "{name} from the profile"
        );
        checked += 1;
    }
    assert!(checked >= 3, "gain, white balance ... were in the profile");
    let levels = again.rig().light.get().unwrap();
    for (s, level) in levels.iter() {
        assert_eq!(
            profile.lights.levels[s.name()],
            level,
            "{s} from the profile"
        );
    }
    assert_views_match_devices(&mut again);
    assert_eq!(
        again.settings().profile.as_deref(),
        Some(saved.display().to_string().as_str())
    );
    again.shutdown();
}

#[test]
fn a_saved_preset_and_a_sessions_settings_file_load_back_onto_the_devices() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = console(dir.path(), None);
    app.rig()
        .light
        .set_all(SegmentLevels::new(3, 4, 5, 6, 1))
        .unwrap();
    app.rig().camera.set_raw(Feature::Gain, 4321).unwrap();
    app.tick(Instant::now());
    app.settle();
    let wanted = read_devices(&mut app);
    app.handle_key(key(KeyCode::Char('w')));
    app.settle();
    let notice = app.state.notice.clone().unwrap();
    assert!(notice.text.contains("saved as preset"), "{notice:?}");
    // A session's settings.toml is a preset too.
    app.handle_key(key(KeyCode::Char(' ')));
    app.settle();
    // Bounded polling until the engine has pasted frames (a save of nothing is refused).
    let mut pasted = false;
    for _ in 0..1500 {
        app.tick(Instant::now());
        app.settle();
        if app.state.telemetry.frames_processed >= 5 {
            pasted = true;
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    assert!(pasted, "the engine mosaicked nothing");
    let saved = app.save().unwrap();
    // Change everything, then load the preset back through the picker.
    app.rig()
        .light
        .set_all(SegmentLevels::new(9, 9, 9, 9, 9))
        .unwrap();
    app.rig().camera.set_raw(Feature::Gain, 10).unwrap();
    for target in [dir.path().join("sessions/presets"), saved.dir.clone()] {
        app.rig()
            .light
            .set_all(SegmentLevels::new(9, 9, 9, 9, 9))
            .unwrap();
        app.rig().camera.set_raw(Feature::Gain, 10).unwrap();
        app.handle_key(key(KeyCode::Char('P')));
        app.settle();
        assert!(app.overlay_open());
        let text = overlay_text(&mut app);
        assert!(text.contains("preset"), "{text}");
        // Select the entry under `target`.
        let items =
            brushcam::console::panels::settings::list_items(None, &dir.path().join("sessions"));
        let i = items
            .iter()
            .position(|it| it.path.starts_with(&target))
            .unwrap();
        for _ in 0..i {
            app.handle_key(key(KeyCode::Down));
            app.settle();
        }
        app.handle_key(key(KeyCode::Enter));
        app.settle();
        assert!(!app.overlay_open());
        let notice = app.state.notice.clone().unwrap();
        assert!(notice.text.contains("applied"), "{notice:?}");
        assert_eq!(
            read_devices(&mut app),
            wanted,
            "loaded from {}",
            target.display()
        );
        assert_views_match_devices(&mut app);
        assert!(
            app.settings().profile.is_some(),
            "settings.toml names the preset"
        );
    }
    app.shutdown();
}
