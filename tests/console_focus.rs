//! The console's focus view (key `z`) on the simulated scanner: it measures the live frames,
//! turns the simulated focus ring and tilt, and names the soft side of a tilted head.

#[path = "support/console.rs"]
mod console_support;
use console_support::Sim;

use brushcam::console::app::App;
use brushcam::console::devices::MockModel;
use brushcam::sim::FocusField;
use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};

fn app(model: MockModel, sessions: &std::path::Path) -> App {
    console_support::console(
        sessions.to_path_buf(),
        Sim {
            model,
            ..Sim::default()
        },
    )
}

fn key(app: &mut App, c: char) {
    app.handle_key(KeyEvent::new(KeyCode::Char(c), KeyModifiers::NONE));
    app.settle();
}

fn until_shown(app: &mut App, want: &str) -> Option<String> {
    // Generous: each measurement waits for tapped frames of the new focus (seen: 47 s under load).
    console_support::until_shown(app, want, 6000).ok()
}

#[test]
fn focus_view_measures_turns_the_simulated_ring_and_hints_the_tilt() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = app(MockModel::Webcam, dir.path());
    let mock = app.rig().mock.clone().unwrap();
    app.start_engine().unwrap();
    app.settle();
    key(&mut app, 'z');
    assert!(app.overlay_open());
    let text = until_shown(&mut app, "at best").expect("the focus view measured frames");
    for area in [
        "top_left",
        "top_right",
        "centre",
        "bottom_left",
        "bottom_right",
    ] {
        assert!(text.contains(area), "{area} missing:\n{text}");
    }
    assert!(text.contains("Focus view"), "{text}");
    assert!(text.contains("corners agree"), "{text}");
    // The ring and the tilt: six steps each of 0.5 px.
    for _ in 0..6 {
        key(&mut app, ']');
        key(&mut app, '}');
    }
    assert_eq!(
        mock.focus_field(),
        FocusField {
            defocus_px: 3.0,
            tilt_x_px: 3.0,
            tilt_y_px: 0.0
        }
    );
    // The left edge stays at its best, the right edge is 6 px of blur.
    let text = until_shown(&mut app, "right side softer than left")
        .expect("the tilt hint names the right side");
    assert!(text.contains("% of best"), "{text}");
    // `r` forgets the best values: the blurred frame is the new best.
    key(&mut app, 'r');
    until_shown(&mut app, "at best").expect("best values reset");
    key(&mut app, '[');
    assert_eq!(mock.focus_field().defocus_px, 2.5);
    app.handle_key(KeyEvent::new(KeyCode::Esc, KeyModifiers::NONE));
    app.settle();
    assert!(!app.overlay_open());
}
