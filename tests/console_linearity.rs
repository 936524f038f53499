//! The console's linearity overlay (key `n`) on the simulated FO323C, headless: the chart is
//! drawn with its axes, grows step by step as the shutter doubles, and the fit names the onset
//! once the response has bent; the sweep ends (saturated or at the shutter's range), Esc
//! closes it and the shutter is put back.

#[path = "support/console.rs"]
mod console_support;
use console_support::Sim;
use std::time::{Duration, Instant};

use brushcam::console::app::App;
use brushcam::console::devices::MockModel;
use brushcam::console::ui::Ui;
use brushcam::device::camera::Feature;
use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;

fn screen(app: &mut App) -> String {
    let area = Rect::new(0, 0, 200, 60);
    let mut buf = Buffer::empty(area);
    Ui::new().draw(app, area, &mut buf);
    (0..area.height)
        .map(|y| {
            (0..area.width)
                .map(|x| buf[(x, y)].symbol().to_string())
                .collect::<String>()
                + "\n"
        })
        .collect()
}

fn until_shown(app: &mut App, want: &str) -> String {
    let mut text = String::new();
    for _ in 0..3000 {
        app.tick(Instant::now());
        app.settle();
        text = screen(app);
        if text.contains(want) {
            return text;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    panic!("`{want}` never shown:\n{text}");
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
    // On the console's printed page the dark print keeps rising after the paper has reached
    // the 160 DN full well, so the sweep ends at the shutter's range (40.95 ms) rather than at
    // a plateau of every pixel (measured: green onset 3.2 ms, paper plateau ~153 DN mean).
    let text = until_shown(&mut app, "Esc: close");
    assert!(text.contains("green slope"), "{text}");
    assert!(text.contains("onset (> 2 % off the line)"), "{text}");
    app.handle_key(KeyEvent::new(KeyCode::Esc, KeyModifiers::NONE));
    app.settle();
    assert!(!app.overlay_open());
    assert_eq!(app.rig().camera.get_raw(Feature::Shutter).unwrap(), before);
}
