//! Layout and drawing: where each panel goes on screens from 80x24 up, the bottom bar, and the
//! overlay on top. Drawing reads the state; the only thing it tells the app is the preview size.

use ratatui::buffer::Buffer;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Paragraph, Widget};

use super::app::App;
use super::component::Component;
use super::panels::camera::CameraPanel;
use super::panels::histogram::HistogramPanel;
use super::panels::light::LightPanel;
use super::panels::log::LogPanel;
use super::panels::preview::PreviewPanel;
use super::panels::status::StatusPanel;
use super::state::ConsoleState;

/// Where everything goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Areas {
    pub camera: Rect,
    pub light: Rect,
    pub histogram: Rect,
    pub preview: Rect,
    pub status: Rect,
    pub log: Rect,
    pub bar: Rect,
}

impl Areas {
    /// The preview's drawable cells (inside its border).
    pub fn preview_inner(&self) -> Rect {
        inner(self.preview)
    }
}

fn inner(r: Rect) -> Rect {
    Rect::new(
        r.x + 1,
        r.y + 1,
        r.width.saturating_sub(2),
        r.height.saturating_sub(2),
    )
}

/// The screen layout: devices on the left, preview and feedback on the right, a bar below.
pub fn layout(area: Rect) -> Areas {
    let [main, bar] = Layout::vertical([Constraint::Min(1), Constraint::Length(1)]).areas(area);
    let left_w = (area.width * 45 / 100).clamp(40.min(area.width), 64);
    let [left, right] =
        Layout::horizontal([Constraint::Length(left_w), Constraint::Min(1)]).areas(main);
    let hist_h = (main.height / 3).clamp(6, 14);
    let [camera, light, histogram] = Layout::vertical([
        Constraint::Min(5),
        Constraint::Length(7),
        Constraint::Length(hist_h),
    ])
    .areas(left);
    let log_h = (main.height / 6).clamp(3, 12);
    let [preview, status, log] = Layout::vertical([
        Constraint::Min(4),
        Constraint::Length(9),
        Constraint::Length(log_h),
    ])
    .areas(right);
    Areas {
        camera,
        light,
        histogram,
        preview,
        status,
        log,
        bar,
    }
}

/// The bottom bar: the last notice, else the main keys.
pub fn bar_line(state: &ConsoleState) -> Line<'static> {
    let mut line = notice_line(state);
    if let Some(r) = &state.recording {
        let rec = format!(" ● REC {} frames, {} dropped ", r.written, r.dropped);
        let style = if r.dropped > 0 {
            Style::default().fg(Color::Black).bg(Color::Yellow)
        } else {
            Style::default().fg(Color::White).bg(Color::Red)
        };
        line.spans.insert(0, Span::styled(rec, style));
    }
    line
}

fn notice_line(state: &ConsoleState) -> Line<'static> {
    if let Some(job) = &state.devices_busy {
        return Line::styled(
            format!(" devices busy: {job}… (keys wait) "),
            Style::default().fg(Color::Black).bg(Color::Yellow),
        );
    }
    match &state.notice {
        Some(n) => Line::styled(
            n.text.clone(),
            if n.error {
                Style::default().fg(Color::Black).bg(Color::Red)
            } else {
                Style::default().fg(Color::Black).bg(Color::Green)
            },
        ),
        None => Line::from(vec![
            Span::styled(" ? ", Style::default().fg(Color::Black).bg(Color::Cyan)),
            Span::raw(
                " help  Space start/pause  s save  v live  f fit  F follow  Tab focus  q quit",
            ),
        ]),
    }
}

/// The panels, kept between frames (they hold scratch buffers and scroll state).
#[derive(Debug, Default)]
pub struct Ui {
    pub camera: CameraPanel,
    pub light: LightPanel,
    pub histogram: HistogramPanel,
    pub preview: PreviewPanel,
    pub status: StatusPanel,
    pub log: LogPanel,
    /// An overlay covered the screen at the last draw.
    overlay_was_open: bool,
}

impl Ui {
    pub fn new() -> Self {
        Self::default()
    }

    /// Draws the whole screen into `buf`.
    pub fn draw(&mut self, app: &mut App, area: Rect, buf: &mut Buffer) {
        let a = layout(area);
        let pi = a.preview_inner();
        // A sharper preview needs a larger overview from the engine.
        app.state.view.density = app.state.graphics.density();
        app.preview_area(pi.width, pi.height);
        // Pictures would cover the overlay's text: half-blocks while one is open.
        self.preview.suppress_graphics = app.overlay_open();
        let state = &app.state;
        self.camera.draw(state, a.camera, buf);
        self.light.draw(state, a.light, buf);
        self.histogram.draw(state, a.histogram, buf);
        self.preview.draw(state, a.preview, buf);
        self.status.draw(state, a.status, buf);
        self.log.draw(state, a.log, buf);
        Paragraph::new(bar_line(state)).render(a.bar, buf);
        let open = app.overlay_open();
        if self.overlay_was_open && !open && self.preview.drew_graphic {
            // The overlay overdrew the picture, whose cells the buffer diff skips.
            app.state.graphics.full_redraw = true;
        }
        self.overlay_was_open = open;
        app.draw_overlay(area, buf);
        app.count_draw();
    }
}
