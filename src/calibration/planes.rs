//! Frames split into single-colour planes (the four Bayer sites, one gray plane, or R, G and B),
//! and the plane kernels the calibration measures with: box and Gaussian local-linear smoothing,
//! block means and robust statistics.
//!
//! Working per Bayer site keeps each plane a single colour sampled on a regular grid, so that
//! smoothing never mixes channels and the result maps back one gain per raw pixel.

use crate::imaging::{BayerPattern, Frame, PixelFormat};

use super::CalibrationError;

/// How a frame's pixels are split into planes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// Four site planes in the order (0,0), (1,0), (0,1), (1,1) of the 2x2 block, each `w/2 x h/2`.
    Bayer(BayerPattern),
    /// One full-size plane.
    Gray,
    /// R, G, B full-size planes (rgb8 frames, and yuv420p after conversion).
    Rgb,
}

impl Layout {
    pub fn of(format: PixelFormat) -> Layout {
        match format {
            PixelFormat::Bayer8(p) => Layout::Bayer(p),
            PixelFormat::Gray8 => Layout::Gray,
            PixelFormat::Rgb8 | PixelFormat::Yuv420p => Layout::Rgb,
        }
    }

    pub fn plane_count(self) -> usize {
        match self {
            Layout::Bayer(_) => 4,
            Layout::Gray => 1,
            Layout::Rgb => 3,
        }
    }

    /// Colour channel (0 R, 1 G, 2 B) of plane `k`; a gray plane counts as green.
    pub fn channel(self, k: usize) -> usize {
        match self {
            Layout::Bayer(p) => crate::imaging::channel_index(p.sites()[k & 3]),
            Layout::Gray => 1,
            Layout::Rgb => k.min(2),
        }
    }

    /// Gains a pixel in the flat field this layout produces.
    pub fn flat_channels(self) -> usize {
        match self {
            Layout::Rgb => 3,
            _ => 1,
        }
    }
}

/// A frame as float planes.
#[derive(Debug, Clone, PartialEq)]
pub struct Planes {
    pub layout: Layout,
    /// Frame size.
    pub frame_w: u32,
    pub frame_h: u32,
    /// Plane size.
    pub w: usize,
    pub h: usize,
    pub planes: Vec<Vec<f32>>,
}

impl Planes {
    /// Splits a frame. Bayer frames must have even sides (every camera's do).
    pub fn from_frame(frame: &Frame) -> Result<Planes, CalibrationError> {
        let layout = Layout::of(frame.format);
        let (fw, fh) = (frame.width as usize, frame.height as usize);
        let expected = frame.format.buffer_len(frame.width, frame.height);
        if frame.data.len() != expected {
            return Err(CalibrationError::Frame {
                sequence: frame.sequence,
                reason: format!("{} bytes, expected {expected}", frame.data.len()),
            });
        }
        let planes = match layout {
            Layout::Bayer(_) => {
                if fw % 2 != 0 || fh % 2 != 0 {
                    return Err(CalibrationError::Frame {
                        sequence: frame.sequence,
                        reason: format!("Bayer frame of odd size {fw}x{fh}"),
                    });
                }
                let (w, h) = (fw / 2, fh / 2);
                let mut planes = vec![vec![0f32; w * h]; 4];
                for y in 0..fh {
                    let row = &frame.data[y * fw..(y + 1) * fw];
                    let py = y / 2;
                    for (x, &v) in row.iter().enumerate() {
                        let k = (y & 1) * 2 + (x & 1);
                        planes[k][py * w + x / 2] = v as f32;
                    }
                }
                planes
            }
            Layout::Gray => vec![frame.data.iter().map(|&v| v as f32).collect()],
            Layout::Rgb => {
                let rgb = match frame.format {
                    PixelFormat::Yuv420p => {
                        let mut rgb = vec![0u8; 3 * fw * fh];
                        crate::imaging::yuv420p_to_rgb(
                            &frame.data,
                            frame.width,
                            frame.height,
                            &mut rgb,
                        )
                        .map_err(|e| CalibrationError::Frame {
                            sequence: frame.sequence,
                            reason: e.to_string(),
                        })?;
                        rgb
                    }
                    _ => frame.data.clone(),
                };
                let mut planes: Vec<Vec<f32>> =
                    (0..3).map(|_| Vec::with_capacity(fw * fh)).collect();
                for px in rgb.chunks_exact(3) {
                    for c in 0..3 {
                        planes[c].push(px[c] as f32);
                    }
                }
                planes
            }
        };
        let (w, h) = match layout {
            Layout::Bayer(_) => (fw / 2, fh / 2),
            _ => (fw, fh),
        };
        Ok(Planes {
            layout,
            frame_w: frame.width,
            frame_h: frame.height,
            w,
            h,
            planes,
        })
    }

    /// The frame bytes in the flat field's layout (raw for Bayer and gray, packed RGB otherwise),
    /// for a dark frame.
    pub fn to_flat_layout_u8(&self) -> Vec<u8> {
        self.interleave(|_, v| v.round().clamp(0.0, 255.0) as u8)
    }

    /// Interleaves plane values back into the frame's pixel order (one value a raw pixel, or
    /// packed RGB), mapping each through `f(plane, value)`.
    pub fn interleave<T: Copy + Default>(&self, f: impl Fn(usize, f32) -> T) -> Vec<T> {
        let (fw, fh) = (self.frame_w as usize, self.frame_h as usize);
        match self.layout {
            Layout::Bayer(_) => {
                let mut out = vec![T::default(); fw * fh];
                for y in 0..fh {
                    for x in 0..fw {
                        let k = (y & 1) * 2 + (x & 1);
                        out[y * fw + x] = f(k, self.planes[k][(y / 2) * self.w + x / 2]);
                    }
                }
                out
            }
            Layout::Gray => self.planes[0].iter().map(|&v| f(0, v)).collect(),
            Layout::Rgb => {
                let mut out = Vec::with_capacity(3 * fw * fh);
                for i in 0..fw * fh {
                    for c in 0..3 {
                        out.push(f(c, self.planes[c][i]));
                    }
                }
                out
            }
        }
    }

    /// Mean of each plane.
    pub fn means(&self) -> Vec<f64> {
        self.planes.iter().map(|p| mean(p)).collect()
    }

    /// Mean of each colour channel (0 R, 1 G, 2 B) over its planes; `None` for absent channels.
    pub fn channel_means(&self) -> [Option<f64>; 3] {
        let mut sum = [0.0; 3];
        let mut n = [0usize; 3];
        for (k, p) in self.planes.iter().enumerate() {
            let c = self.layout.channel(k);
            sum[c] += mean(p);
            n[c] += 1;
        }
        [0, 1, 2].map(|c| (n[c] > 0).then(|| sum[c] / n[c] as f64))
    }
}

pub fn mean(v: &[f32]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64
}

/// Box mean over a `(2r+1)^2` window clipped to the plane (running sums, O(1) a pixel).
pub fn box_blur(src: &[f32], w: usize, h: usize, r: usize, dst: &mut Vec<f32>) {
    let mut tmp = vec![0f32; w * h];
    // Horizontal.
    let mut acc = vec![0f64; w + 1];
    for y in 0..h {
        let row = &src[y * w..(y + 1) * w];
        for x in 0..w {
            acc[x + 1] = acc[x] + row[x] as f64;
        }
        for x in 0..w {
            let a = x.saturating_sub(r);
            let b = (x + r + 1).min(w);
            tmp[y * w + x] = ((acc[b] - acc[a]) / (b - a) as f64) as f32;
        }
    }
    // Vertical.
    dst.clear();
    dst.resize(w * h, 0.0);
    let mut col = vec![0f64; h + 1];
    for x in 0..w {
        for y in 0..h {
            col[y + 1] = col[y] + tmp[y * w + x] as f64;
        }
        for y in 0..h {
            let a = y.saturating_sub(r);
            let b = (y + r + 1).min(h);
            dst[y * w + x] = ((col[b] - col[a]) / (b - a) as f64) as f32;
        }
    }
}

/// Gaussian-weighted local linear regression (a plane `a + b dx + c dy` fitted around every
/// pixel with weights `g(dx) g(dy)`, `a` kept), with the window clipped at the borders.
///
/// In the interior this is a plain Gaussian blur; at the borders, where a clipped Gaussian would
/// pull the estimate towards the inside, the linear term keeps a sloping illumination unbiased.
/// Written by hand because no crate in the tree does weighted local regression on images.
pub fn local_linear_smooth(src: &[f32], w: usize, h: usize, sigma: f64) -> Vec<f32> {
    if sigma <= 0.0 || w == 0 || h == 0 {
        return src.to_vec();
    }
    let r = (3.0 * sigma).ceil() as isize;
    let g: Vec<f64> = (-r..=r)
        .map(|t| (-(t as f64).powi(2) / (2.0 * sigma * sigma)).exp())
        .collect();
    // Moments of the clipped 1-D window at each position: sum g, sum g t, sum g t^2.
    let moments = |n: usize| -> Vec<[f64; 3]> {
        (0..n as isize)
            .map(|i| {
                let mut m = [0.0; 3];
                for t in -r..=r {
                    let j = i + t;
                    if j >= 0 && j < n as isize {
                        let gt = g[(t + r) as usize];
                        let tf = t as f64;
                        m[0] += gt;
                        m[1] += gt * tf;
                        m[2] += gt * tf * tf;
                    }
                }
                m
            })
            .collect()
    };
    let ax = moments(w);
    let by = moments(h);
    // Separable convolutions: kernel k0 = g, k1 = g t, along x then y.
    let conv_x = |data: &[f32], order: u32| -> Vec<f64> {
        let mut out = vec![0f64; w * h];
        for y in 0..h {
            let row = &data[y * w..(y + 1) * w];
            for x in 0..w as isize {
                let mut s = 0.0;
                let lo = (-r).max(-x);
                let hi = r.min(w as isize - 1 - x);
                for t in lo..=hi {
                    let k = g[(t + r) as usize] * if order == 1 { t as f64 } else { 1.0 };
                    s += k * row[(x + t) as usize] as f64;
                }
                out[y * w + x as usize] = s;
            }
        }
        out
    };
    let conv_y = |data: &[f64], order: u32| -> Vec<f64> {
        let mut out = vec![0f64; w * h];
        for y in 0..h as isize {
            let lo = (-r).max(-y);
            let hi = r.min(h as isize - 1 - y);
            let orow = &mut out[y as usize * w..(y as usize + 1) * w];
            for t in lo..=hi {
                let k = g[(t + r) as usize] * if order == 1 { t as f64 } else { 1.0 };
                let srow = &data[(y + t) as usize * w..((y + t) as usize + 1) * w];
                for (o, &s) in orow.iter_mut().zip(srow) {
                    *o += k * s;
                }
            }
        }
        out
    };
    let x0 = conv_x(src, 0);
    let x1 = conv_x(src, 1);
    let s_f = conv_y(&x0, 0);
    let s_yf = conv_y(&x0, 1);
    let s_xf = conv_y(&x1, 0);
    let mut out = vec![0f32; w * h];
    for (y, b) in by.iter().enumerate() {
        for (x, a) in ax.iter().enumerate() {
            let i = y * w + x;
            // Normal equations of the weighted plane fit (weights separable).
            let m = [
                [a[0] * b[0], a[1] * b[0], a[0] * b[1]],
                [a[1] * b[0], a[2] * b[0], a[1] * b[1]],
                [a[0] * b[1], a[1] * b[1], a[0] * b[2]],
            ];
            let rhs = [s_f[i], s_xf[i], s_yf[i]];
            out[i] = solve3_first(&m, &rhs).unwrap_or(s_f[i] / m[0][0]) as f32;
        }
    }
    out
}

/// First unknown of a 3x3 system by Cramer's rule; `None` when singular.
fn solve3_first(m: &[[f64; 3]; 3], r: &[f64; 3]) -> Option<f64> {
    let det = |a: &[[f64; 3]; 3]| {
        a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
            - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
            + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
    };
    let d = det(m);
    if d.abs() < 1e-300 {
        return None;
    }
    let mut m0 = *m;
    for (row, &v) in m0.iter_mut().zip(r) {
        row[0] = v;
    }
    Some(det(&m0) / d)
}

/// Means over `block x block` cells (partial cells at the right and bottom edges dropped).
/// Returns (cells across, cells down, means).
pub fn block_means(src: &[f32], w: usize, h: usize, block: usize) -> (usize, usize, Vec<f64>) {
    let bw = w / block.max(1);
    let bh = h / block.max(1);
    let mut out = vec![0f64; bw * bh];
    for by in 0..bh {
        for y in by * block..(by + 1) * block {
            let row = &src[y * w..(y + 1) * w];
            for bx in 0..bw {
                out[by * bw + bx] += row[bx * block..(bx + 1) * block]
                    .iter()
                    .map(|&v| v as f64)
                    .sum::<f64>();
            }
        }
    }
    let n = (block * block) as f64;
    for v in &mut out {
        *v /= n;
    }
    (bw, bh, out)
}

/// Median of a slice (copied; NaN-free input).
pub fn median(values: &[f64]) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    let mut v = values.to_vec();
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    let m = *m;
    if v.len().is_multiple_of(2) {
        let lower = v[..mid].iter().copied().fold(f64::MIN, f64::max);
        0.5 * (m + lower)
    } else {
        m
    }
}

/// Pearson correlation of two equally long slices.
pub fn correlation(a: &[f32], b: &[f32]) -> f64 {
    let n = a.len().min(b.len());
    if n < 2 {
        return 0.0;
    }
    let (ma, mb) = (mean(&a[..n]), mean(&b[..n]));
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (&x, &y) in a[..n].iter().zip(&b[..n]) {
        let (dx, dy) = (x as f64 - ma, y as f64 - mb);
        sab += dx * dy;
        saa += dx * dx;
        sbb += dy * dy;
    }
    if saa <= 0.0 || sbb <= 0.0 {
        return 0.0;
    }
    sab / (saa * sbb).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bayer_split_round_trips() {
        let data: Vec<u8> = (0..48).map(|i| i as u8).collect();
        let f = Frame::new(PixelFormat::Bayer8(BayerPattern::Grbg), 8, 6, data.clone()).unwrap();
        let p = Planes::from_frame(&f).unwrap();
        assert_eq!((p.w, p.h), (4, 3));
        assert_eq!(p.planes[1][0], 1.0);
        assert_eq!(p.planes[2][0], 8.0);
        assert_eq!(p.layout.channel(1), 0, "GRBG: (1,0) is red");
        assert_eq!(p.to_flat_layout_u8(), data);
    }

    #[test]
    fn local_linear_keeps_planes_exactly_even_at_borders() {
        let (w, h) = (40, 30);
        let src: Vec<f32> = (0..w * h)
            .map(|i| 10.0 + 0.3 * (i % w) as f32 - 0.2 * (i / w) as f32)
            .collect();
        let out = local_linear_smooth(&src, w, h, 4.0);
        for (a, b) in src.iter().zip(&out) {
            assert!((a - b).abs() < 1e-3, "{a} vs {b}");
        }
        // A plain clipped box mean is biased at the border of the same ramp.
        let mut boxed = Vec::new();
        box_blur(&src, w, h, 4, &mut boxed);
        // Top-right corner: the window lies left of and below it, both slopes pull the same way.
        assert!((boxed[w - 1] - src[w - 1]).abs() > 0.9);
    }

    #[test]
    fn box_blur_matches_direct_mean() {
        let (w, h) = (7, 5);
        let src: Vec<f32> = (0..w * h).map(|i| ((i * 37) % 11) as f32).collect();
        let mut out = Vec::new();
        box_blur(&src, w, h, 1, &mut out);
        // Corner (0, 0): mean of the 2x2 window.
        let want = (src[0] + src[1] + src[w] + src[w + 1]) / 4.0;
        assert!((out[0] - want).abs() < 1e-5);
        let (x, y) = (3, 2);
        let mut s = 0.0;
        for dy in 0..3 {
            for dx in 0..3 {
                s += src[(y + dy - 1) * w + x + dx - 1];
            }
        }
        assert!((out[y * w + x] - s / 9.0).abs() < 1e-5);
    }

    #[test]
    fn median_and_correlation() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
        let a = [1.0f32, 2.0, 3.0, 4.0];
        let b = [2.0f32, 4.0, 6.0, 8.0];
        assert!((correlation(&a, &b) - 1.0).abs() < 1e-12);
    }
}
