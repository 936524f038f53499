//! Image pyramids for coarse-to-fine registration: level 0 is the gray frame, each further level
//! halves both sides by 2x2 averaging (so centred coordinates scale exactly by 2 for even sizes).

/// One level: f32 gray values, row-major.
#[derive(Debug, Clone, Default)]
pub struct Level {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

impl Level {
    /// Bilinear sample at `(x, y)`; the caller keeps `0 <= x < w-1`, `0 <= y < h-1`.
    #[inline(always)]
    pub fn sample(&self, x: f32, y: f32) -> f32 {
        let (xi, yi) = (x as usize, y as usize);
        let (fx, fy) = (x - xi as f32, y - yi as f32);
        let i = yi * self.width + xi;
        let d = &self.data;
        let top = d[i] + fx * (d[i + 1] - d[i]);
        let bottom = d[i + self.width] + fx * (d[i + self.width + 1] - d[i + self.width]);
        top + fy * (bottom - top)
    }

    /// Whether a bilinear sample at `(x, y)` stays inside.
    #[inline(always)]
    pub fn contains(&self, x: f32, y: f32) -> bool {
        x >= 0.0 && y >= 0.0 && x < (self.width - 1) as f32 && y < (self.height - 1) as f32
    }
}

/// A pyramid with its buffers reused from frame to frame.
#[derive(Debug, Clone, Default)]
pub struct Pyramid {
    pub levels: Vec<Level>,
}

impl Pyramid {
    /// Rebuilds the pyramid from a gray frame with `count` levels (fewer if the frame gets too
    /// small). No allocation once the sizes are known.
    pub fn build(&mut self, gray: &[u8], width: usize, height: usize, count: usize) {
        let count = count.max(1);
        self.levels.resize_with(count, Level::default);
        let l0 = &mut self.levels[0];
        l0.width = width;
        l0.height = height;
        l0.data.clear();
        l0.data
            .extend(gray[..width * height].iter().map(|&v| v as f32));
        let mut built = 1;
        for l in 1..count {
            let (pw, ph) = (self.levels[l - 1].width, self.levels[l - 1].height);
            let (w, h) = (pw / 2, ph / 2);
            if w < 16 || h < 16 {
                break;
            }
            let (prev, rest) = self.levels.split_at_mut(l);
            let src = &prev[l - 1];
            let dst = &mut rest[0];
            dst.width = w;
            dst.height = h;
            dst.data.resize(w * h, 0.0);
            for y in 0..h {
                let r0 = &src.data[(2 * y) * pw..(2 * y) * pw + 2 * w];
                let r1 = &src.data[(2 * y + 1) * pw..(2 * y + 1) * pw + 2 * w];
                let out = &mut dst.data[y * w..(y + 1) * w];
                for (x, o) in out.iter_mut().enumerate() {
                    *o = 0.25 * (r0[2 * x] + r0[2 * x + 1] + r1[2 * x] + r1[2 * x + 1]);
                }
            }
            built += 1;
        }
        self.levels.truncate(built);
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
            p.levels.len(),
            2,
            "32/2 = 16 rows is the last level at least 16 high"
        );
        let l1 = &p.levels[1];
        assert_eq!((l1.width, l1.height), (32, 16));
        // Level-1 pixel x averages level-0 pixels 2x and 2x+1: values 4x and 4x+2.
        assert_eq!(l1.data[5], 21.0);
        // A ramp is reproduced exactly by bilinear sampling.
        assert!((p.levels[0].sample(10.25, 3.5) - 20.5).abs() < 1e-5);
        assert!(p.levels[0].contains(62.9, 30.9) && !p.levels[0].contains(63.0, 0.0));
    }
}
