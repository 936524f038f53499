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

/// Box mean over a `(2r+1)^2` window clipped to the plane, O(1) a pixel: a running sum along
/// each row, then running column sums moved down a row at a time (row order, so that the
/// vertical pass streams through memory instead of striding down columns).
pub fn box_blur(src: &[f32], w: usize, h: usize, r: usize, dst: &mut Vec<f32>) {
    let mut tmp = vec![0f32; w * h];
    // Horizontal: a running window sum (f64, so that adding and dropping values loses nothing
    // that matters over a row).
    for (row, out) in src.chunks_exact(w).zip(tmp.chunks_exact_mut(w)) {
        let mut acc = 0f64;
        for &v in &row[..r.min(w)] {
            acc += v as f64;
        }
        for x in 0..w {
            if x + r < w {
                acc += row[x + r] as f64;
            }
            if x > r {
                acc -= row[x - r - 1] as f64;
            }
            let n = (x + r + 1).min(w) - x.saturating_sub(r);
            out[x] = (acc / n as f64) as f32;
        }
    }
    // Vertical: column sums of the window's rows, one row added and one dropped per output row.
    dst.clear();
    dst.resize(w * h, 0.0);
    let mut col = vec![0f64; w];
    for row in tmp.chunks_exact(w).take(r.min(h)) {
        for (c, &v) in col.iter_mut().zip(row) {
            *c += v as f64;
        }
    }
    for y in 0..h {
        if y + r < h {
            for (c, &v) in col.iter_mut().zip(&tmp[(y + r) * w..(y + r + 1) * w]) {
                *c += v as f64;
            }
        }
        if y > r {
            let old = &tmp[(y - r - 1) * w..(y - r) * w];
            for (c, &v) in col.iter_mut().zip(old) {
                *c -= v as f64;
            }
        }
        let n = ((y + r + 1).min(h) - y.saturating_sub(r)) as f64;
        for (o, &c) in dst[y * w..(y + 1) * w].iter_mut().zip(&col) {
            *o = (c / n) as f32;
        }
    }
}

/// Gaussian-weighted local linear regression (a plane `a + b dx + c dy` fitted around every
/// pixel with weights `g(dx) g(dy)`, `a` kept), with the window clipped at the borders.
///
/// In the interior this is a plain Gaussian blur; at the borders, where a clipped Gaussian would
/// pull the estimate towards the inside, the linear term keeps a sloping illumination unbiased.
/// Written by hand because no crate in the tree does weighted local regression on images.
///
/// The separable convolutions run tap by tap over whole rows (each tap's clipped range of
/// pixels at once, so the inner loops have no branch and vectorise); the sums are those of the
/// direct definition in another order.
pub fn local_linear_smooth(src: &[f32], w: usize, h: usize, sigma: f64) -> Vec<f32> {
    if sigma <= 0.0 || w == 0 || h == 0 {
        return src.to_vec();
    }
    let r = (3.0 * sigma).ceil() as isize;
    let g: Vec<f64> = (-r..=r)
        .map(|t| (-(t as f64).powi(2) / (2.0 * sigma * sigma)).exp())
        .collect();
    let ax = clipped_moments(&g, r, w);
    let by = clipped_moments(&g, r, h);
    // Along x: kernels g and g t, both in one pass over the taps.
    let mut x0 = vec![0f64; w * h];
    let mut x1 = vec![0f64; w * h];
    for ((row, o0), o1) in src
        .chunks_exact(w)
        .zip(x0.chunks_exact_mut(w))
        .zip(x1.chunks_exact_mut(w))
    {
        for t in -r..=r {
            // Outputs x with 0 <= x + t < w.
            let lo = (-t).max(0) as usize;
            let hi = (w as isize - t).min(w as isize);
            if hi <= lo as isize {
                continue;
            }
            let hi = hi as usize;
            let (k0, k1) = (g[(t + r) as usize], g[(t + r) as usize] * t as f64);
            let s = &row[(lo as isize + t) as usize..(hi as isize + t) as usize];
            for ((a, b), &v) in o0[lo..hi].iter_mut().zip(&mut o1[lo..hi]).zip(s) {
                let v = v as f64;
                *a += k0 * v;
                *b += k1 * v;
            }
        }
    }
    // Along y: g on x0 (the plain blur), g t on x0, g on x1.
    let mut s_f = vec![0f64; w * h];
    let mut s_yf = vec![0f64; w * h];
    let mut s_xf = vec![0f64; w * h];
    for y in 0..h as isize {
        let lo = (-r).max(-y);
        let hi = r.min(h as isize - 1 - y);
        let span = y as usize * w..(y as usize + 1) * w;
        let (of, oyf, oxf) = (
            &mut s_f[span.clone()],
            &mut s_yf[span.clone()],
            &mut s_xf[span],
        );
        for t in lo..=hi {
            let (k0, k1) = (g[(t + r) as usize], g[(t + r) as usize] * t as f64);
            let src_row = (y + t) as usize * w..((y + t) as usize + 1) * w;
            let (r0, r1) = (&x0[src_row.clone()], &x1[src_row]);
            for i in 0..w {
                of[i] += k0 * r0[i];
                oyf[i] += k1 * r0[i];
                oxf[i] += k0 * r1[i];
            }
        }
    }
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

/// Moments of the clipped 1-D window at each of `n` positions: sum g, sum g t, sum g t^2.
fn clipped_moments(g: &[f64], r: isize, n: usize) -> Vec<[f64; 3]> {
    (0..n as isize)
        .map(|i| {
            let mut m = [0.0; 3];
            for t in (-r).max(-i)..=r.min(n as isize - 1 - i) {
                let gt = g[(t + r) as usize];
                let tf = t as f64;
                m[0] += gt;
                m[1] += gt * tf;
                m[2] += gt * tf * tf;
            }
            m
        })
        .collect()
}

/// `f` over `items` on up to two threads (the machine's cores; the flat-field build runs before
/// a scan, with nothing else to do), results in order.
pub fn par_map<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(2);
    if threads < 2 || items.len() < 2 {
        return items.iter().map(f).collect();
    }
    let half = items.len().div_ceil(2);
    let f = &f;
    std::thread::scope(|s| {
        let second = s.spawn(move || items[half..].iter().map(f).collect::<Vec<R>>());
        let mut out: Vec<R> = items[..half].iter().map(f).collect();
        match second.join() {
            Ok(rest) => out.extend(rest),
            // A panic in `f` on the other thread is a panic here too.
            Err(p) => std::panic::resume_unwind(p),
        }
        out
    })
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

    /// The earlier, direct implementations: what the fast kernels must reproduce.
    mod reference {
        use super::super::solve3_first;

        /// The direct box mean (prefix sums per row and per column), the fast version's reference:
        /// Box mean over a `(2r+1)^2` window clipped to the plane (running sums, O(1) a pixel).
        pub fn box_blur_reference(src: &[f32], w: usize, h: usize, r: usize, dst: &mut Vec<f32>) {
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
        pub fn local_linear_smooth_reference(
            src: &[f32],
            w: usize,
            h: usize,
            sigma: f64,
        ) -> Vec<f32> {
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
    }

    /// A deterministic plane of texture on a slope (values 20..230), as white frames look.
    fn texture(w: usize, h: usize, seed: u32) -> Vec<f32> {
        let mut state = seed;
        (0..w * h)
            .map(|i| {
                state = state.wrapping_mul(1664525).wrapping_add(1013904223);
                let noise = (state >> 24) as f32 / 255.0;
                20.0 + 0.4 * (i % w) as f32 + 0.3 * (i / w) as f32 + 30.0 * noise
            })
            .collect()
    }

    #[test]
    fn fast_box_blur_equals_the_direct_one() {
        // Windows smaller than, as large as and larger than the plane.
        for (w, h, r) in [(37, 23, 3), (37, 23, 1), (5, 40, 7), (64, 3, 0), (9, 9, 20)] {
            let src = texture(w, h, 3);
            let (mut fast, mut direct) = (Vec::new(), Vec::new());
            box_blur(&src, w, h, r, &mut fast);
            reference::box_blur_reference(&src, w, h, r, &mut direct);
            let worst = fast
                .iter()
                .zip(&direct)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f32::max);
            // The same window sums: measured equal to the bit; the bound allows for another order.
            assert!(worst < 1e-4, "{w}x{h} r {r}: {worst}");
        }
    }

    #[test]
    fn fast_local_linear_smooth_equals_the_direct_one() {
        for (w, h, sigma) in [(96, 64, 6.0), (40, 30, 2.5), (12, 50, 6.0)] {
            let src = texture(w, h, 11);
            let fast = local_linear_smooth(&src, w, h, sigma);
            let direct = reference::local_linear_smooth_reference(&src, w, h, sigma);
            let worst = fast
                .iter()
                .zip(&direct)
                .map(|(a, b)| ((a - b) / b).abs())
                .fold(0.0, f32::max);
            // The same f64 sums in another order: measured equal to the bit on these planes.
            assert!(worst < 1e-5, "{w}x{h} sigma {sigma}: {worst}");
        }
    }

    #[test]
    fn par_map_keeps_the_order() {
        let items: Vec<u32> = (0..9).collect();
        assert_eq!(
            par_map(&items, |v| v * 2),
            (0..9).map(|v| v * 2).collect::<Vec<_>>()
        );
        assert!(par_map(&[] as &[u32], |v| *v).is_empty());
    }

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
