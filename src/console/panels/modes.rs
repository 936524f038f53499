//! The camera-modes overlay (issue 15 point 5, key `m`): the video modes (the one in use
//! marked), the region of interest with its bounds, and the trigger. Up/Down and Enter select a
//! mode, `r` types a region (`WxH+X+Y`, Enter applies), `f` goes back to the whole mode, `t`
//! steps the trigger (free-run, software, external line 0), `Space` fires the software trigger.
//!
//! Every device call is a device job (never on the UI thread); its answer comes back through a
//! shared slot that the overlay reads when it draws. A new frame size restarts the engine at
//! that size (refused while mosaicking: a mosaic has one frame size).

use std::sync::{Arc, Mutex};

use crossterm::event::{KeyCode, KeyEvent};
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::Line;
use ratatui::widgets::{Block, Borders, Clear, Paragraph, Widget, Wrap};

use crate::device::camera::{
    CameraError, CameraHandle, ModeState, Roi, TriggerMode, TriggerSetting, TriggerSource,
};

use super::super::app::{DeviceJob, Done};
use super::super::component::{Component, Overlay, OverlayHost, OverlayOutcome};
use super::super::devices::Rig;
use super::super::state::ConsoleState;

/// What a job hands back: the camera's modes after the call, and the call's error if it failed.
type Answer = (Option<ModeState>, Option<String>);

/// The overlay.
pub struct ModesOverlay {
    slot: Arc<Mutex<Option<Answer>>>,
    state: Option<ModeState>,
    message: Option<String>,
    selected: usize,
    /// The region being typed, while `r` is active.
    roi_text: Option<String>,
    asked: bool,
}

impl Default for ModesOverlay {
    fn default() -> Self {
        Self::new()
    }
}

/// A change a key asks for.
enum Change {
    Read,
    Mode(usize),
    Roi(Option<Roi>),
    Trigger(TriggerSetting),
    Fire,
}

impl Change {
    fn resizes(&self) -> bool {
        matches!(self, Change::Mode(_) | Change::Roi(_))
    }

    fn apply(&self, cam: &mut CameraHandle) -> Result<(), CameraError> {
        match self {
            Change::Read => Ok(()),
            Change::Mode(i) => {
                let modes = cam.modes()?;
                let mode = modes.get(*i).cloned().ok_or_else(|| {
                    CameraError::not_supported(&cam.identity().id, format!("video mode {i}"))
                })?;
                cam.set_mode(mode, None)
            }
            Change::Roi(Some(r)) => cam.set_roi(*r),
            Change::Roi(None) => match cam.roi_limits()? {
                Some(l) => cam.set_roi(Roi::full(l.max_width, l.max_height)),
                None => Ok(()),
            },
            Change::Trigger(t) => cam.set_trigger(*t),
            Change::Fire => cam.fire_trigger(),
        }
    }
}

impl ModesOverlay {
    pub fn new() -> Self {
        ModesOverlay {
            slot: Arc::new(Mutex::new(None)),
            state: None,
            message: None,
            selected: 0,
            roi_text: None,
            asked: false,
        }
    }

    /// The modes as last read back (for tests).
    pub fn mode_state(&mut self) -> Option<&ModeState> {
        self.collect();
        self.state.as_ref()
    }

    /// The last error or note shown.
    pub fn message(&mut self) -> Option<&str> {
        self.collect();
        self.message.as_deref()
    }

    /// Takes a job's answer out of the slot.
    fn collect(&mut self) {
        let answer = self.slot.lock().unwrap_or_else(|e| e.into_inner()).take();
        if let Some((state, error)) = answer {
            if let Some(s) = state {
                if self.state.is_none() {
                    self.selected = s.current_index().unwrap_or(0);
                }
                self.state = Some(s);
            }
            self.message = error;
        }
    }

    fn ask(&mut self, host: &mut OverlayHost<'_>, change: Change) {
        if change.resizes() && host.state.mosaicking {
            self.message =
                Some("pause mosaicking (Space) before changing the frame size".to_string());
            return;
        }
        let slot = self.slot.clone();
        let job: DeviceJob = Box::new(move |rig: &mut Rig| -> Done {
            let before = rig.camera.current_mode().ok();
            let error = change.apply(&mut rig.camera).err().map(|e| e.to_string());
            let state = rig.camera.mode_state();
            let resized = match (&before, &state) {
                (Some(b), Ok(s)) => (b.width, b.height) != (s.current.width, s.current.height),
                _ => false,
            };
            let error = error.or_else(|| state.as_ref().err().map(|e| e.to_string()));
            *slot.lock().unwrap_or_else(|e| e.into_inner()) = Some((state.ok(), error));
            Box::new(move |app: &mut super::super::app::App| {
                if resized {
                    app.camera_frame_size_changed();
                }
            })
        });
        host.device("camera modes", job);
    }

    fn next_trigger(&self) -> TriggerSetting {
        let now = self
            .state
            .as_ref()
            .map_or(TriggerMode::FreeRun, |s| s.trigger.mode);
        match now {
            TriggerMode::FreeRun => TriggerSetting {
                mode: TriggerMode::Software,
                source: TriggerSource::Software,
            },
            TriggerMode::Software => TriggerSetting {
                mode: TriggerMode::External,
                source: TriggerSource::Line(0),
            },
            TriggerMode::External => TriggerSetting::FREE_RUN,
        }
    }
}

impl Component for ModesOverlay {
    fn draw(&mut self, _state: &ConsoleState, area: Rect, buf: &mut Buffer) {
        self.collect();
        Clear.render(area, buf);
        let mut lines: Vec<Line> = Vec::new();
        match &self.state {
            Some(s) => {
                for l in s.lines(Some(self.selected)) {
                    lines.push(Line::from(l));
                }
            }
            None => lines.push(Line::from("reading the camera's modes...")),
        }
        lines.push(Line::from(""));
        if let Some(t) = &self.roi_text {
            lines.push(Line::styled(
                format!("region WxH+X+Y: {t}_"),
                Style::default().add_modifier(Modifier::BOLD),
            ));
        }
        if let Some(m) = &self.message {
            lines.push(Line::styled(m.clone(), Style::default().fg(Color::Red)));
        }
        lines.push(Line::styled(
            "Up/Down Enter: mode  r: region  f: whole mode  t: trigger  Space: fire  Esc: close",
            Style::default().fg(Color::DarkGray),
        ));
        Paragraph::new(lines)
            .wrap(Wrap { trim: false })
            .block(
                Block::default()
                    .borders(Borders::ALL)
                    .title("camera modes (m)"),
            )
            .render(area, buf);
    }
}

impl Overlay for ModesOverlay {
    fn tick(&mut self, host: &mut OverlayHost<'_>) {
        if !self.asked {
            self.asked = true;
            self.ask(host, Change::Read);
        }
    }

    fn key(&mut self, key: KeyEvent, host: &mut OverlayHost<'_>) -> OverlayOutcome {
        self.collect();
        if !self.asked {
            self.asked = true;
            self.ask(host, Change::Read);
        }
        if let Some(text) = self.roi_text.as_mut() {
            match key.code {
                KeyCode::Esc => self.roi_text = None,
                KeyCode::Backspace => {
                    text.pop();
                }
                KeyCode::Char(c) if c.is_ascii_digit() || c == 'x' || c == '+' => text.push(c),
                KeyCode::Enter => {
                    let typed = self.roi_text.take().unwrap_or_default();
                    match Roi::parse(&typed) {
                        Ok(r) => self.ask(host, Change::Roi(Some(r))),
                        Err(e) => self.message = Some(e),
                    }
                }
                _ => {}
            }
            return OverlayOutcome::Keep;
        }
        let count = self.state.as_ref().map_or(0, |s| s.modes.len());
        match key.code {
            KeyCode::Esc | KeyCode::Char('q') | KeyCode::Char('m') => return OverlayOutcome::Close,
            KeyCode::Up => self.selected = self.selected.saturating_sub(1),
            KeyCode::Down => self.selected = (self.selected + 1).min(count.saturating_sub(1)),
            KeyCode::Enter if count > 0 => self.ask(host, Change::Mode(self.selected)),
            KeyCode::Char('r') => {
                self.roi_text = Some(String::new());
                self.message = None;
            }
            KeyCode::Char('f') => self.ask(host, Change::Roi(None)),
            KeyCode::Char('t') => {
                let next = self.next_trigger();
                self.ask(host, Change::Trigger(next));
            }
            KeyCode::Char(' ') => self.ask(host, Change::Fire),
            _ => {}
        }
        OverlayOutcome::Keep
    }
}
