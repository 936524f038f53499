//! The log pane: the newest `tracing` events, coloured by level.

use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::{Color, Style};
use ratatui::text::Line;
use ratatui::widgets::{Paragraph, Widget};
use tracing::Level;

use super::super::component::Component;
use super::super::state::ConsoleState;
use super::panel_block;

#[derive(Debug, Default)]
pub struct LogPanel;

impl Component for LogPanel {
    fn draw(&mut self, state: &ConsoleState, area: Rect, buf: &mut Buffer) {
        let block = panel_block(" Log ", false);
        let rows = block.inner(area).height as usize;
        let lines: Vec<Line> = state
            .log
            .tail(rows)
            .into_iter()
            .map(|l| {
                let color = match l.level {
                    Level::ERROR => Color::Red,
                    Level::WARN => Color::Yellow,
                    Level::INFO => Color::Gray,
                    _ => Color::DarkGray,
                };
                Line::styled(
                    format!("{:5} {}", l.level, l.text),
                    Style::default().fg(color),
                )
            })
            .collect();
        Paragraph::new(lines).block(block).render(area, buf);
    }
}
