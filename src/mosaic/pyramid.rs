//! Image pyramids for coarse-to-fine registration: level 0 is the gray frame itself (kept as
//! `u8`), each further level halves both sides by 2x2 averaging into `f32` (so centred coordinates
//! scale exactly by 2 for even sizes).
//!
//! Level 0 stays 8-bit because converting a 1024x768 frame to `f32` every frame cost more than all
//! the bilinear samples the registration takes from it (a quarter of the memory traffic, and the
//! 0.8 MB plane stays in L2 cache).

/// A gray plane that can be sampled bilinearly: one pyramid level.
pub trait Plane {
    fn width(&self) -> usize;
    fn height(&self) -> usize;
    /// Value at row-major index `i`.
    fn at(&self, i: usize) -> f32;

    /// Bilinear sample at `(x, y)`; the caller keeps `0 <= x < w-1`, `0 <= y < h-1`.
    #[inline(always)]
    fn sample(&self, x: f32, y: f32) -> f32 {
        let (xi, yi) = (x as usize, y as usize);
        let (fx, fy) = (x - xi as f32, y - yi as f32);
        let w = self.width();
        let i = yi * w + xi;
        let (a, b) = (self.at(i), self.at(i + 1));
        let (c, d) = (self.at(i + w), self.at(i + w + 1));
        let top = a + fx * (b - a);
        let bottom = c + fx * (d - c);
        top + fy * (bottom - top)
    }

    /// Whether a bilinear sample at `(x, y)` stays inside.
    #[inline(always)]
    fn contains(&self, x: f32, y: f32) -> bool {
        x >= 0.0 && y >= 0.0 && x < (self.width() - 1) as f32 && y < (self.height() - 1) as f32
    }
}

/// One level, row-major.
#[derive(Debug, Clone, Default)]
pub struct Level<T> {
    pub width: usize,
    pub height: usize,
    pub data: Vec<T>,
}

impl Plane for Level<u8> {
    #[inline(always)]
    fn width(&self) -> usize {
        self.width
    }
    #[inline(always)]
    fn height(&self) -> usize {
        self.height
    }
    #[inline(always)]
    fn at(&self, i: usize) -> f32 {
        self.data[i] as f32
    }
}

impl Plane for Level<f32> {
    #[inline(always)]
    fn width(&self) -> usize {
        self.width
    }
    #[inline(always)]
    fn height(&self) -> usize {
        self.height
    }
    #[inline(always)]
    fn at(&self, i: usize) -> f32 {
        self.data[i]
    }
}

/// A pyramid with its buffers reused from frame to frame.
#[derive(Debug, Clone, Default)]
pub struct Pyramid {
    /// Level 0: the frame.
    pub base: Level<u8>,
    /// Levels 1, 2, ...: each half the size of the one before.
    pub coarse: Vec<Level<f32>>,
}

impl Pyramid {
    /// Rebuilds the pyramid from a gray frame with `count` levels (fewer if the frame gets too
    /// small). No allocation once the sizes are known.
    pub fn build(&mut self, gray: &[u8], width: usize, height: usize, count: usize) {
        let count = count.max(1);
        self.base.width = width;
        self.base.height = height;
        self.base.data.clear();
        self.base.data.extend_from_slice(&gray[..width * height]);
        self.coarse.resize_with(count - 1, Level::default);
        let mut built = 0;
        for l in 0..count - 1 {
            let (pw, ph) = if l == 0 {
                (width, height)
            } else {
                (self.coarse[l - 1].width, self.coarse[l - 1].height)
            };
            let (w, h) = (pw / 2, ph / 2);
            if w < 16 || h < 16 {
                break;
            }
            let (prev, rest) = self.coarse.split_at_mut(l);
            let dst = &mut rest[0];
            dst.width = w;
            dst.height = h;
            dst.data.resize(w * h, 0.0);
            if l == 0 {
                halve(&self.base.data, pw, w, h, &mut dst.data, half_u8);
            } else {
                halve(&prev[l - 1].data, pw, w, h, &mut dst.data, half_f32);
            }
            built += 1;
        }
        self.coarse.truncate(built);
    }

    /// Number of levels, the frame included.
    pub fn len(&self) -> usize {
        1 + self.coarse.len()
    }

    /// Whether the pyramid holds no frame yet.
    pub fn is_empty(&self) -> bool {
        self.base.data.is_empty()
    }
}

/// One row of a coarser level from two rows of the frame: the 2x2 means. The sum is exact in
/// `u16` and converts exactly, so every build gives the same values.
#[inline(always)]
fn half_u8(r0: &[u8], r1: &[u8], out: &mut [f32]) {
    for ((o, a), b) in out
        .iter_mut()
        .zip(r0.chunks_exact(2))
        .zip(r1.chunks_exact(2))
    {
        let sum = a[0] as u16 + a[1] as u16 + b[0] as u16 + b[1] as u16;
        *o = 0.25 * sum as f32;
    }
}

/// [`half_u8`] from two rows of an `f32` level (the same additions in the same order in every
/// build: Rust never fuses or reorders them).
#[inline(always)]
fn half_f32(r0: &[f32], r1: &[f32], out: &mut [f32]) {
    for ((o, a), b) in out
        .iter_mut()
        .zip(r0.chunks_exact(2))
        .zip(r1.chunks_exact(2))
    {
        *o = 0.25 * (a[0] + a[1] + b[0] + b[1]);
    }
}

/// Halves a level of `pw` columns into `h` rows of `w` (`dst`), row by row with `row`; in the
/// AVX2 build where the CPU has it (the baseline build's byte loads and SSE conversions made the
/// pyramid about 4 % of a whole `brushcam mosaic` run).
#[inline(always)]
fn halve<T: Copy, R: Fn(&[T], &[T], &mut [f32])>(
    src: &[T],
    pw: usize,
    w: usize,
    h: usize,
    dst: &mut [f32],
    row: R,
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has just been checked to support AVX2.
        unsafe { halve_avx2(src, pw, w, h, dst, row) };
        return;
    }
    halve_rows(src, pw, w, h, dst, row)
}

/// The row loop of [`halve`], for either build.
#[inline(always)]
fn halve_rows<T: Copy, R: Fn(&[T], &[T], &mut [f32])>(
    src: &[T],
    pw: usize,
    w: usize,
    h: usize,
    dst: &mut [f32],
    row: R,
) {
    for (y, out) in dst.chunks_exact_mut(w).take(h).enumerate() {
        let r0 = &src[(2 * y) * pw..][..2 * w];
        let r1 = &src[(2 * y + 1) * pw..][..2 * w];
        row(r0, r1, out);
    }
}

/// [`halve_rows`] compiled for AVX2.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn halve_avx2<T: Copy, R: Fn(&[T], &[T], &mut [f32])>(
    src: &[T],
    pw: usize,
    w: usize,
    h: usize,
    dst: &mut [f32],
    row: R,
) {
    halve_rows(src, pw, w, h, dst, row)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_average_and_sample() {
        let (w, h) = (64usize, 32usize);
        let gray: Vec<u8> = (0..w * h).map(|i| ((i % w) * 2) as u8).collect();
        let mut p = Pyramid::default();
        p.build(&gray, w, h, 3);
        assert_eq!(
            p.len(),
            2,
            "32/2 = 16 rows is the last level at least 16 high"
        );
        let l1 = &p.coarse[0];
        assert_eq!((l1.width, l1.height), (32, 16));
        // Level-1 pixel x averages level-0 pixels 2x and 2x+1: values 4x and 4x+2.
        assert_eq!(l1.data[5], 21.0);
        // A ramp is reproduced exactly by bilinear sampling, on the 8-bit and the f32 levels.
        assert!((p.base.sample(10.25, 3.5) - 20.5).abs() < 1e-5);
        assert!((l1.sample(5.25, 3.5) - 22.0).abs() < 1e-5);
        assert!(p.base.contains(62.9, 30.9) && !p.base.contains(63.0, 0.0));
    }

    #[test]
    fn second_coarse_level_averages_the_first() {
        let (w, h) = (64usize, 64usize);
        let gray: Vec<u8> = (0..w * h).map(|i| ((i * 37) % 251) as u8).collect();
        let mut p = Pyramid::default();
        p.build(&gray, w, h, 3);
        assert_eq!(p.len(), 3);
        let (l1, l2) = (&p.coarse[0], &p.coarse[1]);
        // Level 2 pixel (x, y) is the mean of the 4x4 level-0 block it covers.
        for (x, y) in [(0usize, 0usize), (7, 3), (15, 15)] {
            let mut sum = 0u32;
            for dy in 0..4 {
                for dx in 0..4 {
                    sum += gray[(4 * y + dy) * w + 4 * x + dx] as u32;
                }
            }
            assert!((l2.data[y * 16 + x] - sum as f32 / 16.0).abs() < 1e-4);
        }
        assert_eq!((l1.width, l2.width), (32, 16));
    }

    #[test]
    fn the_avx2_build_gives_the_baseline_values_bit_for_bit() {
        // 100 columns: 50 outputs a row, not a multiple of the vector width.
        let (pw, ph) = (100usize, 66usize);
        let gray: Vec<u8> = (0..pw * ph).map(|i| ((i * 7919) % 256) as u8).collect();
        let (w, h) = (pw / 2, ph / 2);
        let (mut fast, mut base) = (vec![0f32; w * h], vec![0f32; w * h]);
        halve(&gray, pw, w, h, &mut fast, half_u8);
        halve_rows(&gray, pw, w, h, &mut base, half_u8);
        assert_eq!(fast, base);
        let (w2, h2) = (w / 2, h / 2);
        let (mut fast2, mut base2) = (vec![0f32; w2 * h2], vec![0f32; w2 * h2]);
        halve(&fast, w, w2, h2, &mut fast2, half_f32);
        halve_rows(&base, w, w2, h2, &mut base2, half_f32);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&fast2), bits(&base2));
        // The values themselves: the 2x2 mean of the level above.
        assert_eq!(
            fast[w + 3],
            0.25 * (gray[2 * pw + 6] as f32
                + gray[2 * pw + 7] as f32
                + gray[3 * pw + 6] as f32
                + gray[3 * pw + 7] as f32)
        );
    }
}
