//! The mosaic preview: the engine's downscaled mosaic through the half-block widget, or as a
//! kitty / sixel picture where the terminal speaks one, fitted, zoomed, panned or following the
//! camera, with the camera's footprint outlined in the colour of the track state and holes inside
//! the scanned region marked; or the live camera image.

use std::time::Instant;

use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::{Color, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Paragraph, Widget};

use crate::mosaic::TrackStatus;

use super::super::action::Focus;
use super::super::component::Component;
use super::super::graphics::{GraphicsMode, GraphicsPreview};
use super::super::halfblock::{HalfBlock, ImageRef, Viewport};
use super::super::state::ConsoleState;
use super::super::view::PreviewView;
use super::panel_block;

/// Footprint outline colour for a track state.
pub fn footprint_rgb(status: Option<TrackStatus>) -> [u8; 3] {
    match status {
        Some(TrackStatus::Ok) | None => [0, 255, 0],
        Some(TrackStatus::Weak) => [255, 255, 0],
        Some(TrackStatus::Lost) => [255, 0, 0],
    }
}

/// The preview panel with its reusable half-block renderer and graphics preview.
#[derive(Debug, Default)]
pub struct PreviewPanel {
    pub renderer: HalfBlock,
    pub graphics: GraphicsPreview,
    /// The half-block viewport of the last mosaic draw (tests check it).
    pub last_viewport: Option<Viewport>,
    /// The last draw put a kitty / sixel picture on screen (else half-blocks).
    pub drew_graphic: bool,
    /// Half-blocks whatever the mode (an overlay is open over the preview).
    pub suppress_graphics: bool,
    /// What the graphics picture was last composed from: composing runs only when this changes.
    composed_from: Option<ComposeKey>,
}

/// Everything a composed picture depends on besides the mosaic's pixels, which change only with
/// a new snapshot.
#[derive(Debug, Clone, PartialEq)]
struct ComposeKey {
    snapshots: u64,
    mode: GraphicsMode,
    grid: (usize, usize),
    live: bool,
    view: Option<Viewport>,
    footprint: Option<[(f64, f64); 4]>,
    outline: [u8; 3],
}

/// What the panel shows this frame, borrowed from the state.
struct Source<'a> {
    img: ImageRef<'a>,
    /// World -> source pixel mapping for the mosaic (`None`: the live image, fitted).
    mosaic: Option<(&'a crate::mosaic::Overview, (f64, f64))>,
}

impl PreviewPanel {
    /// A panel whose graphics preview encodes in the draw call (tests).
    pub fn with_graphics(graphics: GraphicsPreview) -> Self {
        PreviewPanel {
            graphics,
            ..Self::default()
        }
    }

    /// Title text for the state.
    fn title(state: &ConsoleState) -> String {
        if state.view.live {
            let (w, h) = state.frame_size;
            return format!(" Live camera {w}x{h} (v: mosaic) ");
        }
        let size = state
            .mosaic_size
            .map_or("empty".to_string(), |(w, h)| format!("{w}x{h} px"));
        let follow = if state.view.follow { " follow" } else { "" };
        format!(" Mosaic {size} zoom {:.1}x{follow} ", state.view.zoom)
    }

    /// Draws `src` as a kitty / sixel picture; false when none is ready (half-blocks then).
    fn draw_graphic(
        &mut self,
        state: &ConsoleState,
        src: &Source<'_>,
        inner: Rect,
        buf: &mut Buffer,
    ) -> bool {
        let g = &state.graphics;
        let cell = g.cell_px();
        let (grid, cells) = GraphicsPreview::grid_for_mode(g.mode, inner, cell);
        let now = Instant::now();
        self.graphics.poll();
        let mut view: PreviewView = state.view.clone();
        let vp = match src.mosaic {
            Some((ov, camera)) => view.viewport_grid(ov, camera, inner.width, grid),
            None => Viewport::fit_grid(src.img.width, src.img.height, grid.0, grid.1),
        };
        let key = ComposeKey {
            snapshots: state.snapshots,
            mode: g.mode,
            grid,
            live: src.mosaic.is_none(),
            view: Some(vp),
            footprint: state.footprint,
            outline: footprint_rgb(state.telemetry.status()),
        };
        // Composing costs about as much as encoding a kitty picture: only for a picture the
        // encoder can take now, and only when its inputs changed.
        if self.graphics.can_submit(now) && self.composed_from.as_ref() != Some(&key) {
            let composer = &mut self.graphics.composer;
            // Holes in squares of a half-block, so the checker reads the same in both modes.
            composer.checker = (cell.0.max(1) as usize, (cell.1 as usize / 2).max(1));
            composer.sample_grid(&src.img, &vp, grid.0, grid.1);
            if let Some((ov, _)) = src.mosaic {
                composer.mark_holes();
                if let Some(f) = state.footprint {
                    let corners = f.map(|p| PreviewView::world_to_overview(ov, p));
                    let pen = (cell.0 as usize / 4).max(2);
                    composer.outline_width(&vp, &corners, key.outline, pen);
                }
            }
            self.graphics.submit_if_changed(g.mode, cells, g.tmux());
            self.composed_from = Some(key);
        }
        self.graphics.draw(g.mode, grid, cells, inner, buf)
    }
}

impl Component for PreviewPanel {
    fn draw(&mut self, state: &ConsoleState, area: Rect, buf: &mut Buffer) {
        let mode_label = format!(" b: {} ", state.graphics.mode.label());
        let block = panel_block("", state.focus == Focus::Preview)
            .title(Self::title(state))
            .title_bottom(Line::from(vec![
                Span::styled(" ▀", Style::default().fg(Color::Rgb(255, 0, 200))),
                Span::raw(" hole  "),
                Span::styled("▀", Style::default().fg(Color::Green)),
                Span::raw(" camera "),
            ]))
            .title_bottom(Line::from(mode_label).right_aligned());
        let inner = block.inner(area);
        block.render(area, buf);
        self.drew_graphic = false;
        if inner.width == 0 || inner.height == 0 {
            return;
        }
        let mode = state.color_mode;
        let src = if state.view.live {
            match state
                .live
                .as_ref()
                .and_then(|l| ImageRef::new(l.width, l.height, &l.rgb, None))
            {
                Some(img) => Source { img, mosaic: None },
                None => {
                    Paragraph::new("no live image yet").render(inner, buf);
                    return;
                }
            }
        } else {
            let Some(ov) = &state.overview else {
                let text = if state.mosaicking {
                    "waiting for the first frame..."
                } else {
                    "mosaic empty: press Space to start mosaicking"
                };
                Paragraph::new(text).render(inner, buf);
                return;
            };
            let Some(img) = ImageRef::new(ov.width, ov.height, &ov.rgb, Some(&ov.covered)) else {
                return;
            };
            let camera = state.footprint.map_or((0.0, 0.0), |f| {
                let (sx, sy) = f.iter().fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
                (sx / 4.0, sy / 4.0)
            });
            Source {
                img,
                mosaic: Some((ov, camera)),
            }
        };
        if state.graphics.mode != GraphicsMode::HalfBlock
            && !self.suppress_graphics
            && self.draw_graphic(state, &src, inner, buf)
        {
            self.drew_graphic = true;
            return;
        }
        match src.mosaic {
            None => {
                let vp = Viewport::fit(src.img.width, src.img.height, inner.width, inner.height);
                self.renderer.render(&src.img, &vp, None, inner, buf, mode);
            }
            Some((ov, camera)) => {
                // The view is a pure function of the state; a scratch copy keeps `draw` on
                // `&ConsoleState`.
                let mut view: PreviewView = state.view.clone();
                let vp = view.viewport(ov, camera, inner.width, inner.height);
                self.last_viewport = Some(vp);
                let corners = state
                    .footprint
                    .map(|f| f.map(|p| PreviewView::world_to_overview(ov, p)));
                let outline = corners
                    .as_ref()
                    .map(|c| (&c[..], footprint_rgb(state.telemetry.status())));
                self.renderer
                    .render(&src.img, &vp, outline, inner, buf, mode);
            }
        }
    }
}
