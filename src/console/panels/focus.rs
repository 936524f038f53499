//! The focus view (thesis sec. 5.4, key `z`): the nine-area collage of the live frame (corners,
//! edge midpoints, centre) at 1:1 or 2:1 in half-blocks, each area with its sharpness figure and
//! its best so far, the mean over the nine, and a tilt hint when the corners disagree.
//!
//! Frames come from the engine link's tap (the newest raw frame, copied by the capture thread),
//! so the view never slows capture down. The figure is [`crate::imaging::sharpness`]'s
//! contrast-normalised Tenengrad. With the simulated camera the focus ring and the head's tilt
//! can be turned here (`[` `]`, `{` `}`, `(` `)`), to practise and to test the view.

use crossterm::event::{KeyCode, KeyEvent};
use ratatui::buffer::Buffer;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Borders, Clear, Paragraph, Widget};

use crate::imaging::sharpness::{FocusReport, FocusTracker, AREA_NAMES, MIN_CONTRAST};
use crate::imaging::{DemosaicMethod, Frame, FramePipeline};
use crate::sim::FocusField;

use super::super::component::{Overlay, OverlayHost, OverlayOutcome};
use super::super::halfblock::{HalfBlock, ImageRef, Viewport};
use super::super::state::ConsoleState;

/// Steps of the simulated focus ring and tilt, in blur radius (camera pixels).
pub const RING_STEP_PX: f64 = 0.5;

/// One area's pixels as demosaiced (RGB8, frame pixels).
#[derive(Debug, Clone, Default)]
struct Crop {
    width: u32,
    height: u32,
    rgb: Vec<u8>,
}

/// The focus view overlay.
pub struct FocusOverlay {
    tracker: FocusTracker,
    pipeline: FramePipeline,
    crops: Vec<Crop>,
    /// Screen cells per frame pixel horizontally: 1 (1:1) or 2 (2:1).
    magnify: u32,
    started: bool,
    error: Option<String>,
    blocks: Vec<HalfBlock>,
}

impl Default for FocusOverlay {
    fn default() -> Self {
        Self::new()
    }
}

impl FocusOverlay {
    pub fn new() -> Self {
        FocusOverlay {
            tracker: FocusTracker::new(),
            pipeline: FramePipeline::new(DemosaicMethod::Bilinear, None),
            crops: vec![Crop::default(); 9],
            magnify: 1,
            started: false,
            error: None,
            blocks: (0..9).map(|_| HalfBlock::new()).collect(),
        }
    }

    /// The figures so far (for tests and the wizard's focus step).
    pub fn tracker(&self) -> &FocusTracker {
        &self.tracker
    }

    /// Measures one raw frame and keeps its nine areas for the collage.
    pub fn take_frame(&mut self, frame: &Frame) {
        let report = match FocusReport::of_frame(frame) {
            Ok(r) => r,
            Err(e) => {
                self.error = Some(e.to_string());
                return;
            }
        };
        match self.pipeline.process(frame) {
            Ok(out) => {
                for (i, crop) in self.crops.iter_mut().enumerate() {
                    let (x, y, w, h) = report.frame_area(i);
                    let (w, h) = (w.min(out.width - x), h.min(out.height - y));
                    crop.width = w;
                    crop.height = h;
                    crop.rgb.clear();
                    for row in y..y + h {
                        let start = 3 * (row as usize * out.width as usize + x as usize);
                        crop.rgb
                            .extend_from_slice(&out.rgb[start..start + 3 * w as usize]);
                    }
                }
                self.error = None;
            }
            Err(e) => self.error = Some(e.to_string()),
        }
        self.tracker.update(report);
    }

    fn close(&mut self, host: &mut OverlayHost<'_>) {
        if let Some(e) = host.engine {
            e.set_frame_tap(false);
        }
    }

    /// Turns the simulated focus ring or tilts the head (`None` without the simulated camera).
    fn turn(host: &mut OverlayHost<'_>, change: impl Fn(&mut FocusField)) -> Option<FocusField> {
        let control = host.rig.mock.as_ref()?;
        let mut f = control.focus_field();
        change(&mut f);
        control.set_focus_field(f);
        Some(f)
    }

    /// The status line: mean, best mean, and the tilt hint.
    fn summary(&self) -> Line<'static> {
        let Some(last) = self.tracker.last() else {
            return Line::from("waiting for frames...");
        };
        let mean = last.mean();
        let best = self.tracker.best_mean();
        let at_best = best > 0.0 && mean >= 0.97 * best;
        let mut spans = vec![
            Span::styled(
                format!(" mean {mean:.3} "),
                Style::default().add_modifier(Modifier::BOLD),
            ),
            Span::raw(format!("best {best:.3} ")),
            if at_best {
                Span::styled("at best ", Style::default().fg(Color::Green))
            } else {
                Span::styled(
                    format!("{:.0} % of best ", 100.0 * mean / best.max(1e-12)),
                    Style::default().fg(Color::Yellow),
                )
            },
        ];
        if let Some(t) = self.tracker.tilt() {
            let style = if t.tilted() {
                Style::default().fg(Color::Black).bg(Color::Yellow)
            } else {
                Style::default().fg(Color::Green)
            };
            spans.push(Span::styled(t.text(), style));
        }
        Line::from(spans)
    }

    fn draw_tile(&mut self, i: usize, area: Rect, buf: &mut Buffer, state: &ConsoleState) {
        let last = self.tracker.last();
        let fig = last.map(|r| r.figures[i]);
        let title = match fig {
            Some(s) => {
                let low = if s.contrast < MIN_CONTRAST {
                    " low contrast"
                } else {
                    ""
                };
                format!(
                    " {} {:.3} (best {:.3}){low} ",
                    AREA_NAMES[i],
                    s.figure,
                    self.tracker.best(i)
                )
            }
            None => format!(" {} ", AREA_NAMES[i]),
        };
        let best = self.tracker.best(i);
        let near_best = fig.is_some_and(|s| best > 0.0 && s.figure >= 0.97 * best);
        let block = Block::default()
            .borders(Borders::ALL)
            .border_style(Style::default().fg(if near_best {
                Color::Green
            } else {
                Color::DarkGray
            }))
            .title(title);
        let inner = block.inner(area);
        block.render(area, buf);
        let crop = &self.crops[i];
        let Some(src) = ImageRef::new(crop.width, crop.height, &crop.rgb, None) else {
            return;
        };
        if crop.width == 0 || inner.width == 0 || inner.height == 0 {
            return;
        }
        // 1:1 is one frame pixel a sub-pixel (a cell is one wide and two tall): the middle of
        // the area that fits; 2:1 doubles it.
        let step = 1.0 / self.magnify as f64;
        let (cols, rows) = (inner.width as f64, 2.0 * inner.height as f64);
        let view = Viewport {
            x0: crop.width as f64 / 2.0 - cols * step / 2.0,
            y0: crop.height as f64 / 2.0 - rows * step / 2.0,
            step,
        };
        let hb = &mut self.blocks[i];
        hb.sample(&src, &view, inner);
        hb.draw(inner, buf, state.color_mode);
    }
}

impl super::super::component::Component for FocusOverlay {
    fn draw(&mut self, state: &ConsoleState, area: Rect, buf: &mut Buffer) {
        Clear.render(area, buf);
        let block = Block::default()
            .borders(Borders::ALL)
            .border_style(
                Style::default()
                    .fg(Color::Cyan)
                    .add_modifier(Modifier::BOLD),
            )
            .title(format!(
                " Focus view · nine areas at {}:1 · frame {} ",
                self.magnify,
                self.tracker.frames()
            ))
            .title_bottom(
                " r reset best · m 1:1/2:1 · sim: [ ] focus, { } tilt L/R, ( ) tilt T/B · Esc close ",
            );
        let inner = block.inner(area);
        block.render(area, buf);
        let [grid, status] =
            Layout::vertical([Constraint::Min(6), Constraint::Length(2)]).areas(inner);
        let rows = Layout::vertical([Constraint::Ratio(1, 3); 3]).split(grid);
        for (r, row) in rows.iter().enumerate() {
            let cells = Layout::horizontal([Constraint::Ratio(1, 3); 3]).split(*row);
            for (c, cell) in cells.iter().enumerate() {
                self.draw_tile(3 * r + c, *cell, buf, state);
            }
        }
        let mut lines = vec![self.summary()];
        if let Some(e) = &self.error {
            lines.push(Line::styled(e.clone(), Style::default().fg(Color::Red)));
        }
        Paragraph::new(lines).render(status, buf);
    }
}

impl Overlay for FocusOverlay {
    fn key(&mut self, key: KeyEvent, host: &mut OverlayHost<'_>) -> OverlayOutcome {
        let ring = |d: f64| move |f: &mut FocusField| f.defocus_px += d;
        let tilt_x = |d: f64| move |f: &mut FocusField| f.tilt_x_px += d;
        let tilt_y = |d: f64| move |f: &mut FocusField| f.tilt_y_px += d;
        let s = RING_STEP_PX;
        let turned = match key.code {
            KeyCode::Esc | KeyCode::Char('z') | KeyCode::Char('q') => {
                self.close(host);
                return OverlayOutcome::Close;
            }
            KeyCode::Char('r') => {
                self.tracker.reset();
                host.state.info("focus view: best values reset");
                return OverlayOutcome::Keep;
            }
            KeyCode::Char('m') => {
                self.magnify = if self.magnify == 1 { 2 } else { 1 };
                return OverlayOutcome::Keep;
            }
            KeyCode::Char('[') => Self::turn(host, ring(-s)),
            KeyCode::Char(']') => Self::turn(host, ring(s)),
            KeyCode::Char('{') => Self::turn(host, tilt_x(-s)),
            KeyCode::Char('}') => Self::turn(host, tilt_x(s)),
            KeyCode::Char('(') => Self::turn(host, tilt_y(-s)),
            KeyCode::Char(')') => Self::turn(host, tilt_y(s)),
            _ => return OverlayOutcome::Keep,
        };
        match turned {
            Some(f) => host.state.info(format!(
                "simulated lens: defocus {:+.1} px, tilt {:+.1} / {:+.1} px",
                f.defocus_px, f.tilt_x_px, f.tilt_y_px
            )),
            None => host
                .state
                .info("the focus ring is on the lens: only the simulated one turns from here"),
        }
        OverlayOutcome::Keep
    }

    fn tick(&mut self, host: &mut OverlayHost<'_>) {
        let Some(engine) = host.engine else {
            return;
        };
        if !self.started {
            self.started = true;
            engine.set_frame_tap(true);
        }
        if let Some(frame) = engine.tapped_frame() {
            self.take_frame(&frame);
        }
    }

    fn area(&self, screen: Rect) -> Rect {
        super::super::component::centered(screen, 96, 94)
    }
}
