//! The console while the track is lost and after it is found again (issue 14): the status line
//! says LOST with "return to a scanned area", the preview keeps the last good footprint (in the
//! lost colour), and the frame that finds the map again shows RELOCALISED for a second.
//! Rendered on ratatui's buffers: the panels from a given state, and the whole console (the App on
//! the simulated devices) while its simulated scanner is lifted, moved and put down again.

#[path = "support/console.rs"]
mod console_support;
use brushcam::console::color::ColorMode;
use brushcam::console::component::Component;
use brushcam::console::logging::LogBuffer;
use brushcam::console::panels::preview::PreviewPanel;
use brushcam::console::panels::status::StatusPanel;
use brushcam::console::state::{ConsoleState, Telemetry};
use brushcam::geometry::Pose;
use brushcam::mosaic::{FrameReport, Overview, TrackStatus};
use console_support::Sim;
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::Color;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use brushcam::console::app::App;
use brushcam::console::ui::Ui;
use brushcam::device::camera::mock::RenderFn;
use brushcam::sim::{CameraModel, LightLevels, Renderer, SensorModel, Surface};
use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};

fn status_text(st: &ConsoleState) -> (String, Buffer) {
    let area = Rect::new(0, 0, 80, 9);
    let mut buf = Buffer::empty(area);
    StatusPanel.draw(st, area, &mut buf);
    let text = (0..9)
        .map(|y| {
            (0..80)
                .map(|x| buf[(x, y)].symbol().to_string())
                .collect::<String>()
                + "\n"
        })
        .collect();
    (text, buf)
}

fn report(index: u64, status: TrackStatus, relocalised: bool) -> FrameReport {
    let mut r = FrameReport::idle(index, Pose::new(5.0, 4.0, 0.0));
    r.status = status;
    r.relocalised = relocalised;
    r
}

fn cell_of(text: &str, word: &str) -> (u16, u16) {
    let at = text
        .find(word)
        .unwrap_or_else(|| panic!("{word} missing: {text}"));
    let row = text[..at].matches('\n').count() as u16;
    let col = text[..at].rsplit('\n').next().unwrap_or("").chars().count() as u16;
    (col, row)
}

#[test]
fn status_line_says_lost_then_relocalised() {
    let mut st = ConsoleState::new(LogBuffer::new(), ColorMode::TrueColor);
    st.mosaicking = true;
    // Lost: the request to go back, in red.
    st.telemetry.report = Some(report(40, TrackStatus::Lost, false));
    let (text, buf) = status_text(&st);
    assert!(text.contains("LOST"), "{text}");
    let (col, row) = cell_of(&text, "LOST");
    assert_eq!(buf[(col, row)].bg, Color::Red);
    assert!(text.contains("return to a scanned area"), "{text}");
    assert!(!text.contains("RELOCALISED"), "{text}");
    // The frame that found the map again (as the app records it) and the second after it.
    st.telemetry.relocalised_at = Some(52);
    st.telemetry.report = Some(report(52, TrackStatus::Ok, true));
    let (text, buf) = status_text(&st);
    assert!(
        text.contains(" OK ") && text.contains("RELOCALISED"),
        "{text}"
    );
    assert!(!text.contains("return to a scanned area"), "{text}");
    let (col, row) = cell_of(&text, "RELOCALISED");
    assert_eq!(buf[(col, row)].bg, Color::Cyan);
    st.telemetry.report = Some(report(
        52 + Telemetry::RELOCALISED_SHOWN - 1,
        TrackStatus::Ok,
        false,
    ));
    assert!(status_text(&st).0.contains("RELOCALISED"));
    // A second later it is an ordinary OK again.
    st.telemetry.report = Some(report(
        52 + Telemetry::RELOCALISED_SHOWN,
        TrackStatus::Ok,
        false,
    ));
    let (text, _) = status_text(&st);
    assert!(
        !text.contains("RELOCALISED") && text.contains(" OK "),
        "{text}"
    );
    // Lost again: LOST wins over a recent relocalisation.
    st.telemetry.report = Some(report(60, TrackStatus::Lost, false));
    let (text, _) = status_text(&st);
    assert!(
        !text.contains("RELOCALISED") && text.contains("return to a scanned area"),
        "{text}"
    );
}

/// While lost the engine holds the last good pose, so the footprint the preview draws is the last
/// good one, outlined in red.
#[test]
fn preview_keeps_the_last_good_footprint_in_red_while_lost() {
    let (w, h) = (40u32, 20u32);
    let ov = Overview {
        width: w,
        height: h,
        rgb: vec![90; (w * h * 3) as usize],
        covered: vec![255; (w * h) as usize],
        origin_x: 0.0,
        origin_y: 0.0,
        scale: 1.0,
    };
    let mut st = ConsoleState::new(LogBuffer::new(), ColorMode::TrueColor);
    st.overview = Some(ov);
    st.view.follow = false;
    // The last good footprint: world (8, 4) - (24, 12).
    st.footprint = Some([(8.0, 4.0), (24.0, 4.0), (24.0, 12.0), (8.0, 12.0)]);
    st.telemetry.report = Some(report(40, TrackStatus::Lost, false));
    let area = Rect::new(0, 0, 42, 12);
    let mut buf = Buffer::empty(area);
    let mut panel = PreviewPanel::default();
    panel.draw(&st, area, &mut buf);
    let vp = panel.last_viewport.expect("the mosaic was drawn");
    let red = (0..panel_height(&panel))
        .flat_map(|j| (0..40usize).map(move |i| (i, j)))
        .filter(|&(i, j)| panel.renderer.rgb_at(i, j) == Some([255, 0, 0]))
        .count();
    assert!(
        red >= 20,
        "footprint outline in red: {red} sub-pixels (viewport {vp:?})"
    );
    // Nowhere green: the footprint is not shown as tracking.
    let green = (0..panel_height(&panel))
        .flat_map(|j| (0..40usize).map(move |i| (i, j)))
        .filter(|&(i, j)| panel.renderer.rgb_at(i, j) == Some([0, 255, 0]))
        .count();
    assert_eq!(green, 0);
}

fn panel_height(_: &PreviewPanel) -> usize {
    // 10 rows of cells inside the border: 20 sub-pixel rows.
    20
}

/// Renders like the simulated webcam, but while `lifted` the scanner is off the sheet: a tenth of
/// the light and a 10 px defocus blur (no motion blur: the lens sees no sharp edge to smear).
fn lifting_renderer(lifted: Arc<AtomicBool>) -> RenderFn {
    let mut renderer = Renderer::new(
        Arc::new(Surface::builtin(SEED)),
        CameraModel::webcam(),
        SensorModel::default(),
        SEED,
    );
    let on = LightLevels::default();
    let dim = LightLevels {
        north: 0.1 * on.north,
        east: 0.1 * on.east,
        south: 0.1 * on.south,
        west: 0.1 * on.west,
        ring: 0.1 * on.ring,
    };
    Box::new(move |pose, previous, state, n| {
        renderer.set_frame_index(n);
        let up = lifted.load(Ordering::SeqCst);
        renderer.set_defocus(if up { 10.0 } else { 0.0 });
        let (previous, lights) = if up { (None, &dim) } else { (previous, &on) };
        renderer.render(pose, previous, &state.settings(), lights)
    })
}

const SEED: u64 = 3;

fn screen(app: &mut App) -> String {
    let area = Rect::new(0, 0, 120, 40);
    let mut buf = Buffer::empty(area);
    Ui::new().draw(app, area, &mut buf);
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

/// Ticks the app until `done` holds, at most `tries` times (bounded polling, no timing asserts).
fn tick_until(app: &mut App, tries: usize, done: impl Fn(&App) -> bool) -> bool {
    for _ in 0..tries {
        app.tick(Instant::now());
        app.settle();
        if done(app) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    false
}

fn processed(app: &App) -> u64 {
    app.state.telemetry.frames_processed
}

/// Steers the simulated scanner by (dx, dy) and waits until the console has the engine's report
/// of the second frame after the move (the first may have been rendered before it). The
/// engine's frame counter runs ahead of the reports the console has folded in, so the wait is
/// on the report itself.
fn steer_and_settle(app: &mut App, dx: f64, dy: f64) {
    assert!(app.rig().steer(dx, dy, 0.0));
    let n = processed(app);
    assert!(
        tick_until(app, 3000, |a| a
            .state
            .telemetry
            .report
            .as_ref()
            .is_some_and(|r| r.index > n)),
        "the engine stopped processing frames"
    );
}

/// The whole console on the simulated webcam: mosaicking along a short row, then the scanner is
/// lifted (dark, defocused frames: LOST and "return to a scanned area", the footprint held where
/// the last good frame was), carried back through the air and put down on the row it scanned:
/// RELOCALISED, and the pose is the true one again.
#[test]
fn console_lost_while_lifted_then_relocalised_on_scanned_ground() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = console_support::console(
        dir.path().to_path_buf(),
        Sim {
            seed: SEED,
            ..Sim::default()
        },
    );
    let mock = app.rig().mock.clone().expect("simulated scanner");
    let home = app.rig().home;
    let lifted = Arc::new(AtomicBool::new(false));
    mock.set_renderer(lifting_renderer(lifted.clone()));
    app.start_engine().unwrap();
    app.settle();
    app.handle_key(KeyEvent::new(KeyCode::Char(' '), KeyModifiers::NONE));
    app.settle();
    assert!(app.state.mosaicking);
    assert!(
        tick_until(&mut app, 3000, |a| processed(a) >= 3),
        "no frames"
    );
    // A row of 12 steps of 8 px to the right.
    for _ in 0..12 {
        steer_and_settle(&mut app, 8.0, 0.0);
    }
    let status = |a: &App| a.state.telemetry.status();
    assert!(
        status(&app).is_some_and(|s| s.is_tracked()),
        "{:?}",
        status(&app)
    );
    // The camera may still hold frames rendered before the last steer: wait until the engine's
    // reports have reached the place the twelve steps put the scanner (96 px from home).
    assert!(
        tick_until(&mut app, 3000, |a| a
            .state
            .telemetry
            .report
            .as_ref()
            .is_some_and(|r| (r.pose.x - 96.0).abs() < 1.0)),
        "the engine never reached the steered place: {:?}",
        app.state.telemetry.report
    );
    let last_good = app.state.telemetry.report.as_ref().unwrap().pose;
    assert!(!screen(&mut app).contains("return to a scanned area"));
    // Lifted: the frames go dark and blurred.
    lifted.store(true, Ordering::SeqCst);
    assert!(
        tick_until(&mut app, 3000, |a| status(a) == Some(TrackStatus::Lost)),
        "never lost while lifted: {:?}",
        app.state.telemetry.report
    );
    let text = screen(&mut app);
    assert!(
        text.contains("LOST") && text.contains("return to a scanned area"),
        "{text}"
    );
    // Carried 60 px back through the air (still lost), the footprint stays the last good one.
    for _ in 0..3 {
        steer_and_settle(&mut app, -20.0, 0.0);
        assert_eq!(status(&app), Some(TrackStatus::Lost));
    }
    // Held where the last tracked frame put it (a frame between `last_good` and the loss may
    // still have registered, a few thousandths of a pixel on: the loss must not move it 8 px).
    let held = app.state.telemetry.report.as_ref().unwrap().pose;
    let moved = (held.x - last_good.x).hypot(held.y - last_good.y);
    assert!(
        moved < 0.05,
        "a lost frame moved the pose {moved} px: {held:?} vs {last_good:?}"
    );
    let text = screen(&mut app);
    assert!(text.contains("return to a scanned area"), "{text}");
    // Put down on the row scanned before: found again.
    lifted.store(false, Ordering::SeqCst);
    assert!(
        tick_until(&mut app, 3000, |a| a.state.telemetry.recently_relocalised()),
        "never relocalised: {:?}",
        app.state.telemetry.report
    );
    let text = screen(&mut app);
    assert!(
        text.contains("RELOCALISED") && !text.contains("return to a scanned area"),
        "{text}"
    );
    // The engine's poses are relative to its first frame, taken at `home`; the scanner is now
    // 12 * 8 - 60 = 36 px right of it.
    steer_and_settle(&mut app, 0.0, 0.0);
    let pose = app.state.telemetry.report.as_ref().unwrap().pose;
    let truth = (36.0, 0.0);
    let err = (pose.x - truth.0).hypot(pose.y - truth.1);
    // Measured: see the report; the webcam tracks to about 0.2 px.
    assert!(
        err < 1.0,
        "pose {pose:?} after relocalisation, truth {truth:?} (home {home:?})"
    );
}
