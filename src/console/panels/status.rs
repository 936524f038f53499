//! Tracking and performance feedback: mosaicking state, track state in colour, capture / engine /
//! preview frame rates, per-stage engine times, trackers and inliers, dropped and lost frames,
//! the pose, and the hand speed against the safe limit with its warning.

use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Paragraph, Widget, Wrap};

use crate::mosaic::TrackStatus;

use super::super::component::Component;
use super::super::speed::SpeedWarning;
use super::super::state::ConsoleState;
use super::panel_block;

pub fn track_span(status: Option<TrackStatus>) -> Span<'static> {
    let (text, color) = match status {
        Some(TrackStatus::Ok) => ("OK", Color::Green),
        Some(TrackStatus::Weak) => ("WEAK", Color::Yellow),
        Some(TrackStatus::Lost) => ("LOST", Color::Red),
        None => ("-", Color::DarkGray),
    };
    Span::styled(
        format!(" {text} "),
        Style::default()
            .fg(Color::Black)
            .bg(color)
            .add_modifier(Modifier::BOLD),
    )
}

fn ms(d: std::time::Duration) -> String {
    format!("{:.1}", d.as_secs_f64() * 1e3)
}

/// The status lines (also used by tests).
pub fn status_lines(state: &ConsoleState) -> Vec<Line<'static>> {
    let t = &state.telemetry;
    let run = if state.mosaicking {
        Span::styled(
            " MOSAICKING ",
            Style::default().fg(Color::Black).bg(Color::Cyan),
        )
    } else {
        Span::styled(
            " PAUSED ",
            Style::default().fg(Color::Black).bg(Color::Gray),
        )
    };
    let unsaved = if state.unsaved {
        Span::styled(" unsaved", Style::default().fg(Color::Yellow))
    } else {
        Span::raw("")
    };
    // Lost: the engine looks for the view in what is mapped; the operator helps by going back.
    let hint = if t.status() == Some(TrackStatus::Lost) {
        Span::styled(
            " return to a scanned area",
            Style::default().fg(Color::Red).add_modifier(Modifier::BOLD),
        )
    } else if t.recently_relocalised() {
        Span::styled(
            " RELOCALISED ",
            Style::default()
                .fg(Color::Black)
                .bg(Color::Cyan)
                .add_modifier(Modifier::BOLD),
        )
    } else {
        Span::raw("")
    };
    let mut lines = vec![
        Line::from(vec![
            run,
            Span::raw(" track "),
            track_span(t.status()),
            hint,
            unsaved,
        ]),
        Line::raw(format!(
            "fps capture {:.1} engine {:.1} preview {:.1}",
            t.capture_fps, t.engine_fps, t.preview_fps
        )),
    ];
    let times = t.times();
    lines.push(Line::raw(format!(
        "ms track {} ransac {} resurrect {} paste {} (total {:.1})",
        ms(times.track),
        ms(times.ransac),
        ms(times.resurrect),
        ms(times.paste),
        t.last_frame_us as f64 / 1e3
    )));
    if let Some(r) = &t.report {
        lines.push(Line::raw(format!(
            "trackers {} matched {} inliers {} rms {:.2} px",
            r.alive, r.matched, r.inliers, r.residual_rms
        )));
        lines.push(Line::raw(format!(
            "pose x {:.1} y {:.1} px  theta {:.2} deg",
            r.pose.x,
            r.pose.y,
            r.pose.theta.to_degrees()
        )));
    } else {
        lines.push(Line::raw("trackers - "));
        lines.push(Line::raw("pose -"));
    }
    lines.push(Line::raw(format!(
        "frames {} lost {} dropped cam {} queue {} rejected {}",
        t.frames_processed, t.frames_lost, t.camera_dropped, t.queue_dropped, t.frames_rejected
    )));
    let ppmm = state.px_per_mm.max(1e-9);
    let speed = match &t.speed {
        Some(s) => {
            let limit = s
                .max_mm_s(ppmm)
                .map_or("?".to_string(), |m| format!("{m:.1}"));
            let text = format!(
                "speed {:.1} mm/s (limit {limit}) search {:.1}/{:.0} px",
                s.speed_mm_s(ppmm),
                s.search_demand_px,
                s.search_radius_px
            );
            match s.warning {
                SpeedWarning::None => Line::styled(text, Style::default().fg(Color::Green)),
                SpeedWarning::Blur => Line::from(vec![
                    Span::styled(text, Style::default().fg(Color::Yellow)),
                    Span::styled(
                        " TOO FAST: blur",
                        Style::default().fg(Color::Red).add_modifier(Modifier::BOLD),
                    ),
                ]),
                SpeedWarning::SearchWindow => Line::from(vec![
                    Span::styled(text, Style::default().fg(Color::Yellow)),
                    Span::styled(
                        " TOO FAST: trackers",
                        Style::default().fg(Color::Red).add_modifier(Modifier::BOLD),
                    ),
                ]),
            }
        }
        None => {
            let limit = state
                .exposure_s
                .and_then(|e| super::super::speed::max_speed_px_s(state.format, e))
                .map_or("?".to_string(), |v| format!("{:.1}", v / ppmm));
            Line::raw(format!("speed - (limit {limit} mm/s)"))
        }
    };
    lines.push(speed);
    lines
}

#[derive(Debug, Default)]
pub struct StatusPanel;

impl Component for StatusPanel {
    fn draw(&mut self, state: &ConsoleState, area: Rect, buf: &mut Buffer) {
        Paragraph::new(status_lines(state))
            .wrap(Wrap { trim: true })
            .block(panel_block(" Tracking ", false))
            .render(area, buf);
    }
}
