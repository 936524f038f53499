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

impl Component for HelpOverlay {
    fn draw(&mut self, _state: &ConsoleState, area: Rect, buf: &mut Buffer) {
        Clear.render(area, buf);
        let rows = HELP
            .iter()
            .map(|(k, d)| Row::new(vec![k.to_string(), d.to_string()]));
        Table::new(rows, [Constraint::Length(18), Constraint::Min(10)])
            .block(
                Block::default()
                    .borders(Borders::ALL)
                    .border_style(Style::default().fg(Color::Cyan))
                    .title(" Keys (any key closes) "),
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
