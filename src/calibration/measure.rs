//! What the calibration steps read off a frame: the per-channel histogram of the raw sites (no
//! demosaicing, so a channel's histogram holds only its own sensor values), means, the 99.9th
//! percentile and saturation, and the linearity probe of step 2.

use crate::imaging::histogram::RgbHistogram;
use crate::imaging::Frame;

use super::planes::{self, Layout, Planes};
use super::CalibrationError;

/// Readings of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameReading {
    pub histogram: RgbHistogram,
    /// Mean of each channel over its own sites, digital numbers.
    pub mean: [f64; 3],
    /// 99.9th percentile of each channel.
    pub p999: [u8; 3],
    /// Pixels at 255 per channel.
    pub saturated: [u64; 3],
}

impl FrameReading {
    /// The brightest channel's 99.9th percentile.
    pub fn p999_max(&self) -> u8 {
        self.p999.iter().copied().max().unwrap_or(0)
    }

    pub fn any_saturated(&self) -> bool {
        self.saturated.iter().any(|&s| s > 0)
    }
}

/// Histogram of a frame by channel: raw Bayer sites go to their own channel; gray fills all
/// three; rgb8 and yuv420p (converted) count each pixel's three values.
pub fn histogram(frame: &Frame) -> Result<RgbHistogram, CalibrationError> {
    let p = Planes::from_frame(frame)?;
    let mut h = RgbHistogram::default();
    for (k, plane) in p.planes.iter().enumerate() {
        let channels: &[usize] = match p.layout {
            Layout::Gray => &[0, 1, 2],
            _ => &[p.layout.channel(k)],
        };
        for &v in plane {
            let b = v.clamp(0.0, 255.0) as usize;
            for &c in channels {
                h.bins[c][b] += 1;
            }
        }
    }
    h.pixels = (frame.width as u64) * (frame.height as u64);
    Ok(h)
}

/// Histogram, means, percentile and saturation of a frame.
pub fn read_frame(frame: &Frame) -> Result<FrameReading, CalibrationError> {
    let histogram = histogram(frame)?;
    let mean = [0, 1, 2].map(|c| histogram.stats(c).mean);
    let p999 = [0, 1, 2].map(|c| histogram.percentile(c, 0.999));
    let saturated = [0, 1, 2].map(|c| histogram.stats(c).saturated);
    Ok(FrameReading {
        histogram,
        mean,
        p999,
        saturated,
    })
}

/// Step 2's measurement: how the brightest part of the white target responds compared with its
/// middle, relative to a reference frame taken at a low light level at the same position.
///
/// The thesis saw the non-linearity as the channel histograms' envelopes narrowing (Fig. 16): the
/// brightest pixels stop growing in step with the rest. Here that is measured directly: the
/// brightest 0.5 % and the middle 20 % of each plane are picked on a heavily smoothed reference (so
/// that the choice does not favour pixels whose noise happened to be high), and
/// `compression = (sum of the frame / sum of the reference over the brightest) / (the same over
/// the middle)`. Same position, so the target's texture cancels; sums over thousands of pixels,
/// so the noise does. A linear response (or any power law, such as the light's own
/// brighter-is-redder tint) gives 1; the saturation-like bend gives less. Only the channel with
/// the most signal is judged: with neutral white balance and minimum gain it holds the most
/// electrons, so its well bends first, and it is the least noisy.
pub struct LinearityProbe {
    w: usize,
    h: usize,
    layout: Layout,
    /// Per plane: the brightest pixels and the middle ones, and the reference's sums over each.
    bright: Vec<Vec<usize>>,
    middle: Vec<Vec<usize>>,
    reference_sums: Vec<(f64, f64)>,
    /// The planes of the channel judged.
    judged: Vec<usize>,
}

/// Box radius of the smoothing that picks the pixel sets, plane pixels.
const SELECT_RADIUS: usize = 12;

fn set_sum(plane: &[f32], set: &[usize]) -> f64 {
    set.iter().map(|&i| plane[i] as f64).sum()
}

impl LinearityProbe {
    pub fn new(reference: &Frame) -> Result<Self, CalibrationError> {
        let r = Planes::from_frame(reference)?;
        // Stay away from the border, where the box is clipped.
        let m = SELECT_RADIUS;
        let mut bright = Vec::new();
        let mut middle = Vec::new();
        let mut sums = Vec::new();
        let mut smooth = Vec::new();
        for plane in &r.planes {
            planes::box_blur(plane, r.w, r.h, SELECT_RADIUS, &mut smooth);
            let mut idx: Vec<usize> = (0..plane.len())
                .filter(|&i| {
                    let (x, y) = (i % r.w, i / r.w);
                    x >= m && y >= m && x + m < r.w && y + m < r.h
                })
                .collect();
            if idx.len() < 100 {
                return Err(CalibrationError::Frame {
                    sequence: reference.sequence,
                    reason: "too small to measure linearity".into(),
                });
            }
            idx.sort_unstable_by(|&a, &b| smooth[a].total_cmp(&smooth[b]));
            let n = idx.len();
            let b = idx[n - n / 200 - 1..].to_vec();
            let mid = idx[2 * n / 5..3 * n / 5].to_vec();
            sums.push((set_sum(plane, &b), set_sum(plane, &mid)));
            bright.push(b);
            middle.push(mid);
        }
        let means = r.channel_means();
        let top = (0..3)
            .filter(|&c| means[c].is_some())
            .max_by(|&a, &b| means[a].unwrap_or(0.0).total_cmp(&means[b].unwrap_or(0.0)))
            .unwrap_or(1);
        let judged = (0..r.planes.len())
            .filter(|&k| r.layout.channel(k) == top)
            .collect();
        Ok(LinearityProbe {
            judged,
            w: r.w,
            h: r.h,
            layout: r.layout,
            bright,
            middle,
            reference_sums: sums,
        })
    }

    /// Compression of each plane's brightest pixels relative to its middle ones, and the mean over
    /// the judged channel's planes.
    pub fn compression(&self, frame: &Frame) -> Result<(Vec<f64>, f64), CalibrationError> {
        let f = Planes::from_frame(frame)?;
        if (f.w, f.h, f.layout) != (self.w, self.h, self.layout) {
            return Err(CalibrationError::Mismatch {
                what: format!(
                    "frame {}x{} does not match the linearity reference",
                    f.frame_w, f.frame_h
                ),
            });
        }
        let mut per_plane = Vec::new();
        for (k, plane) in f.planes.iter().enumerate() {
            let (rb, rm) = self.reference_sums[k];
            let b = set_sum(plane, &self.bright[k]) / rb.max(1e-9);
            let m = set_sum(plane, &self.middle[k]) / rm.max(1e-9);
            per_plane.push(if m > 0.0 { b / m } else { 1.0 });
        }
        let judged = self.judged.iter().map(|&k| per_plane[k]).sum::<f64>()
            / self.judged.len().max(1) as f64;
        Ok((per_plane, judged))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imaging::{BayerPattern, PixelFormat};

    #[test]
    fn bayer_histogram_counts_each_site_in_its_channel() {
        // RGGB 2x2: R=10, G=20, G=30, B=40.
        let f = Frame::new(
            PixelFormat::Bayer8(BayerPattern::Rggb),
            2,
            2,
            vec![10, 20, 30, 40],
        )
        .unwrap();
        let r = read_frame(&f).unwrap();
        assert_eq!(r.histogram.bins[0][10], 1);
        assert_eq!(r.histogram.bins[1][20] + r.histogram.bins[1][30], 2);
        assert_eq!(r.histogram.bins[2][40], 1);
        assert_eq!(r.mean, [10.0, 25.0, 40.0]);
        assert_eq!(r.p999, [10, 30, 40]);
    }

    #[test]
    fn compression_is_one_for_a_scaled_frame_and_below_for_a_clipped_one() {
        let (w, h) = (96u32, 80u32);
        let field =
            |x: u32, y: u32| 40.0 + 60.0 * (x as f64 / w as f64) + 20.0 * (y as f64 / h as f64);
        let make = |k: f64, clip: f64| {
            let data = (0..w * h)
                .map(|i| (field(i % w, i / w) * k).min(clip).round() as u8)
                .collect();
            Frame::new(PixelFormat::Gray8, w, h, data).unwrap()
        };
        let probe = LinearityProbe::new(&make(1.0, 255.0)).unwrap();
        let (_, c) = probe.compression(&make(2.0, 255.0)).unwrap();
        assert!((c - 1.0).abs() < 0.01, "{c}");
        let (_, c) = probe.compression(&make(2.0, 200.0)).unwrap();
        assert!(c < 0.97, "{c}");
    }
}
