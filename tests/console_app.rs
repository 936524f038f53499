//! Event-driven tests of the console app on the simulated devices: keys change camera and light
//! settings through the mock devices and the panels' read-back shows the change; mosaicking,
//! saving, and the questions that protect unsaved work.

#[path = "support/console.rs"]
mod console_support;
use console_support::Sim;
use std::time::{Duration, Instant};

use brushcam::console::action::Focus;
use brushcam::console::app::App;
use brushcam::console::component::Component;
use brushcam::console::devices::MockModel;
use brushcam::console::panels::camera::CameraPanel;
use brushcam::console::ui::{layout, Ui};
use brushcam::device::camera::Feature;
use brushcam::device::light::Segment;
use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;

fn app(model: MockModel, sessions: &std::path::Path) -> App {
    console_support::console(
        sessions.to_path_buf(),
        Sim {
            model,
            ..Sim::default()
        },
    )
}

fn key(app: &mut App, code: KeyCode) {
    app.handle_key(KeyEvent::new(code, KeyModifiers::NONE));
    app.settle();
}

fn chars(app: &mut App, s: &str) {
    for c in s.chars() {
        key(app, KeyCode::Char(c));
    }
}

fn select(app: &mut App, feature: Feature) {
    for _ in 0..app.state.camera_rows.len() {
        if app.state.selected_row().map(|r| r.feature) == Some(feature) {
            return;
        }
        key(app, KeyCode::Down);
    }
    panic!("{feature} not in the camera panel");
}

fn screen_text(buf: &Buffer) -> String {
    let a = *buf.area();
    (a.y..a.bottom())
        .map(|y| {
            (a.x..a.right())
                .map(|x| buf[(x, y)].symbol().to_string())
                .collect::<String>()
                + "\n"
        })
        .collect()
}

#[test]
fn camera_keys_set_features_through_the_mock_and_show_read_back() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = app(MockModel::Fo323c, dir.path());
    let mock = app.rig().mock.clone().unwrap();
    assert_eq!(app.state.focus, Focus::Camera);
    select(&mut app, Feature::Gain);
    let before = mock.true_value(Feature::Gain).unwrap();
    key(&mut app, KeyCode::Right);
    let after = mock.true_value(Feature::Gain).unwrap();
    assert_eq!(after, before + 1, "fine step is one raw step of 0..255");
    assert_eq!(
        app.state.selected_row().unwrap().raw,
        Some(after),
        "read-back shown"
    );
    key(&mut app, KeyCode::PageUp);
    assert_eq!(
        mock.true_value(Feature::Gain).unwrap(),
        after + 12,
        "coarse step is 1/20 of the range"
    );

    // Typing an exact shutter in milliseconds.
    select(&mut app, Feature::Shutter);
    key(&mut app, KeyCode::Enter);
    chars(&mut app, "2.5");
    key(&mut app, KeyCode::Enter);
    let exposure = mock.sensor_state().exposure_s;
    assert!((exposure - 0.0025).abs() < 1e-9, "{exposure}");
    assert_eq!(app.state.selected_row().unwrap().absolute, Some(exposure));
    assert_eq!(
        app.state.exposure_s,
        Some(exposure),
        "the speed guard follows the shutter"
    );
    // The panel shows it.
    let area = Rect::new(0, 0, 60, 18);
    let mut buf = Buffer::empty(area);
    CameraPanel::default().draw(&app.state, area, &mut buf);
    let text = screen_text(&buf);
    assert!(text.contains("2.500 ms"), "{text}");
    // FO323C white balance: claimed absent, corrected by the quirk profile, marked.
    assert!(text.contains("!white_balance"), "{text}");

    // An out-of-range typed value is refused with an error naming the feature; nothing changes.
    key(&mut app, KeyCode::Enter);
    chars(&mut app, "900");
    key(&mut app, KeyCode::Enter);
    assert!((mock.sensor_state().exposure_s - exposure).abs() < 1e-12);
    let err = app.state.selected_row().unwrap().error.clone().unwrap();
    assert!(err.contains("shutter"), "{err}");
    // Esc cancels typing.
    key(&mut app, KeyCode::Enter);
    chars(&mut app, "1");
    key(&mut app, KeyCode::Esc);
    assert!(app.state.edit.is_none());
}

#[test]
fn light_keys_change_the_mock_controller_and_show_read_back() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = app(MockModel::Webcam, dir.path());
    let emitted = app.rig().light_state.clone().unwrap();
    key(&mut app, KeyCode::Tab);
    assert_eq!(app.state.focus, Focus::Light);
    assert_eq!(emitted.levels()[Segment::North], 8);
    key(&mut app, KeyCode::Right);
    assert_eq!(emitted.levels()[Segment::North], 9, "the LEDs changed");
    assert_eq!(
        app.state.light.levels[Segment::North],
        9,
        "read back from the controller"
    );
    // Ring: down three rows (N, E, S, W, ring order), typed level.
    for _ in 0..4 {
        key(&mut app, KeyCode::Down);
    }
    key(&mut app, KeyCode::Enter);
    chars(&mut app, "12");
    key(&mut app, KeyCode::Enter);
    assert_eq!(emitted.levels()[Segment::Ring], 12);
    key(&mut app, KeyCode::PageDown);
    assert_eq!(emitted.levels()[Segment::Ring], 8);
    // A level the controller refuses (16 steps: 0..=15) leaves the light as it was.
    key(&mut app, KeyCode::Enter);
    chars(&mut app, "40");
    key(&mut app, KeyCode::Enter);
    assert_eq!(emitted.levels()[Segment::Ring], 8);
    assert!(app.state.light.error.is_some());
    key(&mut app, KeyCode::Char('0'));
    assert_eq!(
        emitted.levels(),
        brushcam::device::light::SegmentLevels::OFF
    );
    assert_eq!(
        app.state.light.levels,
        brushcam::device::light::SegmentLevels::OFF
    );
}

#[test]
fn steering_moves_the_simulated_scanner() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = app(MockModel::Webcam, dir.path());
    let mock = app.rig().mock.clone().unwrap();
    let home = app.rig().home;
    let mut cam = mock.camera();
    use brushcam::device::camera::Camera;
    cam.start().unwrap();
    chars(&mut app, "ll");
    key(&mut app, KeyCode::Char('I'));
    let f = cam.next_frame(Duration::from_secs(5)).unwrap();
    let p = mock.true_pose(f.sequence).unwrap();
    assert!(
        (p.x - (home.x + 12.0)).abs() < 1e-9 && (p.y - (home.y - 24.0)).abs() < 1e-9,
        "{p:?}"
    );
}

/// Ticks the app until `done` holds, at most `tries` times (bounded polling, no timing asserts).
fn tick_until(app: &mut App, tries: usize, done: impl Fn(&App) -> bool) -> bool {
    for _ in 0..tries {
        app.tick(Instant::now());
        app.settle();
        if done(app) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    false
}

#[test]
fn mosaicking_saving_and_unsaved_questions() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = app(MockModel::Webcam, dir.path());
    app.rig().set_scripted(true);
    app.start_engine().unwrap();
    app.settle();
    // Paused engine: live view and histogram, no mosaic.
    assert!(
        tick_until(&mut app, 500, |a| a.state.histogram.is_some()),
        "no snapshot"
    );
    assert!(!app.state.unsaved);
    // Paused with nothing open and the devices idle: the terminal loop may draw at its idle rate.
    assert!(
        tick_until(&mut app, 500, |a| !a.needs_full_rate()),
        "a paused console with nothing going on still asks for the full draw rate"
    );
    key(&mut app, KeyCode::Char('q'));
    assert!(app.should_quit(), "nothing to lose: quits at once");

    let mut app = self::app(MockModel::Webcam, dir.path());
    app.rig().set_scripted(true);
    app.start_engine().unwrap();
    app.settle();
    key(&mut app, KeyCode::Char(' '));
    assert!(app.state.mosaicking);
    assert!(
        app.needs_full_rate(),
        "mosaicking is drawn at the full rate"
    );
    assert!(
        tick_until(&mut app, 1500, |a| a.state.telemetry.frames_processed >= 10
            && a.state.overview.is_some()),
        "mosaic did not grow"
    );
    assert!(app.state.unsaved);
    // The whole screen draws at 80x24 and at 200x60.
    for (w, h) in [(80u16, 24u16), (200, 60)] {
        let area = Rect::new(0, 0, w, h);
        let mut buf = Buffer::empty(area);
        Ui::new().draw(&mut app, area, &mut buf);
        let text = screen_text(&buf);
        for title in ["Camera", "Light", "Histogram", "Mosaic", "Tracking", "Log"] {
            assert!(text.contains(title), "{w}x{h}: no {title}\n{text}");
        }
        let pi = layout(area).preview_inner();
        assert!(pi.width >= 20 && pi.height >= 4, "{w}x{h}: preview {pi:?}");
        assert_eq!(buf[(pi.x, pi.y)].symbol(), "▀", "{w}x{h}");
    }
    // Quit with an unsaved mosaic asks; `n` keeps working.
    key(&mut app, KeyCode::Char('q'));
    assert!(app.overlay_open() && !app.should_quit());
    assert!(
        app.needs_full_rate(),
        "an open question is drawn at the full rate"
    );
    key(&mut app, KeyCode::Char('n'));
    assert!(!app.overlay_open() && !app.should_quit());
    // Reset asks too; `n` keeps the mosaic.
    key(&mut app, KeyCode::Char('R'));
    assert!(app.overlay_open());
    key(&mut app, KeyCode::Esc);
    assert!(app.state.overview.is_some());
    // Pause, then save: files appear, the PNG carries the DPI.
    key(&mut app, KeyCode::Char(' '));
    key(&mut app, KeyCode::Char('s'));
    let saved = app.state.last_save.clone().expect("saved");
    assert!(!app.state.unsaved);
    for f in ["mosaic.png", "poses.csv", "settings.toml"] {
        assert!(saved.join(f).is_file(), "{f} missing");
    }
    let decoder = png::Decoder::new(std::fs::File::open(saved.join("mosaic.png")).unwrap());
    let reader = decoder.read_info().unwrap();
    let dims = reader.info().pixel_dims.unwrap();
    assert_eq!(dims.xppu, 5600, "5.6 px/mm = 5600 px/m");
    let csv = std::fs::read_to_string(saved.join("poses.csv")).unwrap();
    assert!(csv.lines().count() > 10, "{csv}");
    let settings: toml::Value =
        toml::from_str(&std::fs::read_to_string(saved.join("settings.toml")).unwrap()).unwrap();
    assert_eq!(settings["scanner"]["px_per_mm"].as_float(), Some(5.6));
    assert_eq!(settings["light"]["levels"]["north"].as_integer(), Some(8));
    assert_eq!(
        settings["engine"]["tracker"]["search_radius"].as_integer(),
        Some(8)
    );
    assert!(settings["camera"]["features"]["shutter"]["raw"]
        .as_integer()
        .is_some());
    // Saved: quit needs no question; `s` in the question saves first.
    key(&mut app, KeyCode::Char('q'));
    assert!(app.should_quit());
}
