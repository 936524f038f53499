//! The `Component` trait of the panels (ratatui's component template: `draw` is the only required
//! method) and the overlay hook: a modal component that takes the keys first, used by the help
//! screen and the quit/reset questions, and by the calibration wizard (issue 6) when it lands.

use crossterm::event::KeyEvent;
use ratatui::buffer::Buffer;
use ratatui::layout::{Constraint, Flex, Layout, Rect};

use super::action::Action;
use super::devices::Rig;
use super::state::ConsoleState;

/// A piece of the screen drawn from the console state.
pub trait Component {
    fn draw(&mut self, state: &ConsoleState, area: Rect, buf: &mut Buffer);
}

/// What an overlay wants after a key.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OverlayOutcome {
    /// Stay open.
    Keep,
    Close,
    /// Close and let the app perform this action.
    Then(Action),
}

/// What an overlay may touch: the devices and the console state (the wizard drives the camera
/// and lights and reads the histogram).
pub struct OverlayHost<'a> {
    pub rig: &'a mut Rig,
    pub state: &'a mut ConsoleState,
    /// The running engine, when there is one (the wizard taps raw frames and applies its map).
    pub engine: Option<&'a super::engine_link::EngineLink>,
    /// Device jobs the overlay asks for: they run with the devices on the worker thread once
    /// the overlay's call returns (nothing slow runs on the UI thread).
    pub jobs: &'a mut std::collections::VecDeque<(String, super::app::DeviceJob)>,
}

impl OverlayHost<'_> {
    /// Asks for a device job (see [`super::app::App::device`]).
    pub fn device(&mut self, name: impl Into<String>, job: super::app::DeviceJob) {
        self.jobs.push_back((name.into(), job));
    }
}

/// A modal component over the panels.
pub trait Overlay: Component {
    /// Handles a key; every key goes to the overlay while it is open.
    fn key(&mut self, key: KeyEvent, host: &mut OverlayHost<'_>) -> OverlayOutcome;

    /// Called every UI tick (a wizard measures here).
    fn tick(&mut self, host: &mut OverlayHost<'_>) {
        let _ = host;
    }

    /// Where it is drawn on a screen of `screen`.
    fn area(&self, screen: Rect) -> Rect {
        centered(screen, 70, 80)
    }
}

/// A rectangle of `percent_x` x `percent_y` of `r`, centred.
pub fn centered(r: Rect, percent_x: u16, percent_y: u16) -> Rect {
    let [v] = Layout::vertical([Constraint::Percentage(percent_y)])
        .flex(Flex::Center)
        .areas(r);
    let [h] = Layout::horizontal([Constraint::Percentage(percent_x)])
        .flex(Flex::Center)
        .areas(v);
    h
}

/// A rectangle of at most `w` x `h` cells, centred in `r`.
pub fn centered_fixed(r: Rect, w: u16, h: u16) -> Rect {
    let w = w.min(r.width);
    let h = h.min(r.height);
    Rect::new(r.x + (r.width - w) / 2, r.y + (r.height - h) / 2, w, h)
}
