//! The camera panel: every present feature with its read-back value, range, unit and mode; quirks
//! marked; the selected row's quirk note, last error or the value being typed underneath.

use ratatui::buffer::Buffer;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Paragraph, Row, StatefulWidget, Table, TableState, Widget};

use crate::device::camera::{FeatureMode, Unit};

use super::super::action::Focus;
use super::super::component::Component;
use super::super::state::{CameraRow, ConsoleState};
use super::panel_block;

/// A value with its unit, in the unit operators think in (shutter in ms).
pub fn format_value(value: f64, unit: Unit) -> String {
    match unit {
        Unit::Seconds => format!("{:.3} ms", value * 1e3),
        Unit::Decibels => format!("{value:.1} dB"),
        Unit::FramesPerSecond => format!("{value:.1} fps"),
        Unit::Ratio => format!("{value:.2}"),
        other => format!("{value:.2} {}", other.symbol()),
    }
}

/// The value column: absolute with unit where the camera has one, else raw.
pub fn value_text(row: &CameraRow) -> String {
    match (row.absolute, row.info.absolute, row.raw) {
        (Some(v), Some(r), _) => format_value(v, r.unit),
        (_, _, Some(raw)) => raw.to_string(),
        _ => "-".to_string(),
    }
}

/// The range column.
pub fn range_text(row: &CameraRow) -> String {
    match row.info.absolute {
        Some(r) => format!(
            "{}..{}",
            format_value(r.min, r.unit)
                .trim_end_matches(r.unit.symbol())
                .trim(),
            format_value(r.max, r.unit)
        ),
        None => format!("{}..{}", row.info.raw_min, row.info.raw_max),
    }
}

pub fn mode_text(row: &CameraRow) -> &'static str {
    match row.mode {
        Some(FeatureMode::Manual) => "manual",
        Some(FeatureMode::Auto) => "AUTO",
        Some(FeatureMode::OnePush) => "one-push",
        None => "-",
    }
}

/// The camera panel.
#[derive(Debug, Default)]
pub struct CameraPanel {
    table: TableState,
}

impl Component for CameraPanel {
    fn draw(&mut self, state: &ConsoleState, area: Rect, buf: &mut Buffer) {
        let focused = state.focus == Focus::Camera;
        let title = format!(" Camera: {} ", state.camera_identity);
        let block = panel_block(&title, focused);
        let inner = block.inner(area);
        block.render(area, buf);
        let [table_area, foot] =
            Layout::vertical([Constraint::Min(1), Constraint::Length(1)]).areas(inner);
        let rows = state.camera_rows.iter().map(|r| {
            let quirk = if r.quirk.is_some() || r.claimed != r.info {
                "!"
            } else {
                " "
            };
            let style = if r.error.is_some() {
                Style::default().fg(Color::Red)
            } else if !r.settable() {
                Style::default().fg(Color::DarkGray)
            } else {
                Style::default()
            };
            Row::new(vec![
                format!("{quirk}{}", r.feature.name()),
                value_text(r),
                r.raw.map_or("-".into(), |v| v.to_string()),
                range_text(r),
                mode_text(r).to_string(),
            ])
            .style(style)
        });
        let table = Table::new(
            rows,
            [
                Constraint::Length(17),
                Constraint::Length(10),
                Constraint::Length(5),
                Constraint::Min(8),
                Constraint::Length(7),
            ],
        )
        .header(
            Row::new(vec!["feature", "value", "raw", "range", "mode"])
                .style(Style::default().add_modifier(Modifier::UNDERLINED)),
        )
        .row_highlight_style(if focused {
            Style::default().add_modifier(Modifier::REVERSED)
        } else {
            Style::default().add_modifier(Modifier::BOLD)
        });
        self.table.select(Some(state.camera_selected));
        StatefulWidget::render(table, table_area, buf, &mut self.table);
        let foot_line = match (&state.edit, state.focus, state.selected_row()) {
            (Some(text), Focus::Camera, Some(row)) => Line::from(vec![
                Span::styled(
                    format!("{} = ", row.feature.name()),
                    Style::default().fg(Color::Yellow),
                ),
                Span::raw(format!("{text}_")),
            ]),
            (_, _, Some(row)) => match (&row.error, &row.quirk) {
                (Some(e), _) => Line::styled(e.clone(), Style::default().fg(Color::Red)),
                (None, Some(q)) => {
                    Line::styled(format!("! {q}"), Style::default().fg(Color::Yellow))
                }
                (None, None) => Line::styled(
                    format!("profile: {}", state.camera_profile),
                    Style::default().fg(Color::DarkGray),
                ),
            },
            _ => Line::raw("no camera features"),
        };
        Paragraph::new(foot_line).render(foot, buf);
    }
}
