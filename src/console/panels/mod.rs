//! The console's panels, each a [`super::component::Component`] drawn from
//! [`super::state::ConsoleState`].

pub mod calibration;
pub mod camera;
pub mod confirm;
pub mod focus;
pub mod help;
pub mod histogram;
pub mod light;
pub mod linearity;
pub mod log;
pub mod modes;
pub mod preview;
pub mod relief;
pub mod settings;
pub mod status;
pub mod white_target;

use ratatui::style::{Color, Modifier, Style};
use ratatui::widgets::{Block, BorderType, Borders};

use super::action::Focus;

/// A panel frame, highlighted when it has the focus.
pub fn panel_block(title: &str, focused: bool) -> Block<'_> {
    let style = if focused {
        Style::default()
            .fg(Color::Cyan)
            .add_modifier(Modifier::BOLD)
    } else {
        Style::default().fg(Color::DarkGray)
    };
    Block::default()
        .borders(Borders::ALL)
        .border_type(if focused {
            BorderType::Thick
        } else {
            BorderType::Plain
        })
        .border_style(style)
        .title(title)
}

pub fn focused(state_focus: Focus, panel: Focus) -> bool {
    state_focus == panel
}
