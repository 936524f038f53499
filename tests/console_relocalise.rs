//! The console while the track is lost and after it is found again (issue 14): the status line
//! says LOST with "return to a scanned area", the preview keeps the last good footprint (in the
//! lost colour), and the frame that finds the map again shows RELOCALISED for a second.
//! Rendered on ratatui's TestBackend buffers.

use brushcam::console::color::ColorMode;
use brushcam::console::component::Component;
use brushcam::console::logging::LogBuffer;
use brushcam::console::panels::preview::PreviewPanel;
use brushcam::console::panels::status::StatusPanel;
use brushcam::console::state::{ConsoleState, Telemetry};
use brushcam::geometry::Pose;
use brushcam::mosaic::{FrameReport, Overview, TrackStatus};
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::Color;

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
    let at = text.find(word).unwrap_or_else(|| panic!("{word} missing: {text}"));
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
    assert!(text.contains(" OK ") && text.contains("RELOCALISED"), "{text}");
    assert!(!text.contains("return to a scanned area"), "{text}");
    let (col, row) = cell_of(&text, "RELOCALISED");
    assert_eq!(buf[(col, row)].bg, Color::Cyan);
    st.telemetry.report = Some(report(52 + Telemetry::RELOCALISED_SHOWN - 1, TrackStatus::Ok, false));
    assert!(status_text(&st).0.contains("RELOCALISED"));
    // A second later it is an ordinary OK again.
    st.telemetry.report = Some(report(52 + Telemetry::RELOCALISED_SHOWN, TrackStatus::Ok, false));
    let (text, _) = status_text(&st);
    assert!(!text.contains("RELOCALISED") && text.contains(" OK "), "{text}");
    // Lost again: LOST wins over a recent relocalisation.
    st.telemetry.report = Some(report(60, TrackStatus::Lost, false));
    let (text, _) = status_text(&st);
    assert!(!text.contains("RELOCALISED") && text.contains("return to a scanned area"), "{text}");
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
    assert!(red >= 20, "footprint outline in red: {red} sub-pixels (viewport {vp:?})");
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
