//! Questions that protect the operator's work: quitting or resetting with an unsaved mosaic.

use crossterm::event::{KeyCode, KeyEvent};
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::Line;
use ratatui::widgets::{Block, Borders, Clear, Paragraph, Widget, Wrap};

use super::super::action::Action;
use super::super::component::{centered_fixed, Component, Overlay, OverlayHost, OverlayOutcome};
use super::super::state::ConsoleState;

/// What is being confirmed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Question {
    Quit,
    Reset,
}

/// A yes/no/save question over the panels.
#[derive(Debug)]
pub struct ConfirmOverlay {
    pub question: Question,
}

impl ConfirmOverlay {
    pub fn new(question: Question) -> Self {
        ConfirmOverlay { question }
    }

    fn text(&self) -> (&'static str, &'static str) {
        match self.question {
            Question::Quit => (
                " Quit? ",
                "The mosaic has not been saved.\n\ns  save, then quit\ny  quit and discard the mosaic\nn  (or Esc) keep working",
            ),
            Question::Reset => (
                " Reset? ",
                "The mosaic has not been saved.\n\ny  discard it and start over\nn  (or Esc) keep it",
            ),
        }
    }
}

impl Component for ConfirmOverlay {
    fn draw(&mut self, _state: &ConsoleState, area: Rect, buf: &mut Buffer) {
        Clear.render(area, buf);
        let (title, body) = self.text();
        let lines: Vec<Line> = body.lines().map(|l| Line::raw(l.to_string())).collect();
        Paragraph::new(lines)
            .wrap(Wrap { trim: false })
            .block(
                Block::default()
                    .borders(Borders::ALL)
                    .border_style(
                        Style::default()
                            .fg(Color::Yellow)
                            .add_modifier(Modifier::BOLD),
                    )
                    .title(title),
            )
            .render(area, buf);
    }
}

/// The operator's answer; the overlay turns it into the app's confirmation actions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Answer {
    SaveThenQuit,
    Discard,
    Cancel,
}

impl ConfirmOverlay {
    /// The answer a key gives.
    pub fn answer(&self, key: KeyEvent) -> Option<Answer> {
        match key.code {
            KeyCode::Char('s') if self.question == Question::Quit => Some(Answer::SaveThenQuit),
            KeyCode::Char('y') | KeyCode::Char('Y') => Some(Answer::Discard),
            KeyCode::Char('n') | KeyCode::Char('N') | KeyCode::Esc => Some(Answer::Cancel),
            _ => None,
        }
    }
}

impl Overlay for ConfirmOverlay {
    fn key(&mut self, key: KeyEvent, _host: &mut OverlayHost<'_>) -> OverlayOutcome {
        match self.answer(key) {
            Some(Answer::Cancel) => OverlayOutcome::Close,
            Some(Answer::SaveThenQuit) => OverlayOutcome::Then(Action::ConfirmSaveQuit),
            Some(Answer::Discard) => OverlayOutcome::Then(match self.question {
                Question::Quit => Action::ConfirmQuit,
                Question::Reset => Action::ConfirmReset,
            }),
            None => OverlayOutcome::Keep,
        }
    }

    fn area(&self, screen: Rect) -> Rect {
        centered_fixed(screen, 46, 8)
    }
}
