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
/// brightest pixels stop growing in step with the rest. Here that is measured directly: with
/// `ratio = frame / reference` per pixel (both box-smoothed against noise, same position so the
/// target's texture cancels), `compression = median ratio of the brightest 1 % / median ratio of
/// the middle 20 %`. A linear response (or any power law, such as the light's own
/// brighter-is-redder tint) gives 1; the saturation-like bend gives less.
pub struct LinearityProbe {
    reference: Planes,
    /// Per plane: indices of the brightest pixels and of the middle ones (by the reference).
    bright: Vec<Vec<usize>>,
    middle: Vec<Vec<usize>>,
}

/// Box radius of the smoothing, plane pixels.
const SMOOTH_RADIUS: usize = 4;

fn smoothed(p: &Planes) -> Planes {
    let mut out = p.clone();
    let mut tmp = Vec::new();
    for plane in out.planes.iter_mut() {
        planes::box_blur(plane, p.w, p.h, SMOOTH_RADIUS, &mut tmp);
        std::mem::swap(plane, &mut tmp);
    }
    out
}

impl LinearityProbe {
    pub fn new(reference: &Frame) -> Result<Self, CalibrationError> {
        let r = smoothed(&Planes::from_frame(reference)?);
        // Stay away from the border, where the box is clipped.
        let m = 2 * SMOOTH_RADIUS;
        let mut bright = Vec::new();
        let mut middle = Vec::new();
        for plane in &r.planes {
            let mut idx: Vec<usize> = (0..plane.len())
                .filter(|&i| {
                    let (x, y) = (i % r.w, i / r.w);
                    x >= m && y >= m && x + m < r.w && y + m < r.h
                })
                .collect();
            idx.sort_unstable_by(|&a, &b| plane[a].total_cmp(&plane[b]));
            let n = idx.len();
            bright.push(idx[n - n / 100 - 1..].to_vec());
            middle.push(idx[2 * n / 5..3 * n / 5].to_vec());
        }
        Ok(LinearityProbe {
            reference: r,
            bright,
            middle,
        })
    }

    /// Compression of each plane's brightest pixels relative to its middle ones, and the smallest.
    pub fn compression(&self, frame: &Frame) -> Result<(Vec<f64>, f64), CalibrationError> {
        let f = smoothed(&Planes::from_frame(frame)?);
        if (f.w, f.h, f.layout) != (self.reference.w, self.reference.h, self.reference.layout) {
            return Err(CalibrationError::Mismatch {
                what: format!(
                    "frame {}x{} does not match the linearity reference {}x{}",
                    f.frame_w, f.frame_h, self.reference.frame_w, self.reference.frame_h
                ),
            });
        }
        let mut per_plane = Vec::new();
        for (k, plane) in f.planes.iter().enumerate() {
            let reference = &self.reference.planes[k];
            let ratios = |set: &[usize]| -> f64 {
                let v: Vec<f64> = set
                    .iter()
                    .map(|&i| plane[i] as f64 / (reference[i] as f64).max(0.5))
                    .collect();
                planes::median(&v)
            };
            let mid = ratios(&self.middle[k]);
            per_plane.push(if mid > 0.0 {
                ratios(&self.bright[k]) / mid
            } else {
                1.0
            });
        }
        let worst = per_plane.iter().copied().fold(f64::MAX, f64::min);
        Ok((per_plane, worst))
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
        let (w, h) = (64u32, 48u32);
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
