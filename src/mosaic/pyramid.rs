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
                let src = &self.base.data;
                for y in 0..h {
                    let r0 = &src[(2 * y) * pw..(2 * y) * pw + 2 * w];
                    let r1 = &src[(2 * y + 1) * pw..(2 * y + 1) * pw + 2 * w];
                    let out = &mut dst.data[y * w..(y + 1) * w];
                    for ((o, a), b) in out
                        .iter_mut()
                        .zip(r0.chunks_exact(2))
                        .zip(r1.chunks_exact(2))
                    {
                        let sum = a[0] as u16 + a[1] as u16 + b[0] as u16 + b[1] as u16;
                        *o = 0.25 * sum as f32;
                    }
                }
            } else {
                let src = &prev[l - 1].data;
                for y in 0..h {
                    let r0 = &src[(2 * y) * pw..(2 * y) * pw + 2 * w];
                    let r1 = &src[(2 * y + 1) * pw..(2 * y + 1) * pw + 2 * w];
                    let out = &mut dst.data[y * w..(y + 1) * w];
                    for ((o, a), b) in out
                        .iter_mut()
                        .zip(r0.chunks_exact(2))
                        .zip(r1.chunks_exact(2))
                    {
                        *o = 0.25 * (a[0] + a[1] + b[0] + b[1]);
                    }
                }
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
}
