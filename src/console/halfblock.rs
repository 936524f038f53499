//! The half-block image widget: two image pixels a terminal cell, as `▀` with the upper pixel in
//! the foreground colour and the lower one in the background. It point-samples any RGB buffer
//! (with an optional coverage mask) through a [`Viewport`], marks holes (uncovered pixels inside
//! the scanned region) with a checker pattern, and draws a quadrilateral outline (the camera's
//! footprint) over it.
//!
//! Hand-rolled rather than ratatui-image's half-block path: that one resizes through `image` and
//! allocates per frame, about 25 times slower; this one keeps its scratch buffers between frames.

use ratatui::buffer::Buffer;
use ratatui::layout::Rect;

use super::color::ColorMode;

/// The upper half block.
pub const HALF_BLOCK: &str = "▀";

/// A borrowed RGB image: packed RGB8 and an optional coverage mask (0 = uncovered).
#[derive(Debug, Clone, Copy)]
pub struct ImageRef<'a> {
    pub width: u32,
    pub height: u32,
    pub rgb: &'a [u8],
    pub covered: Option<&'a [u8]>,
}

impl<'a> ImageRef<'a> {
    /// `None` if the buffers are shorter than the size says.
    pub fn new(width: u32, height: u32, rgb: &'a [u8], covered: Option<&'a [u8]>) -> Option<Self> {
        let n = width as usize * height as usize;
        if rgb.len() < 3 * n || covered.is_some_and(|c| c.len() < n) {
            return None;
        }
        Some(ImageRef {
            width,
            height,
            rgb,
            covered,
        })
    }
}

/// Which source pixels the widget shows: sub-pixel `(i, j)` of the panel (two a cell vertically)
/// samples source point `(x0 + (i + 0.5) step, y0 + (j + 0.5) step)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Viewport {
    pub x0: f64,
    pub y0: f64,
    /// Source pixels per sub-pixel.
    pub step: f64,
}

impl Viewport {
    /// The whole `src_w` x `src_h` source, centred in `cols` x `2 rows` sub-pixels.
    pub fn fit(src_w: u32, src_h: u32, cols: u16, rows: u16) -> Self {
        Self::fit_grid(src_w, src_h, cols.max(1) as usize, 2 * rows.max(1) as usize)
    }

    /// The whole source centred in a `grid_w` x `grid_h` grid of square pixels.
    pub fn fit_grid(src_w: u32, src_h: u32, grid_w: usize, grid_h: usize) -> Self {
        let (sw, sh) = (grid_w.max(1) as f64, grid_h.max(1) as f64);
        let step = (src_w as f64 / sw).max(src_h as f64 / sh).max(1e-9);
        Viewport {
            x0: src_w as f64 / 2.0 - sw * step / 2.0,
            y0: src_h as f64 / 2.0 - sh * step / 2.0,
            step,
        }
    }

    /// Source point to sub-pixel coordinates (continuous).
    #[inline]
    pub fn to_sub(&self, x: f64, y: f64) -> (f64, f64) {
        ((x - self.x0) / self.step, (y - self.y0) / self.step)
    }
}

/// Colours the widget uses besides the image itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Palette {
    /// Uncovered, outside the scanned region (and outside the source).
    pub empty: [u8; 3],
    /// The two colours of the hole checker pattern.
    pub hole: [[u8; 3]; 2],
}

impl Default for Palette {
    fn default() -> Self {
        Palette {
            empty: [20, 20, 28],
            hole: [[255, 0, 200], [110, 0, 90]],
        }
    }
}

/// What a sub-pixel shows, before colours are applied (kept for tests and the legend).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SubPixel {
    Empty,
    Covered,
    Hole,
    Outline,
}

/// A polygon in source coordinates and its colour (the camera footprint).
pub type Outline<'a> = (&'a [(f64, f64)], [u8; 3]);

/// The renderer with its reusable scratch buffers. One per preview panel.
#[derive(Debug, Default)]
pub struct HalfBlock {
    pub palette: Palette,
    /// Size of one square of the hole checker pattern in grid pixels (`(1, 1)` when 0).
    pub checker: (usize, usize),
    cols: usize,
    rows: usize,
    rgb: Vec<[u8; 3]>,
    kind: Vec<SubPixel>,
    xmap: Vec<i64>,
    col_first: Vec<u32>,
    col_last: Vec<u32>,
}

impl HalfBlock {
    pub fn new() -> Self {
        Self::default()
    }

    /// Sub-pixel grid of the last render: `(cols, rows)` with two rows a cell.
    pub fn grid(&self) -> (usize, usize) {
        (self.cols, self.rows)
    }

    /// What sub-pixel `(i, j)` showed in the last render.
    pub fn kind_at(&self, i: usize, j: usize) -> Option<SubPixel> {
        (i < self.cols && j < self.rows).then(|| self.kind[j * self.cols + i])
    }

    /// Colour of sub-pixel `(i, j)` in the last render.
    pub fn rgb_at(&self, i: usize, j: usize) -> Option<[u8; 3]> {
        (i < self.cols && j < self.rows).then(|| self.rgb[j * self.cols + i])
    }

    /// Samples `src` through `view` into the sub-pixel grid of `area`, without drawing.
    pub fn sample(&mut self, src: &ImageRef<'_>, view: &Viewport, area: Rect) {
        self.sample_grid(src, view, area.width as usize, 2 * area.height as usize);
    }

    /// The sampled grid, row-major RGB (what the kitty / sixel preview encodes).
    pub fn pixels(&self) -> &[[u8; 3]] {
        &self.rgb[..self.cols * self.rows]
    }

    /// Samples `src` through `view` into a `cols` x `rows` grid of any density (the graphics
    /// preview samples at the terminal's pixel resolution, the half-block one at two a cell).
    pub fn sample_grid(&mut self, src: &ImageRef<'_>, view: &Viewport, cols: usize, rows: usize) {
        self.cols = cols;
        self.rows = rows;
        let n = cols * rows;
        self.rgb.clear();
        self.rgb.resize(n, self.palette.empty);
        self.kind.clear();
        self.kind.resize(n, SubPixel::Empty);
        // Column -> source x once per frame; rows are mapped as they come.
        self.xmap.clear();
        let (w, h) = (src.width as i64, src.height as i64);
        for i in 0..cols {
            let x = (view.x0 + (i as f64 + 0.5) * view.step).floor() as i64;
            self.xmap.push(if (0..w).contains(&x) { x } else { -1 });
        }
        for j in 0..rows {
            let y = (view.y0 + (j as f64 + 0.5) * view.step).floor() as i64;
            if !(0..h).contains(&y) {
                continue;
            }
            let row = (y * w) as usize;
            let out = j * cols;
            for i in 0..cols {
                let x = self.xmap[i];
                if x < 0 {
                    continue;
                }
                let s = row + x as usize;
                if src.covered.is_some_and(|c| c[s] == 0) {
                    continue;
                }
                self.rgb[out + i] = [src.rgb[3 * s], src.rgb[3 * s + 1], src.rgb[3 * s + 2]];
                self.kind[out + i] = SubPixel::Covered;
            }
        }
    }

    /// Marks uncovered sub-pixels that have covered ones on both sides in their row and in their
    /// column: gaps inside the scanned region, which the operator must go back and fill.
    pub fn mark_holes(&mut self) {
        let (cols, rows) = (self.cols, self.rows);
        self.col_first.clear();
        self.col_first.resize(cols, u32::MAX);
        self.col_last.clear();
        self.col_last.resize(cols, 0);
        for j in 0..rows {
            for i in 0..cols {
                if self.kind[j * cols + i] == SubPixel::Covered {
                    self.col_first[i] = self.col_first[i].min(j as u32);
                    self.col_last[i] = j as u32;
                }
            }
        }
        for j in 0..rows {
            let row = &self.kind[j * cols..(j + 1) * cols];
            let first = row.iter().position(|&k| k == SubPixel::Covered);
            let last = row.iter().rposition(|&k| k == SubPixel::Covered);
            let (Some(first), Some(last)) = (first, last) else {
                continue;
            };
            for i in first + 1..last {
                let k = j * cols + i;
                let jj = j as u32;
                if self.kind[k] == SubPixel::Empty
                    && self.col_first[i] < jj
                    && jj < self.col_last[i]
                {
                    self.kind[k] = SubPixel::Hole;
                    let (bx, by) = (self.checker.0.max(1), self.checker.1.max(1));
                    self.rgb[k] = self.palette.hole[(i / bx + j / by) & 1];
                }
            }
        }
    }

    /// Draws a closed polygon given in source coordinates (the camera footprint).
    pub fn outline(&mut self, view: &Viewport, corners: &[(f64, f64)], rgb: [u8; 3]) {
        for k in 0..corners.len() {
            let a = view.to_sub(corners[k].0, corners[k].1);
            let b = view.to_sub(
                corners[(k + 1) % corners.len()].0,
                corners[(k + 1) % corners.len()].1,
            );
            self.line(a, b, rgb);
        }
    }

    /// As [`HalfBlock::outline`] with a square pen `width` grid pixels wide, so the footprint
    /// stays visible at pixel resolution.
    pub fn outline_width(
        &mut self,
        view: &Viewport,
        corners: &[(f64, f64)],
        rgb: [u8; 3],
        width: usize,
    ) {
        let r = width.max(1) as f64 / 2.0;
        // Parallel one-pixel lines across the pen: cheap and exact for axis-aligned edges.
        let n = width.max(1);
        for o in 0..n {
            let off = o as f64 - r + 0.5;
            for k in 0..corners.len() {
                let a = view.to_sub(corners[k].0, corners[k].1);
                let (bx, by) = corners[(k + 1) % corners.len()];
                let b = view.to_sub(bx, by);
                let (dx, dy) = (b.0 - a.0, b.1 - a.1);
                let len = dx.hypot(dy);
                if len < 1e-9 {
                    continue;
                }
                // Normal offset, plus a square cap so corners close.
                let (nx, ny) = (-dy / len * off, dx / len * off);
                let (ex, ey) = (dx / len * r, dy / len * r);
                self.line(
                    (a.0 + nx - ex, a.1 + ny - ey),
                    (b.0 + nx + ex, b.1 + ny + ey),
                    rgb,
                );
            }
        }
    }

    fn line(&mut self, a: (f64, f64), b: (f64, f64), rgb: [u8; 3]) {
        let (w, h) = (self.cols as f64, self.rows as f64);
        let Some((a, b)) = clip(a, b, w, h) else {
            return;
        };
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let steps = dx.abs().max(dy.abs()).ceil().max(1.0) as usize;
        for s in 0..=steps {
            let t = s as f64 / steps as f64;
            let (x, y) = ((a.0 + t * dx).floor(), (a.1 + t * dy).floor());
            if x >= 0.0 && y >= 0.0 && x < w && y < h {
                let k = y as usize * self.cols + x as usize;
                self.rgb[k] = rgb;
                self.kind[k] = SubPixel::Outline;
            }
        }
    }

    /// Writes the sub-pixel grid into `buf` at `area`: one `▀` a cell.
    pub fn draw(&self, area: Rect, buf: &mut Buffer, mode: ColorMode) {
        let area = area.intersection(*buf.area());
        let cols = self.cols.min(area.width as usize);
        for cy in 0..(area.height as usize).min(self.rows / 2) {
            let up = &self.rgb[2 * cy * self.cols..2 * cy * self.cols + cols];
            let down = &self.rgb[(2 * cy + 1) * self.cols..(2 * cy + 1) * self.cols + cols];
            for i in 0..cols {
                if let Some(cell) = buf.cell_mut((area.x + i as u16, area.y + cy as u16)) {
                    cell.set_symbol(HALF_BLOCK)
                        .set_fg(mode.color(up[i]))
                        .set_bg(mode.color(down[i]));
                }
            }
        }
    }

    /// Sample, mark holes (when the source has a mask), outline, draw: the whole preview frame.
    pub fn render(
        &mut self,
        src: &ImageRef<'_>,
        view: &Viewport,
        footprint: Option<Outline<'_>>,
        area: Rect,
        buf: &mut Buffer,
        mode: ColorMode,
    ) {
        self.sample(src, view, area);
        if src.covered.is_some() {
            self.mark_holes();
        }
        if let Some((corners, rgb)) = footprint {
            self.outline(view, corners, rgb);
        }
        self.draw(area, buf, mode);
    }
}

/// Liang-Barsky clip of segment `a`-`b` to `[0, w] x [0, h]`, so a footprint far off-screen (deep
/// zoom) costs nothing.
fn clip(a: (f64, f64), b: (f64, f64), w: f64, h: f64) -> Option<((f64, f64), (f64, f64))> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let mut t0: f64 = 0.0;
    let mut t1: f64 = 1.0;
    for (p, q) in [(-dx, a.0), (dx, w - a.0), (-dy, a.1), (dy, h - a.1)] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
        }
    }
    if t0 > t1 || t0.is_nan() || t1.is_nan() || !a.0.is_finite() || !b.0.is_finite() {
        return None;
    }
    Some((
        (a.0 + t0 * dx, a.1 + t0 * dy),
        (a.0 + t1 * dx, a.1 + t1 * dy),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clip_keeps_inside_and_drops_outside() {
        let (a, b) = clip((-10.0, 5.0), (20.0, 5.0), 10.0, 10.0).unwrap();
        assert_eq!((a, b), ((0.0, 5.0), (10.0, 5.0)));
        assert!(clip((-10.0, -5.0), (20.0, -5.0), 10.0, 10.0).is_none());
        assert_eq!(
            clip((1.0, 1.0), (2.0, 3.0), 10.0, 10.0),
            Some(((1.0, 1.0), (2.0, 3.0)))
        );
    }

    #[test]
    fn fit_centres_the_source() {
        // 10x5 cells are 10x10 square sub-pixels: a 2:1 image fills the width, centred vertically.
        let v = Viewport::fit(100, 50, 10, 5);
        assert_eq!(v.step, 10.0);
        assert_eq!((v.x0, v.y0), (0.0, -25.0));
        // A tall image in a wide panel: centred horizontally.
        let v = Viewport::fit(10, 20, 10, 5);
        assert_eq!(v.step, 2.0);
        assert_eq!(v.x0, -5.0);
    }
}
