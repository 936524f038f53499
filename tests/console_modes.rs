//! The console's camera-modes overlay (key `m`) on the simulated FO323C, headless: it lists the
//! modes with the one in use marked, switches mode and region through device jobs (the engine
//! restarts at the new frame size), names the bound a refused region breaks, and steps the
//! trigger.

#[path = "support/console.rs"]
mod console_support;
use console_support::Sim;

use brushcam::console::app::App;
use brushcam::console::devices::MockModel;
use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};

fn press(app: &mut App, code: KeyCode) {
    app.handle_key(KeyEvent::new(code, KeyModifiers::NONE));
    app.settle();
}

fn typed(app: &mut App, text: &str) {
    for c in text.chars() {
        press(app, KeyCode::Char(c));
    }
}

fn until_shown(app: &mut App, want: &str) -> String {
    console_support::until_shown(app, want, 1000)
        .unwrap_or_else(|last| panic!("`{want}` never shown:\n{last}"))
}

#[test]
fn modes_overlay_switches_mode_region_and_trigger() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = console_support::console(
        dir.path().to_path_buf(),
        Sim {
            model: MockModel::Fo323c,
            ..Sim::default()
        },
    );
    app.start_engine().unwrap();
    app.settle();
    press(&mut app, KeyCode::Char('m'));
    assert!(app.overlay_open());
    let text = until_shown(&mut app, "frames  1024x768");
    assert!(text.contains(">*  0  1024x768 bayer_rggb8"), "{text}");
    assert!(text.contains("   1  640x480 bayer_rggb8"), "{text}");
    assert!(text.contains("trigger free-run"), "{text}");

    // Mode 1: the engine restarts at 640x480.
    press(&mut app, KeyCode::Down);
    press(&mut app, KeyCode::Enter);
    let text = until_shown(&mut app, "frames  640x480");
    assert!(text.contains(">*  1  640x480"), "{text}");
    assert_eq!(app.engine().map(|e| e.frame_size()), Some((640, 480)));

    // A region: typed, applied, the engine follows.
    press(&mut app, KeyCode::Char('r'));
    typed(&mut app, "512x384+10+20");
    until_shown(&mut app, "region WxH+X+Y: 512x384+10+20_");
    press(&mut app, KeyCode::Enter);
    until_shown(&mut app, "roi     512x384+10+20");
    assert_eq!(app.engine().map(|e| e.frame_size()), Some((512, 384)));
    assert_eq!(app.rig().camera.roi().unwrap().to_string(), "512x384+10+20");

    // Off the mode: refused, the bound named, the region kept.
    press(&mut app, KeyCode::Char('r'));
    typed(&mut app, "2048x64+0+0");
    press(&mut app, KeyCode::Enter);
    until_shown(&mut app, "width 2048 outside 16..640");
    assert_eq!(app.rig().camera.roi().unwrap().to_string(), "512x384+10+20");

    // The whole mode again, then the trigger steps to software.
    press(&mut app, KeyCode::Char('f'));
    until_shown(&mut app, "roi     640x480+0+0");
    press(&mut app, KeyCode::Char('t'));
    until_shown(&mut app, "trigger software");
    press(&mut app, KeyCode::Char('t'));
    until_shown(&mut app, "trigger external from line0");
    press(&mut app, KeyCode::Char('t'));
    until_shown(&mut app, "trigger free-run");

    press(&mut app, KeyCode::Esc);
    assert!(!app.overlay_open());
}
