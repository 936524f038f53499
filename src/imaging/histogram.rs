//! Per-channel RGB histograms with saturation counts: the instrument the thesis' whole adjustment
//! procedure (section 5.6) is read from.

/// 256-bin histograms of R, G and B.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbHistogram {
    pub bins: [[u32; 256]; 3],
    pub pixels: u64,
}

/// Summary statistics of one channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChannelStats {
    pub mean: f64,
    pub std: f64,
    pub min: u8,
    pub max: u8,
    /// Pixels at 255.
    pub saturated: u64,
    /// Pixels at or above the near-saturation level (250 by default).
    pub near_saturated: u64,
}

/// Level from which a pixel counts as nearly saturated.
pub const NEAR_SATURATION: u8 = 250;

impl Default for RgbHistogram {
    fn default() -> Self {
        RgbHistogram {
            bins: [[0; 256]; 3],
            pixels: 0,
        }
    }
}

impl RgbHistogram {
    /// Histogram of packed RGB8 pixels, every `step`-th pixel (1 = all).
    pub fn from_rgb(rgb: &[u8], step: usize) -> Self {
        let mut h = RgbHistogram::default();
        h.add_rgb(rgb, step);
        h
    }

    /// Adds packed RGB8 pixels, every `step`-th one.
    pub fn add_rgb(&mut self, rgb: &[u8], step: usize) {
        let step = step.max(1);
        for px in rgb.chunks_exact(3).step_by(step) {
            self.bins[0][px[0] as usize] += 1;
            self.bins[1][px[1] as usize] += 1;
            self.bins[2][px[2] as usize] += 1;
            self.pixels += 1;
        }
    }

    /// Statistics of channel `c` (0 = R, 1 = G, 2 = B).
    pub fn stats(&self, c: usize) -> ChannelStats {
        let bins = &self.bins[c.min(2)];
        let n: u64 = bins.iter().map(|&b| b as u64).sum();
        if n == 0 {
            return ChannelStats {
                mean: 0.0,
                std: 0.0,
                min: 0,
                max: 0,
                saturated: 0,
                near_saturated: 0,
            };
        }
        let mut sum = 0.0;
        let mut sum2 = 0.0;
        for (v, &b) in bins.iter().enumerate() {
            sum += v as f64 * b as f64;
            sum2 += (v * v) as f64 * b as f64;
        }
        let mean = sum / n as f64;
        let var = (sum2 / n as f64 - mean * mean).max(0.0);
        let min = bins.iter().position(|&b| b > 0).unwrap_or(0) as u8;
        let max = bins.iter().rposition(|&b| b > 0).unwrap_or(0) as u8;
        ChannelStats {
            mean,
            std: var.sqrt(),
            min,
            max,
            saturated: bins[255] as u64,
            near_saturated: bins[NEAR_SATURATION as usize..]
                .iter()
                .map(|&b| b as u64)
                .sum(),
        }
    }

    /// The level below which fraction `p` (0..=1) of channel `c`'s pixels lie.
    pub fn percentile(&self, c: usize, p: f64) -> u8 {
        let bins = &self.bins[c.min(2)];
        let n: u64 = bins.iter().map(|&b| b as u64).sum();
        if n == 0 {
            return 0;
        }
        let target = (p.clamp(0.0, 1.0) * n as f64).ceil().max(1.0) as u64;
        let mut acc = 0u64;
        for (v, &b) in bins.iter().enumerate() {
            acc += b as u64;
            if acc >= target {
                return v as u8;
            }
        }
        255
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_and_stats() {
        // 3 pixels: (0, 10, 255), (100, 10, 255), (200, 10, 250).
        let rgb = [0, 10, 255, 100, 10, 255, 200, 10, 250];
        let h = RgbHistogram::from_rgb(&rgb, 1);
        assert_eq!(h.pixels, 3);
        let r = h.stats(0);
        assert!((r.mean - 100.0).abs() < 1e-12);
        assert!((r.std - (20000.0f64 / 3.0).sqrt()).abs() < 1e-9);
        assert_eq!((r.min, r.max), (0, 200));
        let b = h.stats(2);
        assert_eq!((b.saturated, b.near_saturated), (2, 3));
        assert_eq!(h.stats(1).std, 0.0);
        assert_eq!(h.percentile(0, 0.5), 100);
        assert_eq!(h.percentile(0, 1.0), 200);
        assert_eq!(h.percentile(0, 0.0), 0);
    }

    #[test]
    fn step_subsamples() {
        let rgb: Vec<u8> = (0..30).map(|i| i as u8).collect();
        let h = RgbHistogram::from_rgb(&rgb, 2);
        assert_eq!(h.pixels, 5);
        assert_eq!(h.bins[0][0], 1);
        assert_eq!(h.bins[0][6], 1);
        assert_eq!(h.bins[0][3], 0);
    }
}
