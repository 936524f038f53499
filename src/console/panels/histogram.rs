//! The live RGB histogram of the current frame, linear or log, with each channel's saturated
//! (255) and near-saturated (>= 250) pixel counts and its 99.9th percentile: the readings the
//! thesis' adjustment procedure (section 5.6) is done by.

use ratatui::buffer::Buffer;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Chart, Dataset, GraphType, Paragraph, Widget};

use crate::imaging::histogram::RgbHistogram;

use super::super::component::Component;
use super::super::state::ConsoleState;
use super::panel_block;

pub const CHANNEL_COLORS: [Color; 3] = [Color::Red, Color::Green, Color::Blue];

/// Bin heights as plotted: counts, or `log10(1 + count)`.
pub fn plotted(h: &RgbHistogram, c: usize, log: bool) -> Vec<(f64, f64)> {
    h.bins[c]
        .iter()
        .enumerate()
        .map(|(v, &n)| {
            let y = if log {
                (1.0 + n as f64).log10()
            } else {
                n as f64
            };
            (v as f64, y)
        })
        .collect()
}

/// `R:12/40 p251` for each channel: pixels at 255 / at or above 250, and the 99.9th percentile.
pub fn saturation_line(h: &RgbHistogram) -> Line<'static> {
    let mut spans = Vec::new();
    for (c, name) in ["R", "G", "B"].iter().enumerate() {
        let s = h.stats(c);
        let style = if s.saturated > 0 {
            Style::default().fg(Color::Black).bg(CHANNEL_COLORS[c])
        } else {
            Style::default().fg(CHANNEL_COLORS[c])
        };
        spans.push(Span::styled(
            format!(
                "{name}:{}/{} p{} ",
                s.saturated,
                s.near_saturated,
                h.percentile(c, 0.999)
            ),
            style,
        ));
    }
    Line::from(spans)
}

/// The three channel curves of `h` over 0..=255, scaled to the highest bin (shared by this panel
/// and the calibration wizard).
pub fn draw_chart(h: &RgbHistogram, log: bool, area: Rect, buf: &mut Buffer) {
    let data: Vec<Vec<(f64, f64)>> = (0..3).map(|c| plotted(h, c, log)).collect();
    let top = data
        .iter()
        .flat_map(|d| d.iter().map(|p| p.1))
        .fold(0.0f64, f64::max)
        .max(1e-9);
    let sets: Vec<Dataset> = (0..3)
        .map(|c| {
            Dataset::default()
                .marker(Marker::Braille)
                .graph_type(GraphType::Line)
                .style(Style::default().fg(CHANNEL_COLORS[c]))
                .data(&data[c])
        })
        .collect();
    Chart::new(sets)
        .x_axis(Axis::default().bounds([0.0, 255.0]))
        .y_axis(Axis::default().bounds([0.0, top]))
        .render(area, buf);
}

#[derive(Debug, Default)]
pub struct HistogramPanel;

impl Component for HistogramPanel {
    fn draw(&mut self, state: &ConsoleState, area: Rect, buf: &mut Buffer) {
        let scale = if state.histogram_log { "log" } else { "linear" };
        let block = panel_block(" Histogram ", false)
            .title_bottom(format!(" {scale} (g) · sat/>=250 p99.9 "));
        let inner = block.inner(area);
        block.render(area, buf);
        let Some(h) = &state.histogram else {
            Paragraph::new("no frame yet").render(inner, buf);
            return;
        };
        let [chart_area, text_area] =
            Layout::vertical([Constraint::Min(1), Constraint::Length(1)]).areas(inner);
        draw_chart(h, state.histogram_log, chart_area, buf);
        Paragraph::new(saturation_line(h)).render(text_area, buf);
    }
}
