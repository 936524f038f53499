//! What part of the mosaic the preview shows: fit the whole mosaic, zoom, pan, or follow the
//! camera; and how large an overview to ask the engine for so that a zoomed view stays sharp.

use super::halfblock::Viewport;
use crate::mosaic::Overview;

/// Largest overview side requested from the engine, pixels (bounds its per-snapshot cost).
pub const MAX_OVERVIEW_SIDE: u32 = 2048;
/// Zoom range, relative to "fit".
pub const MIN_ZOOM: f64 = 1.0;
pub const MAX_ZOOM: f64 = 32.0;

/// The preview's view state, in world coordinates so it survives the mosaic growing.
#[derive(Debug, Clone, PartialEq)]
pub struct PreviewView {
    /// 1 = the whole mosaic fits the panel.
    pub zoom: f64,
    /// World point at the panel centre when panned; `None` = the mosaic's centre.
    pub center: Option<(f64, f64)>,
    /// Keep the camera's footprint centred.
    pub follow: bool,
    /// Show the live camera image instead of the mosaic.
    pub live: bool,
    /// Image pixels a terminal cell shows, across and down: `(1, 2)` for half-blocks, the font's
    /// cell size in pixels for kitty / sixel graphics (so the overview asked of the engine is
    /// sharp enough).
    pub density: (f64, f64),
    /// World pixels per sub-pixel of the last view (for panning by cells).
    last_world_per_sub: f64,
}

impl Default for PreviewView {
    fn default() -> Self {
        PreviewView {
            zoom: 1.0,
            center: None,
            follow: false,
            live: false,
            density: (1.0, 2.0),
            last_world_per_sub: 1.0,
        }
    }
}

impl PreviewView {
    pub fn fit(&mut self) {
        self.zoom = 1.0;
        self.center = None;
        self.follow = false;
    }

    pub fn zoom_by(&mut self, factor: f64) {
        self.zoom = (self.zoom * factor).clamp(MIN_ZOOM, MAX_ZOOM);
    }

    /// Moves the view by whole cells (a cell is one sub-pixel wide and two tall); stops following.
    pub fn pan_cells(&mut self, dx: f64, dy: f64, current_center: (f64, f64)) {
        let c = self.center.unwrap_or(current_center);
        let s = self.last_world_per_sub;
        self.center = Some((c.0 + dx * s, c.1 + 2.0 * dy * s));
        self.follow = false;
    }

    pub fn toggle_follow(&mut self) {
        self.follow = !self.follow;
        if self.follow && self.zoom <= 1.0 {
            // Following a fitted mosaic moves nothing; zoom in so it means something.
            self.zoom = 4.0;
        }
    }

    /// Overview size to ask the engine for, for a `cols` x `rows` cell panel: the panel's
    /// sub-pixels (at [`PreviewView::density`]) times the zoom (so a zoomed view is not
    /// upsampled), capped.
    pub fn overview_request(&self, cols: u16, rows: u16) -> (u32, u32) {
        let z = if self.live { 1.0 } else { self.zoom };
        let (dx, dy) = (self.density.0.max(1.0), self.density.1.max(1.0));
        let w = (cols.max(1) as f64 * dx * z).round() as u32;
        let h = (rows.max(1) as f64 * dy * z).round() as u32;
        let k = (w.max(h) as f64 / MAX_OVERVIEW_SIDE as f64).max(1.0);
        (
            ((w as f64 / k) as u32).max(1),
            ((h as f64 / k) as u32).max(1),
        )
    }

    /// World point at the panel centre for this overview and camera position.
    pub fn world_center(&self, ov: &Overview, camera: (f64, f64)) -> (f64, f64) {
        if self.follow {
            return camera;
        }
        self.center.unwrap_or((
            ov.origin_x + ov.width as f64 * ov.scale / 2.0,
            ov.origin_y + ov.height as f64 * ov.scale / 2.0,
        ))
    }

    /// The viewport over `ov`'s pixels for a `cols` x `rows` cell panel.
    pub fn viewport(
        &mut self,
        ov: &Overview,
        camera: (f64, f64),
        cols: u16,
        rows: u16,
    ) -> Viewport {
        self.viewport_grid(ov, camera, cols, (cols as usize, 2 * rows as usize))
    }

    /// The viewport over `ov`'s pixels for a panel `cols` cells wide sampled as a `grid` of
    /// square pixels (`(cols, 2 rows)` for half-blocks, the panel's pixel size for graphics).
    pub fn viewport_grid(
        &mut self,
        ov: &Overview,
        camera: (f64, f64),
        cols: u16,
        grid: (usize, usize),
    ) -> Viewport {
        let (sw, sh) = (grid.0.max(1) as f64, grid.1.max(1) as f64);
        let world_w = ov.width as f64 * ov.scale;
        let world_h = ov.height as f64 * ov.scale;
        let fit = (world_w / sw).max(world_h / sh).max(1e-9);
        let wps = fit / self.zoom.max(MIN_ZOOM);
        // Panning goes by cells whatever the grid's density.
        self.last_world_per_sub = wps * sw / cols.max(1) as f64;
        let (cx, cy) = self.world_center(ov, camera);
        Viewport {
            x0: (cx - sw * wps / 2.0 - ov.origin_x) / ov.scale,
            y0: (cy - sh * wps / 2.0 - ov.origin_y) / ov.scale,
            step: wps / ov.scale,
        }
    }

    /// World point to overview pixel coordinates.
    pub fn world_to_overview(ov: &Overview, p: (f64, f64)) -> (f64, f64) {
        (
            (p.0 - ov.origin_x) / ov.scale,
            (p.1 - ov.origin_y) / ov.scale,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ov(w: u32, h: u32, origin: (f64, f64), scale: f64) -> Overview {
        Overview {
            width: w,
            height: h,
            rgb: vec![0; (w * h * 3) as usize],
            covered: vec![0; (w * h) as usize],
            origin_x: origin.0,
            origin_y: origin.1,
            scale,
        }
    }

    #[test]
    fn fit_zoom_follow() {
        let o = ov(100, 50, (-500.0, -250.0), 10.0);
        let mut v = PreviewView::default();
        let vp = v.viewport(&o, (0.0, 0.0), 100, 25);
        assert_eq!(
            vp,
            Viewport {
                x0: 0.0,
                y0: 0.0,
                step: 1.0
            }
        );
        v.zoom_by(2.0);
        let vp = v.viewport(&o, (0.0, 0.0), 100, 25);
        // Half the world across the panel, centred on the mosaic's centre.
        assert_eq!(
            vp,
            Viewport {
                x0: 25.0,
                y0: 12.5,
                step: 0.5
            }
        );
        v.toggle_follow();
        let vp = v.viewport(&o, (100.0, 0.0), 100, 25);
        assert!((vp.x0 - 35.0).abs() < 1e-9 && (vp.y0 - 12.5).abs() < 1e-9);
        // Panning one cell right moves by one sub-pixel's worth of world and stops following.
        v.pan_cells(1.0, 0.0, (100.0, 0.0));
        assert!(!v.follow);
        assert_eq!(v.center, Some((105.0, 0.0)));
        v.fit();
        assert_eq!(v.zoom, 1.0);
    }

    #[test]
    fn overview_request_scales_and_caps() {
        let mut v = PreviewView::default();
        assert_eq!(v.overview_request(100, 30), (100, 60));
        v.zoom_by(4.0);
        assert_eq!(v.overview_request(100, 30), (400, 240));
        v.zoom_by(8.0);
        let (w, h) = v.overview_request(100, 30);
        assert!(w <= MAX_OVERVIEW_SIDE && h <= MAX_OVERVIEW_SIDE && w > h);
    }
}
