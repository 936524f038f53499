//! The light panel: the four grazing segments of the square light around the ring light, in their
//! physical layout, each with its level (0..steps-1) as a gauge; the controller's currents, faults
//! and watchdog below.

use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Paragraph, Widget};

use crate::device::light::{Fault, Segment, Status};

use super::super::action::Focus;
use super::super::component::Component;
use super::super::state::ConsoleState;
use super::panel_block;

/// Segment order of the light panel's selection (Up/Down).
pub const SELECTION: [Segment; 5] = Segment::ALL;

/// A level gauge, half a cell a step (`████▌░░░ 09` for level 9 of 16 steps).
pub fn gauge(level: u8, steps: u8) -> String {
    let top = steps.saturating_sub(1).max(1) as usize;
    let l = (level as usize).min(top);
    let cells = top.div_ceil(2);
    let mut g = "█".repeat(l / 2);
    if l % 2 == 1 {
        g.push('▌');
    }
    let used = l.div_ceil(2);
    g.push_str(&"░".repeat(cells - used));
    format!("{g} {level:02}")
}

fn fault_text(f: Fault) -> &'static str {
    match f {
        Fault::None => "",
        Fault::OpenCircuit => "OPEN",
        Fault::Short => "SHORT",
        Fault::ReversePolarity => "REVERSED",
        Fault::OverTemperature => "HOT",
    }
}

/// One status line: watchdog flags and any faulted channel.
pub fn status_text(status: &Status) -> (String, bool) {
    let mut parts = Vec::new();
    let mut bad = false;
    for (ch, c) in status.channels().iter().enumerate() {
        if c.fault != Fault::None {
            parts.push(format!("ch{ch} {}", fault_text(c.fault)));
            bad = true;
        }
    }
    if status.flags & Status::WATCHDOG_TRIPPED != 0 {
        parts.push("WATCHDOG TRIPPED".into());
        bad = true;
    }
    let total: u32 = status.channels().iter().map(|c| c.current_ma as u32).sum();
    parts.insert(0, format!("{total} mA"));
    if status.rx_errors > 0 {
        parts.push(format!("rx errors {}", status.rx_errors));
    }
    (parts.join(", "), bad)
}

#[derive(Debug, Default)]
pub struct LightPanel;

impl Component for LightPanel {
    fn draw(&mut self, state: &ConsoleState, area: Rect, buf: &mut Buffer) {
        let focused = state.focus == Focus::Light;
        let title = format!(" Light: {} ", state.light.controller);
        let block = panel_block(&title, focused);
        let l = &state.light;
        let sel = SELECTION.get(state.light_selected).copied();
        let item = |s: Segment, label: &str| -> Span<'static> {
            let text = format!("{label} {}", gauge(l.levels[s], l.steps));
            let mut style = if l.levels[s] > 0 {
                Style::default().fg(Color::Yellow)
            } else {
                Style::default().fg(Color::DarkGray)
            };
            if sel == Some(s) {
                style = style.add_modifier(if focused {
                    Modifier::REVERSED
                } else {
                    Modifier::BOLD
                });
            }
            Span::styled(text, style)
        };
        let edit = match (&state.edit, focused) {
            (Some(t), true) => format!("  level = {t}_"),
            _ => String::new(),
        };
        let mut lines = vec![
            Line::from(vec![Span::raw("       "), item(Segment::North, "N")]),
            Line::from(vec![
                item(Segment::West, "W"),
                Span::raw("   "),
                item(Segment::East, "E"),
            ]),
            Line::from(vec![
                Span::raw("  ring "),
                item(Segment::Ring, "R"),
                Span::raw(edit),
            ]),
            Line::from(vec![Span::raw("       "), item(Segment::South, "S")]),
        ];
        match (&l.error, &l.status) {
            (Some(e), _) => lines.push(Line::styled(e.clone(), Style::default().fg(Color::Red))),
            (None, Some(s)) => {
                let (text, bad) = status_text(s);
                let style = if bad {
                    Style::default().fg(Color::Red).add_modifier(Modifier::BOLD)
                } else {
                    Style::default().fg(Color::Green)
                };
                lines.push(Line::styled(text, style));
            }
            (None, None) => lines.push(Line::raw("status: -")),
        }
        Paragraph::new(lines).block(block).render(area, buf);
    }
}
