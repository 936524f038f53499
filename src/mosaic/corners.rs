//! Shi-Tomasi corners (thesis Eq. 4-9), optionally Harris (Eq. 11): derivatives with [-1 0 1], a
//! Gaussian window, the smaller-eigenvalue image, 3x3 non-maximum suppression, a threshold relative
//! to the strongest corner, and a minimum distance between corners, strongest first.
//!
//! Written by hand because no maintained crate offers Shi-Tomasi (imageproc has Harris/FAST only),
//! and the engine needs it allocation-free on megapixel frames.

use super::config::{CornerConfig, CornerMeasure};

/// A detected corner: position in pixels and its corner measure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corner {
    pub x: u32,
    pub y: u32,
    pub strength: f32,
}

/// Corner detector with scratch images reused between calls.
#[derive(Debug, Clone)]
pub struct CornerDetector {
    config: CornerConfig,
    kernel: Vec<f32>,
    ixx: Vec<f32>,
    iyy: Vec<f32>,
    ixy: Vec<f32>,
    tmp: Vec<f32>,
    measure: Vec<f32>,
    candidates: Vec<Corner>,
    grid: Vec<Vec<(f32, f32)>>,
    /// `(width, height, margin)` the buffers were laid out for.
    geometry: (usize, usize, usize),
}

impl CornerDetector {
    pub fn new(config: CornerConfig) -> Self {
        let sigma = config.window_sigma;
        let radius = (2.5 * sigma).ceil().max(1.0) as i32;
        let kernel: Vec<f32> = (-radius..=radius)
            .map(|d| (-((d * d) as f32) / (2.0 * sigma * sigma)).exp())
            .collect();
        CornerDetector {
            config,
            kernel,
            ixx: Vec::new(),
            iyy: Vec::new(),
            ixy: Vec::new(),
            tmp: Vec::new(),
            measure: Vec::new(),
            candidates: Vec::new(),
            grid: Vec::new(),
            geometry: (0, 0, 0),
        }
    }

    /// Half-width of the Gaussian window.
    fn radius(&self) -> usize {
        self.kernel.len() / 2
    }

    /// The corner-measure image of the last [`CornerDetector::detect`] call (zero outside the region).
    pub fn measure_image(&self) -> &[f32] {
        &self.measure
    }

    /// Finds up to `max_corners` corners in `gray` (`width` x `height`), at least `margin` pixels from
    /// the border and at least `min_distance` from each other and from every point in `avoid`.
    /// Results go to `out`, strongest first.
    #[allow(clippy::too_many_arguments)]
    pub fn detect(
        &mut self,
        gray: &[u8],
        width: usize,
        height: usize,
        margin: usize,
        avoid: &[(f32, f32)],
        max_corners: usize,
        out: &mut Vec<Corner>,
    ) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2 (checked just above).
                unsafe { self.detect_avx2(gray, width, height, margin, avoid, max_corners, out) };
                return;
            }
        }
        self.detect_body(gray, width, height, margin, avoid, max_corners, out)
    }

    /// [`Self::detect`] compiled for AVX2: the same code, whose derivative, window and measure
    /// loops the compiler then vectorises 8 lanes wide instead of 4 (no FMA: the sums stay
    /// bit-identical to the baseline build). With the reordered suppression below it makes a
    /// full-frame detection about half as costly; the `engine` bench's thesis resurrect stage
    /// (a batch in 7 % of the frames) shows the figure.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn detect_avx2(
        &mut self,
        gray: &[u8],
        width: usize,
        height: usize,
        margin: usize,
        avoid: &[(f32, f32)],
        max_corners: usize,
        out: &mut Vec<Corner>,
    ) {
        self.detect_body(gray, width, height, margin, avoid, max_corners, out)
    }

    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn detect_body(
        &mut self,
        gray: &[u8],
        width: usize,
        height: usize,
        margin: usize,
        avoid: &[(f32, f32)],
        max_corners: usize,
        out: &mut Vec<Corner>,
    ) {
        out.clear();
        let n = width * height;
        if gray.len() < n || max_corners == 0 {
            return;
        }
        let r = self.radius();
        // The measure is valid where the derivative (1 px) and the window (r px) fit.
        let m = margin.max(r + 1);
        if width <= 2 * m + 2 || height <= 2 * m + 2 {
            return;
        }
        // Every pass reads only what an earlier pass of this call wrote, so the buffers are zeroed
        // only when the geometry changes (the measure image must stay zero outside the region);
        // zeroing five frame-sized f32 buffers on every call cost more than the derivatives.
        if self.geometry != (width, height, m) {
            self.geometry = (width, height, m);
            for buf in [
                &mut self.ixx,
                &mut self.iyy,
                &mut self.ixy,
                &mut self.tmp,
                &mut self.measure,
            ] {
                buf.clear();
                buf.resize(n, 0.0);
            }
        }
        // Eq. 4 and the products of Eq. 6, on rows m-r-1 .. h-m+r+1 (what the window needs).
        let (y0, y1) = (m - r, height - m + r);
        let (x0, x1) = (m - r, width - m + r);
        for y in y0..y1 {
            let row = &gray[y * width..(y + 1) * width];
            let up = &gray[(y - 1) * width..y * width];
            let down = &gray[(y + 1) * width..(y + 2) * width];
            let o = y * width;
            for x in x0..x1 {
                let ix = row[x + 1] as f32 - row[x - 1] as f32;
                let iy = down[x] as f32 - up[x] as f32;
                self.ixx[o + x] = ix * ix;
                self.iyy[o + x] = iy * iy;
                self.ixy[o + x] = ix * iy;
            }
        }
        // Separable Gaussian window (Eq. 6-7), vertical then horizontal, per product image.
        let kernel = &self.kernel;
        let mut blurred = [
            std::mem::take(&mut self.ixx),
            std::mem::take(&mut self.iyy),
            std::mem::take(&mut self.ixy),
        ];
        for img in blurred.iter_mut() {
            separable_blur(img, &mut self.tmp, width, (x0, x1), (y0, y1), kernel, m);
        }
        let [a, b, c] = blurred;
        // Eq. 9: smaller eigenvalue of [[A, C], [C, B]], or Harris (Eq. 11).
        let mut max_measure = 0.0f32;
        let harris_k = self.config.harris_k;
        for y in m..height - m {
            let o = y * width;
            for x in m..width - m {
                let (aa, bb, cc) = (a[o + x], b[o + x], c[o + x]);
                let v = match self.config.measure {
                    CornerMeasure::ShiTomasi => {
                        let half_tr = 0.5 * (aa + bb);
                        let d = 0.5 * (aa - bb);
                        half_tr - (d * d + cc * cc).sqrt()
                    }
                    CornerMeasure::Harris => aa * bb - cc * cc - harris_k * (aa + bb) * (aa + bb),
                };
                self.measure[o + x] = v;
            }
            // Lane-wise maxima vectorise (a running `f32::max` does not); the maximum is exact
            // in any order.
            let row = &self.measure[o + m..o + width - m];
            let mut lanes = [0.0f32; 8];
            let chunks = row.chunks_exact(8);
            for &v in chunks.remainder() {
                lanes[0] = if v > lanes[0] { v } else { lanes[0] };
            }
            for c in chunks {
                for (l, &v) in lanes.iter_mut().zip(c) {
                    *l = if v > *l { v } else { *l };
                }
            }
            for l in lanes {
                max_measure = if l > max_measure { l } else { max_measure };
            }
        }
        [self.ixx, self.iyy, self.ixy] = [a, b, c];
        if max_measure <= 0.0 {
            return;
        }
        // 3x3 non-maximum suppression and the relative threshold.
        let threshold = self.config.quality * max_measure;
        self.candidates.clear();
        let mm = &self.measure;
        for y in (m + 1)..(height - m - 1) {
            let up = &mm[(y - 1) * width..y * width];
            let mid = &mm[y * width..(y + 1) * width];
            let down = &mm[(y + 1) * width..(y + 2) * width];
            for x in (m + 1)..(width - m - 1) {
                let v = mid[x];
                // Ties: keep the first in raster order so a plateau yields one corner (strict
                // against the neighbours before it, non-strict after). The row neighbours go
                // first: they reject most pixels.
                if v < threshold
                    || mid[x + 1] > v
                    || mid[x - 1] >= v
                    || up[x] >= v
                    || down[x] > v
                    || up[x - 1] >= v
                    || up[x + 1] >= v
                    || down[x - 1] > v
                    || down[x + 1] > v
                {
                    continue;
                }
                self.candidates.push(Corner {
                    x: x as u32,
                    y: y as u32,
                    strength: v,
                });
            }
        }
        // Strongest first; position breaks ties so the order is deterministic.
        self.candidates.sort_unstable_by(|p, q| {
            q.strength
                .total_cmp(&p.strength)
                .then(p.y.cmp(&q.y))
                .then(p.x.cmp(&q.x))
        });
        // Minimum distance through a grid of cells of the distance's size.
        let dist = self.config.min_distance.max(1.0);
        let cell = dist;
        let gw = (width as f32 / cell).ceil() as usize + 1;
        let gh = (height as f32 / cell).ceil() as usize + 1;
        if self.grid.len() < gw * gh {
            self.grid.resize(gw * gh, Vec::new());
        }
        for g in self.grid.iter_mut() {
            g.clear();
        }
        let grid = &mut self.grid;
        let cell_of = |x: f32, y: f32| -> Option<(usize, usize)> {
            if x < 0.0 || y < 0.0 {
                return None;
            }
            let (cx, cy) = ((x / cell) as usize, (y / cell) as usize);
            (cx < gw && cy < gh).then_some((cx, cy))
        };
        for &(x, y) in avoid {
            if let Some((cx, cy)) = cell_of(x, y) {
                grid[cy * gw + cx].push((x, y));
            }
        }
        let d2 = dist * dist;
        for c in &self.candidates {
            let (x, y) = (c.x as f32, c.y as f32);
            let Some((cx, cy)) = cell_of(x, y) else {
                continue;
            };
            let mut free = true;
            'scan: for gy in cy.saturating_sub(1)..=(cy + 1).min(gh - 1) {
                for gx in cx.saturating_sub(1)..=(cx + 1).min(gw - 1) {
                    for &(px, py) in &grid[gy * gw + gx] {
                        if (px - x) * (px - x) + (py - y) * (py - y) < d2 {
                            free = false;
                            break 'scan;
                        }
                    }
                }
            }
            if free {
                grid[cy * gw + cx].push((x, y));
                out.push(*c);
                if out.len() >= max_corners {
                    break;
                }
            }
        }
    }
}

/// Blurs `img` in place with a symmetric kernel over the given region; output valid from `m` to the
/// far border minus `m`.
#[inline(always)]
fn separable_blur(
    img: &mut [f32],
    tmp: &mut [f32],
    width: usize,
    (x0, x1): (usize, usize),
    (y0, y1): (usize, usize),
    kernel: &[f32],
    _m: usize,
) {
    let r = kernel.len() / 2;
    // Vertical: rows y0+r .. y1-r, columns x0..x1, into tmp.
    for y in (y0 + r)..(y1 - r) {
        let o = y * width;
        let dst = &mut tmp[o + x0..o + x1];
        dst.fill(0.0);
        for (k, &w) in kernel.iter().enumerate() {
            let src = &img[(y + k - r) * width + x0..(y + k - r) * width + x1];
            for (d, s) in dst.iter_mut().zip(src) {
                *d += w * s;
            }
        }
    }
    // Horizontal: back into img, one shifted row slice per tap so that the loop vectorises
    // (a per-pixel dot product over the taps does not: f32 sums are not reassociated).
    for y in (y0 + r)..(y1 - r) {
        let o = y * width;
        let dst = &mut img[o + x0 + r..o + x1 - r];
        dst.fill(0.0);
        for (k, &w) in kernel.iter().enumerate() {
            let src = &tmp[o + x0 + k..o + x1 - 2 * r + k];
            for (d, s) in dst.iter_mut().zip(src) {
                *d += w * s;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn detector() -> CornerDetector {
        CornerDetector::new(CornerConfig::default())
    }

    /// A bright square on a dark background: its four corners, and nothing on its edges.
    #[test]
    fn square_has_four_corners_at_its_vertices() {
        let (w, h) = (80usize, 60usize);
        let mut img = vec![20u8; w * h];
        for y in 20..40 {
            for x in 30..55 {
                img[y * w + x] = 220;
            }
        }
        let mut out = Vec::new();
        let mut d = CornerDetector::new(CornerConfig {
            min_distance: 5.0,
            quality: 0.2,
            ..CornerConfig::default()
        });
        d.detect(&img, w, h, 4, &[], 10, &mut out);
        assert_eq!(out.len(), 4, "{out:?}");
        // Vertices at the boundary pixels: (29.5|30, 19.5|20) etc; the measure peaks within a pixel.
        for (vx, vy) in [(29.5, 19.5), (54.5, 19.5), (29.5, 39.5), (54.5, 39.5)] {
            assert!(
                out.iter()
                    .any(|c| (c.x as f32 - vx).abs() <= 1.0 && (c.y as f32 - vy).abs() <= 1.0),
                "no corner near ({vx},{vy}): {out:?}"
            );
        }
    }

    /// The eigenvalue image matches a direct evaluation of Eq. 4-9 at a point.
    #[test]
    fn measure_matches_direct_formula() {
        let (w, h) = (40usize, 40usize);
        let img: Vec<u8> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                (128.0 + 60.0 * (x * 0.7).sin() * (y * 0.45).cos()) as u8
            })
            .collect();
        let mut d = detector();
        let mut out = Vec::new();
        d.detect(&img, w, h, 5, &[], 100, &mut out);
        let (px, py) = (20usize, 17usize);
        let (mut a, mut b, mut c) = (0f64, 0f64, 0f64);
        for dy in -3i32..=3 {
            for dx in -3i32..=3 {
                let (x, y) = ((px as i32 + dx) as usize, (py as i32 + dy) as usize);
                let g = |x: usize, y: usize| img[y * w + x] as f64;
                let ix = g(x + 1, y) - g(x - 1, y);
                let iy = g(x, y + 1) - g(x, y - 1);
                let wgt = (-((dx * dx + dy * dy) as f64) / 2.0).exp();
                a += wgt * ix * ix;
                b += wgt * iy * iy;
                c += wgt * ix * iy;
            }
        }
        let expected = (a + b) / 2.0 - (((a - b) / 2.0).powi(2) + c * c).sqrt();
        let got = d.measure_image()[py * w + px] as f64;
        assert!(
            (got - expected).abs() < 1e-3 * expected.abs().max(1.0),
            "{got} vs {expected}"
        );
    }

    #[test]
    fn strongest_first_min_distance_and_avoid() {
        let (w, h) = (120usize, 90usize);
        let mut rng_state = 12345u32;
        let img: Vec<u8> = (0..w * h)
            .map(|_| {
                rng_state = rng_state.wrapping_mul(1664525).wrapping_add(1013904223);
                (rng_state >> 24) as u8
            })
            .collect();
        let mut d = CornerDetector::new(CornerConfig {
            min_distance: 10.0,
            ..CornerConfig::default()
        });
        let avoid = [(60.0f32, 45.0f32)];
        let mut out = Vec::new();
        d.detect(&img, w, h, 8, &avoid, 50, &mut out);
        assert!(!out.is_empty());
        for win in out.windows(2) {
            assert!(win[0].strength >= win[1].strength);
        }
        for (i, p) in out.iter().enumerate() {
            assert!(p.x >= 8 && p.y >= 8 && (p.x as usize) < w - 8 && (p.y as usize) < h - 8);
            let da = (p.x as f32 - 60.0).hypot(p.y as f32 - 45.0);
            assert!(da >= 10.0, "corner {p:?} too close to avoided point");
            for q in &out[i + 1..] {
                assert!((p.x as f32 - q.x as f32).hypot(p.y as f32 - q.y as f32) >= 10.0);
            }
        }
    }

    #[test]
    fn flat_image_has_no_corners() {
        let img = vec![100u8; 64 * 64];
        let mut out = Vec::new();
        detector().detect(&img, 64, 64, 4, &[], 10, &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn harris_finds_square_corners() {
        let (w, h) = (64usize, 64usize);
        let mut img = vec![0u8; w * h];
        for y in 16..48 {
            for x in 16..48 {
                img[y * w + x] = 200;
            }
        }
        let mut d = CornerDetector::new(CornerConfig {
            measure: CornerMeasure::Harris,
            min_distance: 5.0,
            quality: 0.3,
            ..CornerConfig::default()
        });
        let mut out = Vec::new();
        d.detect(&img, w, h, 4, &[], 10, &mut out);
        assert_eq!(out.len(), 4, "{out:?}");
    }
}
