//! The simulated planar surface: a linear-light RGB reflectance image placed on the world plane,
//! sampled with Catmull-Rom bicubic interpolation and mirrored outside its borders.
//!
//! World coordinates are camera pixels (the units of [`crate::geometry::Pose`]). Texel `(i, j)`
//! covers the world square `[i s, (i+1) s) x [j s, (j+1) s)` for the surface scale `s` (camera pixels
//! per texel), so texel centres sit at `(i + 0.5) s`. At scale 1 and an integer pose the camera's pixel
//! centres land exactly on texel centres.

use crate::imaging::interp::catmull_rom;
use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::SimError;

/// Reflectance is stored as 16-bit linear values: half the memory of f32 for the 4096x3072 builtin
/// surface, and far finer than the 8-bit sensor output.
const U16_SCALE: f32 = 1.0 / 65535.0;

/// A planar surface: three linear reflectance planes (R, G, B, 0..=1) and its scale on the world plane.
#[derive(Debug, Clone)]
pub struct Surface {
    width: u32,
    height: u32,
    /// The three planes in one buffer, rows `stride` texels apart (see [`row_pitch`]), plane
    /// `c` starting at `offsets[c]`.
    data: Vec<u16>,
    offsets: [usize; 3],
    stride: usize,
    /// Camera pixels per texel along x and y.
    scale: (f64, f64),
}

impl Surface {
    /// Builds a surface from three linear planes (values clamped to 0..=1), `scale` camera pixels per
    /// texel.
    pub fn from_linear_planes(
        width: u32,
        height: u32,
        planes: [Vec<f32>; 3],
        scale: f64,
    ) -> Result<Self, SimError> {
        let n = width as usize * height as usize;
        if n == 0 || planes.iter().any(|p| p.len() != n) {
            return Err(SimError::SurfaceSize { width, height });
        }
        check_scale(scale)?;
        let mut surface = Surface::empty(width, height, (scale, scale));
        let (w, stride) = (width as usize, surface.stride);
        for (c, plane) in planes.iter().enumerate() {
            let off = surface.offsets[c];
            let dst = &mut surface.data[off..off + stride * height as usize];
            for (d, src) in dst.chunks_exact_mut(stride).zip(plane.chunks_exact(w)) {
                for (t, &v) in d.iter_mut().zip(src) {
                    *t = (v.clamp(0.0, 1.0) * 65535.0 + 0.5) as u16;
                }
            }
        }
        Ok(surface)
    }

    /// Loads an image file (PNG, JPEG, TIFF; gray or colour; sRGB-encoded 8/16-bit values are
    /// linearised) and places it at `scale` camera pixels per image pixel. A scale below 1 shrinks
    /// the image first with a Lanczos filter, so that the camera does not see aliased detail.
    pub fn from_image_file(path: &Path, scale: f64) -> Result<Self, SimError> {
        check_scale(scale)?;
        let img = image::open(path).map_err(|e| SimError::Image {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let mut rgb = img.to_rgb32f();
        let (w0, h0) = rgb.dimensions();
        let mut scale_xy = (scale, scale);
        if scale < 1.0 {
            let nw = ((w0 as f64 * scale).round() as u32).max(4);
            let nh = ((h0 as f64 * scale).round() as u32).max(4);
            rgb = image::imageops::resize(&rgb, nw, nh, image::imageops::FilterType::Lanczos3);
            scale_xy = (w0 as f64 * scale / nw as f64, h0 as f64 * scale / nh as f64);
        }
        let (w, h) = rgb.dimensions();
        let n = w as usize * h as usize;
        let mut planes = [vec![0u16; n], vec![0u16; n], vec![0u16; n]];
        let lut: Vec<u16> = (0..=4096)
            .map(|i| (srgb_to_linear(i as f32 / 4096.0) * 65535.0 + 0.5) as u16)
            .collect();
        for (i, px) in rgb.pixels().enumerate() {
            for (plane, &v) in planes.iter_mut().zip(&px.0) {
                plane[i] = lut[(v.clamp(0.0, 1.0) * 4096.0 + 0.5) as usize];
            }
        }
        tracing::debug!(path = %path.display(), w, h, scale, "loaded surface image");
        Ok(Surface::from_u16_planes(w, h, planes, scale_xy))
    }

    /// Lays three row-major `width` x `height` planes out in the padded buffer.
    fn from_u16_planes(width: u32, height: u32, planes: [Vec<u16>; 3], scale: (f64, f64)) -> Self {
        let mut surface = Surface::empty(width, height, scale);
        let (w, stride) = (width as usize, surface.stride);
        for (c, plane) in planes.iter().enumerate() {
            let off = surface.offsets[c];
            let dst = &mut surface.data[off..off + stride * height as usize];
            for (d, src) in dst.chunks_exact_mut(stride).zip(plane.chunks_exact(w)) {
                d[..w].copy_from_slice(src);
            }
        }
        surface
    }

    /// A black surface in the padded layout.
    fn empty(width: u32, height: u32, scale: (f64, f64)) -> Self {
        let stride = row_pitch(width as usize);
        let plane_len = stride * height as usize;
        // Plane starts a third of a 4 KiB page apart (mod 4 KiB): the same texel of the R, G
        // and B planes would otherwise share an L1 set too.
        let gap = (1344 + 4096 - (2 * plane_len) % 4096) % 4096 / 2;
        let offsets = [0, plane_len + gap, 2 * (plane_len + gap)];
        Surface {
            width,
            height,
            data: vec![0u16; offsets[2] + plane_len],
            offsets,
            stride,
            scale,
        }
    }

    /// One channel's texels, rows `self.stride` apart.
    #[inline]
    fn plane(&self, channel: usize) -> &[u16] {
        let off = self.offsets[channel];
        &self.data[off..off + self.stride * self.height as usize]
    }

    /// A generated printed-paper-like surface of 4096x3072 texels at scale 1 (about 228x171 mm at
    /// 18 px/mm): paper fibre noise at several scales, lines of text-like glyphs, a colour halftone
    /// picture and coloured headings. Deterministic from `seed`.
    pub fn builtin(seed: u64) -> Self {
        Self::generate(seed, 4096, 3072, Print::Full)
    }

    /// A generated printed text page of 3000x4000 texels at scale 1 (about 166x222 mm at
    /// 18 px/mm, the scanner's own resolution): paper fibre noise and two columns of text-like
    /// glyph rows, with the odd coloured heading, and no pictures. It stands in for a scanned
    /// page of a real document, whose licence would have to ship with the tests. Deterministic
    /// from `seed`.
    pub fn printed_page(seed: u64) -> Self {
        Self::generate(seed, 3000, 4000, Print::Text)
    }

    /// A plain white target (a stack of paper): nearly uniform, with faint fibre texture, for
    /// calibration. 2048x2048 texels at scale 1; mirrored beyond.
    pub fn white_paper(seed: u64) -> Self {
        Self::generate(seed, 2048, 2048, Print::Blank)
    }

    /// The surface with a blank vertical band from world x `x0` to `x1` (camera pixels): plain
    /// paper of `reflectance` (0..=1), as the unprinted margin between two printed areas.
    pub fn with_blank_band(mut self, x0: f64, x1: f64, reflectance: f32) -> Self {
        let v = (reflectance.clamp(0.0, 1.0) * 65535.0 + 0.5) as u16;
        let i0 = (x0 / self.scale.0).floor().max(0.0) as usize;
        let i1 = ((x1 / self.scale.0).ceil().max(0.0) as usize).min(self.width as usize);
        for c in 0..3 {
            let off = self.offsets[c];
            for y in 0..self.height as usize {
                let row = off + y * self.stride;
                if i0 < i1 {
                    self.data[row + i0..row + i1].fill(v);
                }
            }
        }
        self
    }

    /// Width and height in texels.
    pub fn texels(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// Camera pixels per texel (x, y).
    pub fn scale(&self) -> (f64, f64) {
        self.scale
    }

    /// Extent on the world plane in camera pixels.
    pub fn world_size(&self) -> (f64, f64) {
        (
            self.width as f64 * self.scale.0,
            self.height as f64 * self.scale.1,
        )
    }

    /// Centre of the surface in world coordinates.
    pub fn world_centre(&self) -> (f64, f64) {
        let (w, h) = self.world_size();
        (w / 2.0, h / 2.0)
    }

    /// Reflectance of one texel (mirrored outside), channel 0 = R, 1 = G, 2 = B.
    pub fn texel(&self, channel: usize, i: i64, j: i64) -> f32 {
        let x = mirror(i, self.width as i64);
        let y = mirror(j, self.height as i64);
        self.plane(channel)[y * self.stride + x] as f32 * U16_SCALE
    }

    /// Bicubic (Catmull-Rom) reflectance at world point `(wx, wy)`.
    pub fn sample(&self, channel: usize, wx: f64, wy: f64) -> f32 {
        let u = wx / self.scale.0 - 0.5;
        let v = wy / self.scale.1 - 0.5;
        self.sample_texel_coords(channel, u, v)
    }

    /// World-to-texel affine map: `u = wx * a.0 + a.1`, `v = wy * b.0 + b.1`.
    #[inline]
    pub(crate) fn texel_map(&self) -> ((f64, f64), (f64, f64)) {
        ((1.0 / self.scale.0, -0.5), (1.0 / self.scale.1, -0.5))
    }

    /// Bicubic sample at texel coordinates (texel centres at integers).
    #[inline(always)]
    pub(crate) fn sample_texel_coords(&self, channel: usize, u: f64, v: f64) -> f32 {
        let (x0, y0) = (fast_floor(u), fast_floor(v));
        let wx = catmull_rom((u - x0 as f64) as f32);
        let wy = catmull_rom((v - y0 as f64) as f32);
        let plane = self.plane(channel);
        let w = self.width as i64;
        let h = self.height as i64;
        let stride = self.stride;
        // Vertical pass first: four columns of four taps, written so LLVM can keep `col` in one
        // SIMD register; then one horizontal dot product.
        let mut col = [0.0f32; 4];
        if x0 >= 1 && y0 >= 1 && x0 + 2 < w && y0 + 2 < h {
            let base = (y0 as usize - 1) * stride + x0 as usize - 1;
            for (r, &wyr) in wy.iter().enumerate() {
                let start = base + r * stride;
                let row: &[u16; 4] = match plane[start..start + 4].try_into() {
                    Ok(row) => row,
                    Err(_) => unreachable!("a 4-element range converts to [u16; 4]"),
                };
                for k in 0..4 {
                    col[k] += row[k] as f32 * wyr;
                }
            }
        } else {
            let xs = [
                mirror(x0 - 1, w),
                mirror(x0, w),
                mirror(x0 + 1, w),
                mirror(x0 + 2, w),
            ];
            for (r, &wyr) in wy.iter().enumerate() {
                let row = mirror(y0 - 1 + r as i64, h) * stride;
                for k in 0..4 {
                    col[k] += plane[row + xs[k]] as f32 * wyr;
                }
            }
        }
        (col[0] * wx[0] + col[1] * wx[1] + col[2] * wx[2] + col[3] * wx[3]) * U16_SCALE
    }

    /// Adds `weight` times the bicubic samples along a line of texel coordinates
    /// `(u0 + k du, v0 + k dv)`, k = 0, 1, ..., to `out[phase + k step]` for every such index in
    /// `out` (the Bayer renderer samples one phase of a row at a time with `step` 2).
    ///
    /// The coordinates are affine in k, so the samples whose 4x4 neighbourhood lies inside the
    /// image form one run of k, found once per line: that run goes through the interior kernel
    /// (no mirror, no bounds check per sample; AVX2 + FMA where the CPU has them), only the few
    /// samples before and after it through the mirrored [`Surface::sample_texel_coords`].
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn accumulate_line(
        &self,
        channel: usize,
        start: (f64, f64),
        delta: (f64, f64),
        weight: f32,
        out: &mut [f32],
        phase: usize,
        step: usize,
    ) {
        self.accumulate_line_with(
            simd_available(),
            channel,
            (start, delta),
            weight,
            out,
            (phase, step),
        );
    }

    /// [`Surface::accumulate_line`] with the interior kernel chosen by the caller (`simd` only
    /// where [`simd_available`]), so that tests can compare both kernels with the reference.
    fn accumulate_line_with(
        &self,
        simd: bool,
        channel: usize,
        (start, delta): ((f64, f64), (f64, f64)),
        weight: f32,
        out: &mut [f32],
        (phase, step): (usize, usize),
    ) {
        let step = step.max(1);
        let n = if out.len() > phase {
            (out.len() - phase).div_ceil(step)
        } else {
            0
        };
        let (k0, k1) = self.interior_run(start, delta, n);
        let at = |k: usize| {
            let kf = k as f64;
            (start.0 + delta.0 * kf, start.1 + delta.1 * kf)
        };
        for k in (0..k0).chain(k1..n) {
            let (u, v) = at(k);
            out[phase + k * step] += weight * self.sample_texel_coords(channel, u, v);
        }
        if k0 >= k1 {
            return;
        }
        let line = Line {
            plane: self.plane(channel),
            stride: self.stride,
            start,
            delta,
            scale: weight * U16_SCALE,
        };
        #[cfg(target_arch = "x86_64")]
        {
            if simd && simd_available() {
                // SAFETY: the CPU has AVX2 and FMA (checked just above); every k in k0..k1 is
                // interior (`interior_run`) and phase + (n - 1) step < out.len() by the choice of n.
                unsafe { line_interior_avx2(&line, out, phase, step, k0, k1) };
                return;
            }
        }
        line_interior_generic(&line, out, phase, step, k0, k1);
    }

    /// Adds `weight` times the bicubic samples at texel coordinates `u = a[0] + a[1] px + a[2] py`,
    /// `v = b[0] + b[1] px + b[2] py` of the points `(px, py) = points[phase + k step]` to
    /// `out[phase + k step]`: the lens path, where each output pixel has its own ideal point.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn accumulate_points(
        &self,
        channel: usize,
        affine: (&[f64; 3], &[f64; 3]),
        points: &[[f64; 2]],
        weight: f32,
        out: &mut [f32],
        phase: usize,
        step: usize,
    ) {
        self.accumulate_points_with(
            simd_available(),
            channel,
            affine,
            points,
            weight,
            out,
            (phase, step),
        );
    }

    /// [`Surface::accumulate_points`] with the interior kernel chosen by the caller.
    #[allow(clippy::too_many_arguments)]
    fn accumulate_points_with(
        &self,
        simd: bool,
        channel: usize,
        affine: (&[f64; 3], &[f64; 3]),
        points: &[[f64; 2]],
        weight: f32,
        out: &mut [f32],
        (phase, step): (usize, usize),
    ) {
        let step = step.max(1);
        #[cfg(target_arch = "x86_64")]
        {
            if simd && simd_available() {
                // SAFETY: the CPU has AVX2 and FMA (checked just above).
                unsafe { points_avx2(self, channel, affine, points, weight, out, phase, step) };
                return;
            }
        }
        self.points_loop(
            channel,
            affine,
            points,
            weight,
            out,
            (phase, step),
            sample_interior_generic,
        );
    }

    /// The lens-path loop shared by the kernels: interior points through `sample`, the rest
    /// mirrored.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn points_loop(
        &self,
        channel: usize,
        (a, b): (&[f64; 3], &[f64; 3]),
        points: &[[f64; 2]],
        weight: f32,
        out: &mut [f32],
        (phase, step): (usize, usize),
        sample: impl Fn(&[u16], usize, f64, f64) -> f32,
    ) {
        let plane = self.plane(channel);
        let stride = self.stride;
        let scale = weight * U16_SCALE;
        let (lo_u, hi_u) = (
            1.0 + INTERIOR_MARGIN,
            self.width as f64 - 2.0 - INTERIOR_MARGIN,
        );
        let (lo_v, hi_v) = (
            1.0 + INTERIOR_MARGIN,
            self.height as f64 - 2.0 - INTERIOR_MARGIN,
        );
        for (o, p) in out.iter_mut().zip(points).skip(phase).step_by(step) {
            let u = a[0] + a[1] * p[0] + a[2] * p[1];
            let v = b[0] + b[1] * p[0] + b[2] * p[1];
            if u >= lo_u && u <= hi_u && v >= lo_v && v <= hi_v {
                *o += sample(plane, stride, u, v) * scale;
            } else {
                *o += weight * self.sample_texel_coords(channel, u, v);
            }
        }
    }

    /// The run `k0..k1` of line samples `k < n` whose bicubic neighbourhood is inside the image.
    /// Empty (`k0 >= k1`) when there is none.
    fn interior_run(&self, (u0, v0): (f64, f64), (du, dv): (f64, f64), n: usize) -> (usize, usize) {
        let (lo_u, hi_u) = (
            1.0 + INTERIOR_MARGIN,
            self.width as f64 - 2.0 - INTERIOR_MARGIN,
        );
        let (lo_v, hi_v) = (
            1.0 + INTERIOR_MARGIN,
            self.height as f64 - 2.0 - INTERIOR_MARGIN,
        );
        let inside = |k: usize| {
            let kf = k as f64;
            let (u, v) = (u0 + du * kf, v0 + dv * kf);
            u >= lo_u && u <= hi_u && v >= lo_v && v <= hi_v
        };
        // The k interval where lo <= c0 + dc k <= hi, as reals clamped to 0..=n.
        let span = |c0: f64, dc: f64, lo: f64, hi: f64| -> (f64, f64) {
            if dc == 0.0 {
                if c0 >= lo && c0 <= hi {
                    (0.0, n as f64)
                } else {
                    (0.0, -1.0)
                }
            } else {
                let (a, b) = ((lo - c0) / dc, (hi - c0) / dc);
                (a.min(b), a.max(b))
            }
        };
        let (au, bu) = span(u0, du, lo_u, hi_u);
        let (av, bv) = span(v0, dv, lo_v, hi_v);
        let (a, b) = (au.max(av).max(0.0), bu.min(bv).min(n as f64 - 1.0));
        // NaN coordinates give NaN bounds: no run.
        if a.partial_cmp(&b)
            .is_none_or(|o| o == std::cmp::Ordering::Greater)
        {
            return (0, 0);
        }
        let mut k0 = a.ceil() as usize;
        let mut k1 = (b.floor() as usize + 1).min(n);
        // The real-valued bounds can be off by one sample in floating point; the coordinates
        // are monotone in k, so checking the two ends makes the whole run exact.
        while k0 < k1 && !inside(k0) {
            k0 += 1;
        }
        while k1 > k0 && !inside(k1 - 1) {
            k1 -= 1;
        }
        if k0 > 0 && k0 < k1 && inside(k0 - 1) {
            k0 -= 1;
        }
        if k1 < n && k0 < k1 && inside(k1) {
            k1 += 1;
        }
        (k0, k1)
    }

    fn generate(seed: u64, width: u32, height: u32, print: Print) -> Self {
        let printed = print != Print::Blank;
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0b5e_55ed_5eed_cafe);
        let (w, h) = (width as usize, height as usize);
        let n = w * h;
        // Paper: a warm white base modulated by fibre noise at several scales.
        let amp = if printed { 1.0 } else { 0.35 };
        let mut lum = vec![0.0f32; n];
        add_value_noise(&mut lum, w, h, 160.0, 160.0, 0.030 * amp, &mut rng);
        add_value_noise(&mut lum, w, h, 40.0, 40.0, 0.025 * amp, &mut rng);
        add_value_noise(&mut lum, w, h, 22.0, 3.0, 0.020 * amp, &mut rng);
        add_value_noise(&mut lum, w, h, 3.0, 18.0, 0.020 * amp, &mut rng);
        add_value_noise(&mut lum, w, h, 5.0, 5.0, 0.025 * amp, &mut rng);
        add_value_noise(&mut lum, w, h, 1.5, 1.5, 0.020 * amp, &mut rng);
        let mut tint = vec![0.0f32; n];
        add_value_noise(&mut tint, w, h, 300.0, 300.0, 0.02 * amp, &mut rng);
        let base = [0.86f32, 0.84, 0.78];
        let mut planes = [vec![0.0f32; n], vec![0.0f32; n], vec![0.0f32; n]];
        for i in 0..n {
            let l = 1.0 + lum[i];
            planes[0][i] = base[0] * l * (1.0 + tint[i]);
            planes[1][i] = base[1] * l;
            planes[2][i] = base[2] * l * (1.0 - tint[i]);
        }
        if print == Print::Full {
            print_halftone(&mut planes, w, h, &mut rng);
        }
        if printed {
            print_text(&mut planes, w, h, &mut rng);
        }
        // Values are in 0..1 by construction; the clamp in the conversion guards the noise tails.
        Surface::from_linear_planes(width, height, planes, 1.0)
            .unwrap_or_else(|_| unreachable!("generated planes have the declared size"))
    }
}

/// What a generated surface has printed on its paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Print {
    /// Nothing: a white target.
    Blank,
    /// Text only: a printed page.
    Text,
    /// Halftone pictures and text.
    Full,
}

fn check_scale(scale: f64) -> Result<(), SimError> {
    if !(scale.is_finite() && scale > 0.0 && scale <= 256.0) {
        return Err(SimError::BadScale { scale });
    }
    Ok(())
}

/// Row pitch in texels for rows of `width`. A pitch that is a multiple of 4 KiB in bytes (the
/// builtin surface's 4096-texel rows are 8 KiB) maps the four rows of every bicubic neighbourhood,
/// and the rows the previous output rows used, to one L1 cache set, and the render then waits on
/// L2 (measured: about 10 % of a Bayer render). Padding until the first eight rows fall in
/// different 64-byte sets costs well under 1 % memory.
fn row_pitch(width: usize) -> usize {
    let mut s = width.max(1);
    loop {
        let m = (2 * s) % 4096;
        if (1..8).all(|k| {
            let d = (k * m) % 4096;
            (64..=4096 - 64).contains(&d)
        }) {
            return s;
        }
        s += 1;
    }
}

/// Floor without a libm call (the x86-64 baseline has no SSE4.1 `roundsd`).
#[inline(always)]
pub(crate) fn fast_floor(v: f64) -> i64 {
    let i = v as i64;
    i - ((i as f64) > v) as i64
}

/// Half-sample symmetric mirror (edge texels repeated), period 2n.
#[inline]
pub(crate) fn mirror(i: i64, n: i64) -> usize {
    let m = i.rem_euclid(2 * n);
    (if m >= n { 2 * n - 1 - m } else { m }) as usize
}

/// Whether the AVX2 + FMA kernels can run on this CPU (the detection result is cached by std).
#[inline]
fn simd_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Inside this margin of the interior bounds, evaluations of a line coordinate that differ by an
/// ulp (with or without FMA contraction) cannot disagree on the floor.
const INTERIOR_MARGIN: f64 = 1e-6;

/// One line of samples for the interior kernels: texel coordinates `start + k delta` in `plane`.
struct Line<'a> {
    plane: &'a [u16],
    stride: usize,
    start: (f64, f64),
    delta: (f64, f64),
    /// Line weight times the u16-to-reflectance scale.
    scale: f32,
}

/// The interior line loop shared by the kernels; `sample` gets texel coordinates whose 4x4
/// neighbourhood is inside the plane.
#[inline(always)]
fn line_loop(
    line: &Line,
    out: &mut [f32],
    phase: usize,
    step: usize,
    (k0, k1): (usize, usize),
    sample: impl Fn(&[u16], usize, f64, f64) -> f32,
) {
    for k in k0..k1 {
        let kf = k as f64;
        let u = line.start.0 + line.delta.0 * kf;
        let v = line.start.1 + line.delta.1 * kf;
        out[phase + k * step] += sample(line.plane, line.stride, u, v) * line.scale;
    }
}

fn line_interior_generic(
    line: &Line,
    out: &mut [f32],
    phase: usize,
    step: usize,
    k0: usize,
    k1: usize,
) {
    line_loop(line, out, phase, step, (k0, k1), sample_interior_generic);
}

/// # Safety
/// The CPU must have AVX2 and FMA, and every sample `k0..k1` of the line must be interior (as
/// [`Surface::interior_run`] finds).
///
/// Eight samples at a time: their coordinates, floors, fractions, texel offsets and the
/// Catmull-Rom weights are computed across the eight in SIMD lanes (a scalar f64 floor and
/// saturating casts per sample cost more than the taps); each sample's four rows are weighted
/// vertically into a column vector, and the eight column vectors are transposed so that the
/// horizontal weights apply lane-wise as well: no horizontal sum per sample.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn line_interior_avx2(
    line: &Line,
    out: &mut [f32],
    phase: usize,
    step: usize,
    k0: usize,
    k1: usize,
) {
    use std::arch::x86_64::*;
    let stride = line.stride;
    let plane = line.plane;
    let mut k = k0;
    // Texel offsets travel in i32 lanes.
    if plane.len() < i32::MAX as usize && k0 < k1 {
        // The texels a few dozen samples ahead, as a constant offset (the line is affine): the
        // leading rows of a rotated line are new cache lines every few samples, too scattered
        // for the hardware prefetcher.
        const AHEAD: f64 = 48.0;
        let ahead = (AHEAD * line.delta.0).round() as isize
            + (AHEAD * line.delta.1).round() as isize * stride as isize;
        let (u0, du) = (_mm256_set1_pd(line.start.0), _mm256_set1_pd(line.delta.0));
        let (v0, dv) = (_mm256_set1_pd(line.start.1), _mm256_set1_pd(line.delta.1));
        let lanes = _mm256_setr_pd(0.0, 1.0, 2.0, 3.0);
        let four = _mm256_set1_pd(4.0);
        let stride8 = _mm256_set1_epi32(stride as i32);
        let one8 = _mm256_set1_epi32(1);
        let scale = _mm256_set1_ps(line.scale);
        let mut offsets = [0i32; 8];
        let mut wy = [[0.0f32; 8]; 4];
        let mut sums = [0.0f32; 8];
        while k + 8 <= k1 {
            let ka = _mm256_add_pd(_mm256_set1_pd(k as f64), lanes);
            let kb = _mm256_add_pd(ka, four);
            let (ua, ub) = (_mm256_fmadd_pd(du, ka, u0), _mm256_fmadd_pd(du, kb, u0));
            let (va, vb) = (_mm256_fmadd_pd(dv, ka, v0), _mm256_fmadd_pd(dv, kb, v0));
            let (fua, fub) = (_mm256_floor_pd(ua), _mm256_floor_pd(ub));
            let (fva, fvb) = (_mm256_floor_pd(va), _mm256_floor_pd(vb));
            let tx = _mm256_set_m128(
                _mm256_cvtpd_ps(_mm256_sub_pd(ub, fub)),
                _mm256_cvtpd_ps(_mm256_sub_pd(ua, fua)),
            );
            let ty = _mm256_set_m128(
                _mm256_cvtpd_ps(_mm256_sub_pd(vb, fvb)),
                _mm256_cvtpd_ps(_mm256_sub_pd(va, fva)),
            );
            let xi = _mm256_set_m128i(_mm256_cvttpd_epi32(fub), _mm256_cvttpd_epi32(fua));
            let yi = _mm256_set_m128i(_mm256_cvttpd_epi32(fvb), _mm256_cvttpd_epi32(fva));
            let base = _mm256_add_epi32(
                _mm256_mullo_epi32(_mm256_sub_epi32(yi, one8), stride8),
                _mm256_sub_epi32(xi, one8),
            );
            // SAFETY: stores into local arrays of exactly the register's size.
            unsafe { _mm256_storeu_si256(offsets.as_mut_ptr() as *mut __m256i, base) };
            let wyr = catmull_rom8(ty);
            for (dst, w) in wy.iter_mut().zip(wyr) {
                // SAFETY: as above.
                unsafe { _mm256_storeu_ps(dst.as_mut_ptr(), w) };
            }
            let wx = catmull_rom8(tx);
            let prefetch = plane
                .as_ptr()
                .wrapping_add(offsets[0] as usize)
                .wrapping_offset(ahead) as *const i8;
            for r in 0..4 {
                // A prefetch never faults; the address uses wrapping arithmetic only.
                _mm_prefetch::<_MM_HINT_T0>(prefetch.wrapping_add(2 * r * stride));
            }
            let mut cols = [_mm_setzero_ps(); 8];
            for (s, col) in cols.iter_mut().enumerate() {
                // SAFETY: interior samples (this function's contract): the 4x4 neighbourhood
                // at `offsets[s]` lies inside `plane`, so the four 8-byte row loads do too.
                let (r0, r1, r2, r3) = unsafe {
                    let p = plane.as_ptr().add(offsets[s] as usize);
                    (
                        _mm_loadl_epi64(p as *const __m128i),
                        _mm_loadl_epi64(p.add(stride) as *const __m128i),
                        _mm_loadl_epi64(p.add(2 * stride) as *const __m128i),
                        _mm_loadl_epi64(p.add(3 * stride) as *const __m128i),
                    )
                };
                let f01 = _mm256_cvtepi32_ps(_mm256_cvtepu16_epi32(_mm_unpacklo_epi64(r0, r1)));
                let f23 = _mm256_cvtepi32_ps(_mm256_cvtepu16_epi32(_mm_unpacklo_epi64(r2, r3)));
                let w01 = _mm256_blend_ps::<0xf0>(
                    _mm256_broadcast_ss(&wy[0][s]),
                    _mm256_broadcast_ss(&wy[1][s]),
                );
                let w23 = _mm256_blend_ps::<0xf0>(
                    _mm256_broadcast_ss(&wy[2][s]),
                    _mm256_broadcast_ss(&wy[3][s]),
                );
                let v = _mm256_fmadd_ps(f23, w23, _mm256_mul_ps(f01, w01));
                *col = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps::<1>(v));
            }
            // Columns of samples s and s + 4 share a register; a 4x4 transpose per 128-bit half
            // then gives each tap column c across the eight samples in order.
            let c04 = _mm256_set_m128(cols[4], cols[0]);
            let c15 = _mm256_set_m128(cols[5], cols[1]);
            let c26 = _mm256_set_m128(cols[6], cols[2]);
            let c37 = _mm256_set_m128(cols[7], cols[3]);
            let t0 = _mm256_castps_pd(_mm256_unpacklo_ps(c04, c15));
            let t1 = _mm256_castps_pd(_mm256_unpackhi_ps(c04, c15));
            let t2 = _mm256_castps_pd(_mm256_unpacklo_ps(c26, c37));
            let t3 = _mm256_castps_pd(_mm256_unpackhi_ps(c26, c37));
            let tap0 = _mm256_castpd_ps(_mm256_unpacklo_pd(t0, t2));
            let tap1 = _mm256_castpd_ps(_mm256_unpackhi_pd(t0, t2));
            let tap2 = _mm256_castpd_ps(_mm256_unpacklo_pd(t1, t3));
            let tap3 = _mm256_castpd_ps(_mm256_unpackhi_pd(t1, t3));
            let acc = _mm256_fmadd_ps(
                tap3,
                wx[3],
                _mm256_fmadd_ps(
                    tap2,
                    wx[2],
                    _mm256_fmadd_ps(tap1, wx[1], _mm256_mul_ps(tap0, wx[0])),
                ),
            );
            let acc = _mm256_mul_ps(acc, scale);
            let first = phase + k * step;
            if step == 1 {
                let dst = &mut out[first..first + 8];
                // SAFETY: `dst` is eight floats long.
                unsafe {
                    let cur = _mm256_loadu_ps(dst.as_ptr());
                    _mm256_storeu_ps(dst.as_mut_ptr(), _mm256_add_ps(cur, acc));
                }
            } else {
                // SAFETY: a local array of exactly the register's size.
                unsafe { _mm256_storeu_ps(sums.as_mut_ptr(), acc) };
                for (o, s) in out[first..].iter_mut().step_by(step).zip(sums) {
                    *o += s;
                }
            }
            k += 8;
        }
    }
    line_loop(line, out, phase, step, (k, k1), |plane, stride, u, v| {
        // SAFETY: AVX2 + FMA (this function's contract) and interior (the caller's run).
        unsafe { sample_interior_avx2(plane, stride, u, v) }
    });
}

/// Catmull-Rom weights of the taps at -1, 0, 1, 2 for eight fractions at once (Horner's rule).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
fn catmull_rom8(t: std::arch::x86_64::__m256) -> [std::arch::x86_64::__m256; 4] {
    use std::arch::x86_64::*;
    let c = _mm256_set1_ps;
    let horner = |a: f32, b: f32, cc: f32, d: f32| {
        _mm256_fmadd_ps(
            _mm256_fmadd_ps(_mm256_fmadd_ps(c(a), t, c(b)), t, c(cc)),
            t,
            c(d),
        )
    };
    [
        horner(-0.5, 1.0, -0.5, 0.0),
        horner(1.5, -2.5, 0.0, 1.0),
        horner(-1.5, 2.0, 0.5, 0.0),
        horner(0.5, -0.5, 0.0, 0.0),
    ]
}

/// # Safety
/// The CPU must have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn points_avx2(
    surface: &Surface,
    channel: usize,
    affine: (&[f64; 3], &[f64; 3]),
    points: &[[f64; 2]],
    weight: f32,
    out: &mut [f32],
    phase: usize,
    step: usize,
) {
    surface.points_loop(
        channel,
        affine,
        points,
        weight,
        out,
        (phase, step),
        |plane, stride, u, v| {
            // SAFETY: AVX2 + FMA (this function's contract); `points_loop` passes only interior
            // coordinates.
            unsafe { sample_interior_avx2(plane, stride, u, v) }
        },
    );
}

/// Bicubic sample (in u16 units) at interior texel coordinates: `1 <= u <= width - 2`, same for
/// `v`, so truncation is the floor and the 4x4 neighbourhood is inside the plane.
#[inline(always)]
fn sample_interior_generic(plane: &[u16], stride: usize, u: f64, v: f64) -> f32 {
    let (xi, yi) = (u as i64, v as i64);
    let wx = catmull_rom((u - xi as f64) as f32);
    let wy = catmull_rom((v - yi as f64) as f32);
    let (x0, y0) = (xi as usize, yi as usize);
    let base = (y0 - 1) * stride + x0 - 1;
    // One bounds check for the whole 4x4 neighbourhood, then horizontal dot products.
    let block = &plane[base..base + 3 * stride + 4];
    let dot = |r: usize| {
        let t = &block[r * stride..r * stride + 4];
        t[0] as f32 * wx[0] + t[1] as f32 * wx[1] + t[2] as f32 * wx[2] + t[3] as f32 * wx[3]
    };
    dot(0) * wy[0] + dot(1) * wy[1] + dot(2) * wy[2] + dot(3) * wy[3]
}

/// [`sample_interior_generic`] in AVX2: the four rows of four taps in two registers, the
/// Catmull-Rom weights by Horner's rule with per-lane coefficients (exact weights, no table), the
/// vertical pass as two FMAs and one horizontal dot product.
///
/// # Safety
/// The CPU must have AVX2 and FMA, and `(u, v)` must be interior as for
/// [`sample_interior_generic`] with `plane` at least `stride * height` long.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn sample_interior_avx2(plane: &[u16], stride: usize, u: f64, v: f64) -> f32 {
    use std::arch::x86_64::*;
    // SSE4.1 `roundsd` floors here; through i64 the conversions are single instructions (the
    // usize ones need a saturating sequence).
    let (fu, fv) = (u.floor(), v.floor());
    let (tx, ty) = ((u - fu) as f32, (v - fv) as f32);
    let (x0, y0) = (fu as i64 as usize, fv as i64 as usize);
    let base = (y0 - 1) * stride + x0 - 1;
    debug_assert!(base + 3 * stride + 4 <= plane.len());
    // SAFETY: interior coordinates keep all four 8-byte row loads inside `plane`.
    let p = unsafe { plane.as_ptr().add(base) };
    let (r0, r1, r2, r3) = unsafe {
        (
            _mm_loadl_epi64(p as *const __m128i),
            _mm_loadl_epi64(p.add(stride) as *const __m128i),
            _mm_loadl_epi64(p.add(2 * stride) as *const __m128i),
            _mm_loadl_epi64(p.add(3 * stride) as *const __m128i),
        )
    };
    let f01 = _mm256_cvtepi32_ps(_mm256_cvtepu16_epi32(_mm_unpacklo_epi64(r0, r1)));
    let f23 = _mm256_cvtepi32_ps(_mm256_cvtepu16_epi32(_mm_unpacklo_epi64(r2, r3)));
    // Row weights broadcast over each row's four lanes: w_r(t) = ((A t + B) t + C) t + D.
    let t8 = _mm256_set1_ps(ty);
    let horner8 = |a: __m256, b: __m256, c: __m256, d: __m256| {
        _mm256_fmadd_ps(_mm256_fmadd_ps(_mm256_fmadd_ps(a, t8, b), t8, c), t8, d)
    };
    let wy01 = horner8(
        _mm256_setr_ps(-0.5, -0.5, -0.5, -0.5, 1.5, 1.5, 1.5, 1.5),
        _mm256_setr_ps(1.0, 1.0, 1.0, 1.0, -2.5, -2.5, -2.5, -2.5),
        _mm256_setr_ps(-0.5, -0.5, -0.5, -0.5, 0.0, 0.0, 0.0, 0.0),
        _mm256_setr_ps(0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0),
    );
    let wy23 = horner8(
        _mm256_setr_ps(-1.5, -1.5, -1.5, -1.5, 0.5, 0.5, 0.5, 0.5),
        _mm256_setr_ps(2.0, 2.0, 2.0, 2.0, -0.5, -0.5, -0.5, -0.5),
        _mm256_setr_ps(0.5, 0.5, 0.5, 0.5, 0.0, 0.0, 0.0, 0.0),
        _mm256_setzero_ps(),
    );
    let s = _mm256_fmadd_ps(f23, wy23, _mm256_mul_ps(f01, wy01));
    let col = _mm_add_ps(_mm256_castps256_ps128(s), _mm256_extractf128_ps::<1>(s));
    let t4 = _mm_set1_ps(tx);
    let wx = _mm_fmadd_ps(
        _mm_fmadd_ps(
            _mm_fmadd_ps(
                _mm_setr_ps(-0.5, 1.5, -1.5, 0.5),
                t4,
                _mm_setr_ps(1.0, -2.5, 2.0, -0.5),
            ),
            t4,
            _mm_setr_ps(-0.5, 0.0, 0.5, 0.0),
        ),
        t4,
        _mm_setr_ps(0.0, 1.0, 0.0, 0.0),
    );
    let d = _mm_mul_ps(col, wx);
    let pairs = _mm_add_ps(d, _mm_movehdup_ps(d));
    _mm_cvtss_f32(_mm_add_ss(pairs, _mm_movehl_ps(pairs, pairs)))
}

fn srgb_to_linear(v: f32) -> f32 {
    if v <= 0.04045 {
        v / 12.92
    } else {
        ((v + 0.055) / 1.055).powf(2.4)
    }
}

/// Adds smooth value noise with cell size `cx` x `cy` texels and amplitude `amp` (values in
/// -amp..amp). Interpolated a row at a time so that a 12-Mpixel octave costs a few multiplies a texel.
fn add_value_noise(
    out: &mut [f32],
    w: usize,
    h: usize,
    cx: f32,
    cy: f32,
    amp: f32,
    rng: &mut ChaCha8Rng,
) {
    let gw = (w as f32 / cx).ceil() as usize + 2;
    let gh = (h as f32 / cy).ceil() as usize + 2;
    let grid: Vec<f32> = (0..gw * gh).map(|_| rng.gen_range(-amp..amp)).collect();
    let smooth = |t: f32| t * t * (3.0 - 2.0 * t);
    let mut row = vec![0.0f32; gw];
    // Per-column cell index and weight, shared by every row.
    let cols: Vec<(usize, f32)> = (0..w)
        .map(|x| {
            let gx = x as f32 / cx;
            let i = gx.floor() as usize;
            (i, smooth(gx - i as f32))
        })
        .collect();
    for y in 0..h {
        let gy = y as f32 / cy;
        let j = gy.floor() as usize;
        let ty = smooth(gy - j as f32);
        for (i, r) in row.iter_mut().enumerate() {
            *r = grid[j * gw + i] * (1.0 - ty) + grid[(j + 1) * gw + i] * ty;
        }
        let line = &mut out[y * w..(y + 1) * w];
        for (o, &(i, tx)) in line.iter_mut().zip(&cols) {
            *o += row[i] * (1.0 - tx) + row[i + 1] * tx;
        }
    }
}

/// A small anti-aliased coverage bitmap of one glyph-like shape.
struct Glyph {
    w: usize,
    h: usize,
    cov: Vec<f32>,
}

/// Random glyphs of 2-4 strokes (bars, diagonals, bowls) in a `w` x `h` cell, rendered once and
/// stamped many times: far cheaper than drawing every stroke of every character.
fn make_glyph(w: usize, h: usize, stroke: f32, rng: &mut ChaCha8Rng) -> Glyph {
    let mut segs: Vec<[f32; 4]> = Vec::new();
    let (fw, fh) = (w as f32 - 2.0 * stroke, h as f32 - 2.0 * stroke);
    let (ox, oy) = (stroke, stroke);
    let strokes = rng.gen_range(2..=4);
    for _ in 0..strokes {
        match rng.gen_range(0..4) {
            0 => {
                let x = ox + rng.gen_range(0.0..fw);
                segs.push([x, oy + rng.gen_range(0.0..fh * 0.3), x, oy + fh]);
            }
            1 => {
                let y = oy + rng.gen_range(fh * 0.2..fh);
                segs.push([ox, y, ox + fw, y + rng.gen_range(-2.0..2.0)]);
            }
            2 => segs.push([
                ox + rng.gen_range(0.0..fw * 0.5),
                oy + fh,
                ox + rng.gen_range(fw * 0.5..fw),
                oy + rng.gen_range(0.0..fh * 0.5),
            ]),
            _ => {
                // A bowl as a polyline around an ellipse arc.
                let (cx, cy) = (ox + fw * 0.5, oy + fh * 0.62);
                let (rx, ry) = (fw * 0.45, fh * 0.36);
                let a0 = rng.gen_range(0.0..std::f32::consts::TAU);
                let span = rng.gen_range(3.0..6.3f32);
                let k = 10;
                for s in 0..k {
                    let a = a0 + span * s as f32 / k as f32;
                    let b = a0 + span * (s + 1) as f32 / k as f32;
                    segs.push([
                        cx + rx * a.cos(),
                        cy + ry * a.sin(),
                        cx + rx * b.cos(),
                        cy + ry * b.sin(),
                    ]);
                }
            }
        }
    }
    let half = stroke * 0.5;
    let mut cov = vec![0.0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let (px, py) = (x as f32 + 0.5, y as f32 + 0.5);
            let mut d = f32::MAX;
            for s in &segs {
                d = d.min(dist_to_segment(px, py, s));
            }
            cov[y * w + x] = (half + 0.5 - d).clamp(0.0, 1.0);
        }
    }
    Glyph { w, h, cov }
}

fn dist_to_segment(px: f32, py: f32, s: &[f32; 4]) -> f32 {
    let (dx, dy) = (s[2] - s[0], s[3] - s[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((px - s[0]) * dx + (py - s[1]) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (qx, qy) = (s[0] + t * dx - px, s[1] + t * dy - py);
    (qx * qx + qy * qy).sqrt()
}

/// Multiplies ink of colour `ink` with coverage `cov` into the planes at texel `i`.
#[inline]
fn ink_at(planes: &mut [Vec<f32>; 3], i: usize, cov: f32, ink: [f32; 3]) {
    for c in 0..3 {
        planes[c][i] *= 1.0 - cov * (1.0 - ink[c]);
    }
}

/// Lines of "words" in two columns with paragraph gaps and the odd coloured heading or underline.
fn print_text(planes: &mut [Vec<f32>; 3], w: usize, h: usize, rng: &mut ChaCha8Rng) {
    // At 18 px/mm a 10-point face has an x-height of about 30 px.
    let sizes = [(22usize, 34usize, 3.2f32), (30, 46, 4.2)];
    let mut atlases: Vec<Vec<Glyph>> = Vec::new();
    for &(gw, gh, stroke) in &sizes {
        atlases.push((0..48).map(|_| make_glyph(gw, gh, stroke, rng)).collect());
    }
    let black = [0.06f32, 0.06, 0.07];
    let inks = [
        [0.12f32, 0.20, 0.55],
        [0.60, 0.10, 0.10],
        [0.10, 0.40, 0.18],
    ];
    let margin = 40usize;
    let column_gap = 60usize;
    let col_w = (w - 2 * margin - column_gap) / 2;
    for col in 0..2 {
        let x_start = margin + col * (col_w + column_gap);
        let mut y = margin + rng.gen_range(0..30);
        while y + 60 < h - margin {
            let heading = rng.gen_bool(0.06);
            let (gw, gh, _) = sizes[heading as usize];
            let atlas = &atlases[heading as usize];
            let ink = if heading || rng.gen_bool(0.04) {
                inks[rng.gen_range(0..inks.len())]
            } else {
                black
            };
            let line_end = if rng.gen_bool(0.15) {
                x_start + rng.gen_range(col_w / 4..col_w)
            } else {
                x_start + col_w
            };
            let mut x = x_start;
            while x + gw < line_end {
                let word = rng.gen_range(2..9);
                for _ in 0..word {
                    if x + gw >= line_end {
                        break;
                    }
                    let g = &atlas[rng.gen_range(0..atlas.len())];
                    let dy = rng.gen_range(0..3);
                    stamp(planes, w, h, g, x, y + dy, ink);
                    x += gw - rng.gen_range(2..8);
                }
                x += gw / 2 + rng.gen_range(4..14);
            }
            if heading && rng.gen_bool(0.5) {
                // An underline: a long straight edge for the corner detector to ignore.
                let uy = y + gh + 4;
                for yy in uy..(uy + 3).min(h) {
                    for xx in x_start..x.min(w) {
                        ink_at(planes, yy * w + xx, 1.0, ink);
                    }
                }
            }
            y += gh + rng.gen_range(14..26);
            if rng.gen_bool(0.08) {
                y += rng.gen_range(30..70);
            }
        }
    }
}

fn stamp(
    planes: &mut [Vec<f32>; 3],
    w: usize,
    h: usize,
    g: &Glyph,
    x0: usize,
    y0: usize,
    ink: [f32; 3],
) {
    for gy in 0..g.h {
        let y = y0 + gy;
        if y >= h {
            break;
        }
        for gx in 0..g.w {
            let x = x0 + gx;
            if x >= w {
                break;
            }
            let c = g.cov[gy * g.w + gx];
            if c > 0.0 {
                ink_at(planes, y * w + x, c, ink);
            }
        }
    }
}

/// A few rectangular colour "pictures" printed as CMY halftone screens at different angles, the tone
/// a smooth random field: dots give dense corner texture and some colour.
fn print_halftone(planes: &mut [Vec<f32>; 3], w: usize, h: usize, rng: &mut ChaCha8Rng) {
    let pictures = 3;
    for _ in 0..pictures {
        let pw = rng.gen_range(w / 8..w / 4);
        let ph = rng.gen_range(h / 8..h / 4);
        let px0 = rng.gen_range(0..w - pw);
        let py0 = rng.gen_range(0..h - ph);
        let n = pw * ph;
        let mut tones: [Vec<f32>; 3] = [vec![0.5; n], vec![0.5; n], vec![0.5; n]];
        for t in tones.iter_mut() {
            add_value_noise(t, pw, ph, 90.0, 90.0, 0.45, rng);
            add_value_noise(t, pw, ph, 25.0, 25.0, 0.15, rng);
        }
        // Screen period 8 px (about 57 lines/inch at 457 dpi) at 15, 75 and 45 degrees.
        let period = 8.0f32;
        let angles = [15.0f32, 75.0, 45.0];
        // Cyan, magenta and yellow inks absorb R, G and B respectively.
        let absorb = [[0.25f32, 0.95, 1.0], [0.95, 0.3, 0.9], [1.0, 0.95, 0.2]];
        for (k, &ang) in angles.iter().enumerate() {
            let (s, c) = ang.to_radians().sin_cos();
            for y in 0..ph {
                for x in 0..pw {
                    let tone = tones[k][y * pw + x].clamp(0.0, 1.0);
                    let u = (x as f32 * c + y as f32 * s) / period;
                    let v = (-(x as f32) * s + y as f32 * c) / period;
                    let du = u - u.round();
                    let dv = v - v.round();
                    let d = (du * du + dv * dv).sqrt() * period;
                    // Dot radius whose area fraction is the tone.
                    let r = (tone / std::f32::consts::PI).sqrt() * period;
                    let cov = (r + 0.5 - d).clamp(0.0, 1.0);
                    if cov > 0.0 {
                        ink_at(planes, (py0 + y) * w + px0 + x, cov, absorb[k]);
                    }
                }
            }
        }
    }
}

/// The straightforward reference the kernels must reproduce: f64 Catmull-Rom weights and a
/// mirrored fetch for every one of the 16 taps.
#[cfg(test)]
pub(crate) fn reference_sample(s: &Surface, c: usize, u: f64, v: f64) -> f64 {
    let (x0, y0) = (u.floor(), v.floor());
    let weights = |t: f64| {
        [
            ((-0.5 * t + 1.0) * t - 0.5) * t,
            (1.5 * t - 2.5) * t * t + 1.0,
            ((-1.5 * t + 2.0) * t + 0.5) * t,
            (0.5 * t - 0.5) * t * t,
        ]
    };
    let (wx, wy) = (weights(u - x0), weights(v - y0));
    let mut acc = 0.0;
    for (j, wyj) in wy.iter().enumerate() {
        for (i, wxi) in wx.iter().enumerate() {
            let t = s.texel(c, x0 as i64 - 1 + i as i64, y0 as i64 - 1 + j as i64);
            acc += wyj * wxi * t as f64;
        }
    }
    acc
}

#[cfg(test)]
mod tests {
    use super::*;

    impl Surface {
        /// One channel's reflectances in row-major order, without the row padding.
        fn values(&self, c: usize) -> Vec<f32> {
            let (w, h) = (self.width as i64, self.height as i64);
            (0..h)
                .flat_map(|j| (0..w).map(move |i| (i, j)))
                .map(|(i, j)| self.texel(c, i, j))
                .collect()
        }
    }

    #[test]
    fn row_pitch_breaks_cache_set_aliasing() {
        assert_eq!(row_pitch(4096), 4128);
        for w in [1usize, 7, 320, 1000, 1024, 2048, 3000, 4096, 5000] {
            let s = row_pitch(w);
            assert!(s >= w && s < w + 64, "{w} -> {s}");
            for k in 1..8 {
                let d = (2 * s * k) % 4096;
                assert!((64..=4032).contains(&d), "{w} -> {s}, row {k}: {d}");
            }
        }
        // Planes are laid out whole and apart: every texel reads back.
        let planes = [0, 1, 2].map(|c| (0..35).map(|i| (i * 3 + c) as f32 / 128.0).collect());
        let s = Surface::from_linear_planes(7, 5, planes, 1.0).unwrap();
        for c in 0..3 {
            for (i, v) in s.values(c).iter().enumerate() {
                assert!((v - (i * 3 + c) as f32 / 128.0).abs() < 1e-4);
            }
        }
    }

    /// Full-range random texels: the worst case for the f32 kernels' rounding.
    fn random_surface(w: u32, h: u32, rng: &mut ChaCha8Rng) -> Surface {
        let n = (w * h) as usize;
        let planes = [0, 1, 2].map(|_| (0..n).map(|_| rng.gen::<f32>()).collect::<Vec<_>>());
        Surface::from_linear_planes(w, h, planes, 1.0).unwrap()
    }

    fn kernels() -> Vec<bool> {
        if simd_available() {
            vec![false, true]
        } else {
            vec![false]
        }
    }

    #[test]
    fn line_kernels_match_reference_at_random_rotations_and_borders() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let s = random_surface(83, 57, &mut rng);
        let mut worst = 0.0f64;
        let mut interior_samples = 0usize;
        for case in 0..600 {
            let theta = rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI);
            let len = [1.0, 2.0, 0.37, 1.9][case % 4];
            let delta = (len * theta.cos(), len * theta.sin());
            // Mostly inside, sometimes starting off the surface, so that lines cross borders.
            let start = (rng.gen_range(-12.0..95.0), rng.gen_range(-12.0..69.0));
            let (phase, step) = [(0, 1), (0, 2), (1, 2)][case % 3];
            let n_out: usize = rng.gen_range(1..160);
            let channel = case % 3;
            let weight = rng.gen_range(0.05f32..1.0);
            let init: Vec<f32> = (0..n_out).map(|_| rng.gen()).collect();
            let (k0, k1) =
                s.interior_run(start, delta, (n_out.saturating_sub(phase)).div_ceil(step));
            interior_samples += k1.saturating_sub(k0);
            for simd in kernels() {
                let mut out = init.clone();
                s.accumulate_line_with(
                    simd,
                    channel,
                    (start, delta),
                    weight,
                    &mut out,
                    (phase, step),
                );
                for (i, (&got, &before)) in out.iter().zip(&init).enumerate() {
                    let want = if i >= phase && (i - phase) % step == 0 {
                        let k = ((i - phase) / step) as f64;
                        let (u, v) = (start.0 + delta.0 * k, start.1 + delta.1 * k);
                        before as f64 + weight as f64 * reference_sample(&s, channel, u, v)
                    } else {
                        before as f64
                    };
                    let err = (got as f64 - want).abs();
                    worst = worst.max(err);
                    assert!(
                        err < 1e-6,
                        "case {case} simd {simd} sample {i}: {got} vs {want} ({err:e})"
                    );
                }
            }
        }
        // Both paths were exercised in bulk.
        assert!(interior_samples > 5_000, "{interior_samples}");
        assert!(worst > 0.0);
    }

    #[test]
    fn point_kernels_match_reference() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let s = random_surface(64, 48, &mut rng);
        for case in 0..200 {
            let theta = rng.gen_range(-3.2..3.2f64);
            let (sn, cs) = theta.sin_cos();
            let a = [rng.gen_range(-10.0..70.0), cs, -sn];
            let b = [rng.gen_range(-10.0..55.0), sn, cs];
            let points: Vec<[f64; 2]> = (0..70)
                .map(|_| [rng.gen_range(-8.0..40.0), rng.gen_range(-8.0..40.0)])
                .collect();
            let (phase, step) = [(0, 1), (1, 2)][case % 2];
            let init: Vec<f32> = (0..points.len()).map(|_| rng.gen()).collect();
            for simd in kernels() {
                let mut out = init.clone();
                s.accumulate_points_with(
                    simd,
                    case % 3,
                    (&a, &b),
                    &points,
                    0.5,
                    &mut out,
                    (phase, step),
                );
                for (i, p) in points.iter().enumerate() {
                    let want = if i >= phase && (i - phase) % step == 0 {
                        let u = a[0] + a[1] * p[0] + a[2] * p[1];
                        let v = b[0] + b[1] * p[0] + b[2] * p[1];
                        init[i] as f64 + 0.5 * reference_sample(&s, case % 3, u, v)
                    } else {
                        init[i] as f64
                    };
                    let err = (out[i] as f64 - want).abs();
                    assert!(err < 1e-6, "case {case} simd {simd} point {i}: {err:e}");
                }
            }
        }
    }

    #[test]
    fn interior_run_is_the_exact_interior() {
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        let s = random_surface(40, 30, &mut rng);
        let inside = |u: f64, v: f64| {
            u.floor() >= 1.0
                && u.floor() + 2.0 <= 39.0
                && v.floor() >= 1.0
                && v.floor() + 2.0 <= 29.0
        };
        for _ in 0..2000 {
            let theta = rng.gen_range(-3.2..3.2f64);
            let len = rng.gen_range(0.0..2.5);
            let delta = if rng.gen_bool(0.1) {
                (len, 0.0)
            } else {
                (len * theta.cos(), len * theta.sin())
            };
            let start = (rng.gen_range(-20.0..60.0), rng.gen_range(-20.0..50.0));
            let n = rng.gen_range(0..80);
            let (k0, k1) = s.interior_run(start, delta, n);
            for k in 0..n {
                let (u, v) = (start.0 + delta.0 * k as f64, start.1 + delta.1 * k as f64);
                if (k0..k1).contains(&k) {
                    assert!(inside(u, v), "{start:?} {delta:?} k {k} in {k0}..{k1}");
                } else if k0 < k1 {
                    // Outside the run: either truly outside, or within the margin of a bound.
                    let near = |c: f64| (c - c.round()).abs() < 1e-5;
                    assert!(
                        !inside(u, v) || near(u) || near(v),
                        "{start:?} {delta:?} k {k}"
                    );
                }
            }
            if k0 >= k1 {
                // An empty run: no sample may be (robustly) interior.
                for k in 0..n {
                    let (u, v) = (start.0 + delta.0 * k as f64, start.1 + delta.1 * k as f64);
                    let near = |c: f64| (c - c.round()).abs() < 1e-5;
                    assert!(
                        !inside(u, v) || near(u) || near(v),
                        "{start:?} {delta:?} k {k}"
                    );
                }
            }
        }
    }

    #[test]
    fn mirror_reflects_with_edge_repeat() {
        let got: Vec<usize> = (-3..7).map(|i| mirror(i, 3)).collect();
        assert_eq!(got, vec![2, 1, 0, 0, 1, 2, 2, 1, 0, 0]);
    }

    #[test]
    fn sampling_hits_texel_centres_and_mirrors() {
        let (w, h) = (6u32, 5u32);
        let plane: Vec<f32> = (0..w * h).map(|i| (i as f32) / 40.0).collect();
        let s =
            Surface::from_linear_planes(w, h, [plane.clone(), plane.clone(), plane], 1.0).unwrap();
        // Texel (2, 3) centre is at world (2.5, 3.5).
        let v = s.sample(1, 2.5, 3.5);
        assert!((v - (3 * 6 + 2) as f32 / 40.0).abs() < 1e-4, "{v}");
        // Beyond the left edge, world x = -0.5 mirrors to texel 0.
        assert!((s.sample(0, -0.5, 0.5) - s.texel(0, 0, 0)).abs() < 1e-4);
        assert!((s.texel(0, -1, 0) - s.texel(0, 0, 0)).abs() < 1e-6);
    }

    #[test]
    fn builtin_is_deterministic_textured_and_in_range() {
        let a = Surface::generate(7, 512, 384, Print::Full);
        let b = Surface::generate(7, 512, 384, Print::Full);
        let c = Surface::generate(8, 512, 384, Print::Full);
        assert_eq!(a.values(1), b.values(1));
        assert_ne!(a.values(1), c.values(1));
        let g = a.values(1);
        let mean = g.iter().sum::<f32>() / g.len() as f32;
        let var = g.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / g.len() as f32;
        assert!(mean > 0.3 && mean < 0.9, "mean {mean}");
        assert!(
            var.sqrt() > 0.05,
            "printed surface must have contrast, sd {}",
            var.sqrt()
        );
        let white = Surface::generate(7, 256, 256, Print::Blank);
        let g = white.values(1);
        let mean = g.iter().sum::<f32>() / g.len() as f32;
        let sd = (g.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / g.len() as f32).sqrt();
        assert!(
            sd / mean < 0.03,
            "white paper must be nearly flat, {}",
            sd / mean
        );
    }

    #[test]
    fn bad_scale_and_sizes_are_errors() {
        assert!(matches!(
            Surface::from_linear_planes(2, 2, [vec![0.0; 4], vec![0.0; 4], vec![0.0; 3]], 1.0),
            Err(SimError::SurfaceSize { .. })
        ));
        assert!(matches!(
            Surface::from_linear_planes(2, 2, [vec![0.0; 4], vec![0.0; 4], vec![0.0; 4]], 0.0),
            Err(SimError::BadScale { .. })
        ));
        let err = Surface::from_image_file(Path::new("/nonexistent/surface.png"), 1.0).unwrap_err();
        assert!(
            err.to_string().contains("/nonexistent/surface.png"),
            "{err}"
        );
    }
}
