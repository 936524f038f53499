//! The help overlay: every key binding, from the same table the key map is checked against.

use crossterm::event::KeyEvent;
use ratatui::buffer::Buffer;
use ratatui::layout::{Constraint, Rect};
use ratatui::style::{Color, Style};
use ratatui::widgets::{Block, Borders, Clear, Row, Table, Widget};

use super::super::action::HELP;
use super::super::component::{centered_fixed, Component, Overlay, OverlayHost, OverlayOutcome};
use super::super::state::ConsoleState;

#[derive(Debug, Default)]
pub struct HelpOverlay;

/// The preview mode in force and what `b` cycles through.
pub fn graphics_line(state: &ConsoleState) -> String {
    let g = &state.graphics;
    let modes: Vec<&str> = g.available().iter().map(|m| m.name()).collect();
    format!(
        " preview: {} (b cycles {}) ",
        g.mode.label(),
        modes.join(" / ")
    )
}

impl Component for HelpOverlay {
    fn draw(&mut self, state: &ConsoleState, area: Rect, buf: &mut Buffer) {
        Clear.render(area, buf);
        let rows = HELP
            .iter()
            .map(|(k, d)| Row::new(vec![k.to_string(), d.to_string()]));
        Table::new(rows, [Constraint::Length(18), Constraint::Min(10)])
            .block(
                Block::default()
                    .borders(Borders::ALL)
                    .border_style(Style::default().fg(Color::Cyan))
                    .title(" Keys (any key closes) ")
                    .title_bottom(graphics_line(state)),
            )
            .render(area, buf);
    }
}

impl Overlay for HelpOverlay {
    fn key(&mut self, key: KeyEvent, _host: &mut OverlayHost<'_>) -> OverlayOutcome {
        let _ = key;
        OverlayOutcome::Close
    }

    fn area(&self, screen: Rect) -> Rect {
        centered_fixed(screen, 72, HELP.len() as u16 + 2)
    }
}
