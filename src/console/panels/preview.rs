//! The mosaic preview: the engine's downscaled mosaic through the half-block widget, fitted,
//! zoomed, panned or following the camera, with the camera's footprint outlined in the colour of
//! the track state and holes inside the scanned region marked; or the live camera image.

use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::{Color, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Paragraph, Widget};

use crate::mosaic::TrackStatus;

use super::super::action::Focus;
use super::super::component::Component;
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

/// The preview panel with its reusable half-block renderer.
#[derive(Debug, Default)]
pub struct PreviewPanel {
    pub renderer: HalfBlock,
    /// The viewport of the last mosaic draw (tests check it).
    pub last_viewport: Option<Viewport>,
}

impl PreviewPanel {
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
}

impl Component for PreviewPanel {
    fn draw(&mut self, state: &ConsoleState, area: Rect, buf: &mut Buffer) {
        let block = panel_block("", state.focus == Focus::Preview)
            .title(Self::title(state))
            .title_bottom(Line::from(vec![
                Span::styled(" ▀", Style::default().fg(Color::Rgb(255, 0, 200))),
                Span::raw(" hole  "),
                Span::styled("▀", Style::default().fg(Color::Green)),
                Span::raw(" camera "),
            ]));
        let inner = block.inner(area);
        block.render(area, buf);
        if inner.width == 0 || inner.height == 0 {
            return;
        }
        let mode = state.color_mode;
        if state.view.live {
            match state
                .live
                .as_ref()
                .and_then(|l| ImageRef::new(l.width, l.height, &l.rgb, None))
            {
                Some(img) => {
                    let vp = Viewport::fit(img.width, img.height, inner.width, inner.height);
                    self.renderer.render(&img, &vp, None, inner, buf, mode);
                }
                None => Paragraph::new("no live image yet").render(inner, buf),
            }
            return;
        }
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
        // The view is a pure function of the state; a scratch copy keeps `draw` on `&ConsoleState`.
        let mut view: PreviewView = state.view.clone();
        let vp = view.viewport(ov, camera, inner.width, inner.height);
        self.last_viewport = Some(vp);
        let corners = state
            .footprint
            .map(|f| f.map(|p| PreviewView::world_to_overview(ov, p)));
        let outline = corners
            .as_ref()
            .map(|c| (&c[..], footprint_rgb(state.telemetry.status())));
        self.renderer.render(&img, &vp, outline, inner, buf, mode);
    }
}
