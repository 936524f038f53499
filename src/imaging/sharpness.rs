//! The focus measure of the focus view (thesis sec. 5.4): Tenengrad (mean squared Sobel gradient)
//! divided by the intensity variance of the same area, on the nine areas of the thesis' focus
//! collage (corners, edge midpoints, centre), with the best figure seen so far and a tilt hint
//! when the corners disagree.
//!
//! Why normalised: the raw Tenengrad grows with the square of the contrast, so turning the light
//! or the shutter up would read as "sharper". Gradient energy and variance both scale with the
//! square of a gain and neither moves with an offset, so their ratio depends only on how the
//! texture is blurred. For white noise the figure is 1.5 (Sobel's gain of 4 per axis taken out);
//! a blurred area tends to 0.
//!
//! Frames are measured on a luminance plane: raw Bayer is binned 2x2 (one luminance sample per
//! Bayer cell, so no demosaicing artefact enters the measure), YUV uses its Y plane.

use super::frame::{Frame, PixelFormat};
use super::ImagingError;

/// A luminance plane of a frame, `scale` frame pixels per plane pixel along each axis.
#[derive(Debug, Clone, PartialEq)]
pub struct Luma {
    pub width: u32,
    pub height: u32,
    pub scale: u32,
    pub data: Vec<f32>,
}

impl Luma {
    /// The luminance of any frame format (Bayer binned 2x2, the others at full size).
    pub fn from_frame(frame: &Frame) -> Result<Self, ImagingError> {
        let (w, h) = (frame.width, frame.height);
        if w == 0 || h == 0 {
            return Err(ImagingError::EmptyFrame {
                width: w,
                height: h,
            });
        }
        let expected = frame.format.buffer_len(w, h);
        if frame.data.len() != expected {
            return Err(ImagingError::BufferSize {
                format: frame.format,
                width: w,
                height: h,
                expected,
                actual: frame.data.len(),
            });
        }
        let (wu, hu) = (w as usize, h as usize);
        Ok(match frame.format {
            PixelFormat::Bayer8(_) => {
                let (bw, bh) = (wu / 2, hu / 2);
                let mut data = Vec::with_capacity(bw * bh);
                for y in 0..bh {
                    let r0 = &frame.data[2 * y * wu..(2 * y + 1) * wu];
                    let r1 = &frame.data[(2 * y + 1) * wu..(2 * y + 2) * wu];
                    for x in 0..bw {
                        let s = r0[2 * x] as u32
                            + r0[2 * x + 1] as u32
                            + r1[2 * x] as u32
                            + r1[2 * x + 1] as u32;
                        data.push(s as f32 * 0.25);
                    }
                }
                Luma {
                    width: bw as u32,
                    height: bh as u32,
                    scale: 2,
                    data,
                }
            }
            PixelFormat::Gray8 | PixelFormat::Yuv420p => Luma {
                width: w,
                height: h,
                scale: 1,
                data: frame.data[..wu * hu].iter().map(|&v| v as f32).collect(),
            },
            PixelFormat::Rgb8 => Self::from_rgb(&frame.data, w, h)?,
        })
    }

    /// The mean of R, G and B of packed RGB8 (what the scripts' converted frames are).
    pub fn from_rgb(rgb: &[u8], width: u32, height: u32) -> Result<Self, ImagingError> {
        let n = width as usize * height as usize;
        if rgb.len() != 3 * n {
            return Err(ImagingError::BufferLength {
                what: "RGB input for the focus measure".into(),
                expected: 3 * n,
                actual: rgb.len(),
            });
        }
        Ok(Luma {
            width,
            height,
            scale: 1,
            data: rgb
                .chunks_exact(3)
                .map(|p| (p[0] as f32 + p[1] as f32 + p[2] as f32) / 3.0)
                .collect(),
        })
    }
}

/// A rectangle of a luminance plane.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Area {
    pub x: u32,
    pub y: u32,
    pub width: u32,
    pub height: u32,
}

/// The figure of one area.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sharpness {
    /// Tenengrad over variance: 1.5 for white noise, towards 0 when blurred.
    pub figure: f64,
    /// Standard deviation of the intensity, digital numbers (below a few DN the figure is noise).
    pub contrast: f64,
}

/// Below this contrast (DN) an area has no texture to focus on: its figure measures noise.
pub const MIN_CONTRAST: f64 = 2.0;

/// Contrast-normalised Tenengrad of `area` of `luma` (the one-pixel border of the area is the
/// Sobel's support and is not scored).
pub fn tenengrad(luma: &Luma, area: Area) -> Sharpness {
    let w = luma.width as usize;
    let x0 = area.x as usize;
    let y0 = area.y as usize;
    let x1 = (x0 + area.width as usize).min(w);
    let y1 = (y0 + area.height as usize).min(luma.height as usize);
    if x1 < x0 + 3 || y1 < y0 + 3 {
        return Sharpness {
            figure: 0.0,
            contrast: 0.0,
        };
    }
    let d = &luma.data;
    let (mut g2, mut sum, mut sum2, mut n) = (0.0f64, 0.0f64, 0.0f64, 0usize);
    for y in y0 + 1..y1 - 1 {
        let (up, mid, down) = ((y - 1) * w, y * w, (y + 1) * w);
        for x in x0 + 1..x1 - 1 {
            let p = |i: usize| d[i] as f64;
            let gx = (p(up + x + 1) + 2.0 * p(mid + x + 1) + p(down + x + 1))
                - (p(up + x - 1) + 2.0 * p(mid + x - 1) + p(down + x - 1));
            let gy = (p(down + x - 1) + 2.0 * p(down + x) + p(down + x + 1))
                - (p(up + x - 1) + 2.0 * p(up + x) + p(up + x + 1));
            g2 += gx * gx + gy * gy;
            let v = p(mid + x);
            sum += v;
            sum2 += v * v;
            n += 1;
        }
    }
    let n = n as f64;
    let mean = sum / n;
    let var = (sum2 / n - mean * mean).max(0.0);
    // The small floor keeps a blank area at 0 rather than dividing by nothing.
    let figure = if var > 1e-6 {
        g2 / n / (16.0 * var)
    } else {
        0.0
    };
    Sharpness {
        figure,
        contrast: var.sqrt(),
    }
}

/// The nine areas of the focus collage, row by row: top left, top, top right, left, centre,
/// right, bottom left, bottom, bottom right.
pub const AREA_NAMES: [&str; 9] = [
    "top_left",
    "top",
    "top_right",
    "left",
    "centre",
    "right",
    "bottom_left",
    "bottom",
    "bottom_right",
];

/// Index of an area name (`center` accepted).
pub fn area_index(name: &str) -> Option<usize> {
    let n = name.trim().to_ascii_lowercase().replace('-', "_");
    let n = if n == "center" { "centre".into() } else { n };
    AREA_NAMES.iter().position(|a| *a == n)
}

/// The nine areas of a `width` x `height` plane: squares of a sixth of the shorter side (at
/// least 16 px), a 32nd of each side in from the edges.
pub fn nine_areas(width: u32, height: u32) -> [Area; 9] {
    let side = (width.min(height) / 6).max(16).min(width).min(height);
    let xs = [
        (width / 32).min(width - side),
        (width - side) / 2,
        width - side - (width / 32).min(width - side),
    ];
    let ys = [
        (height / 32).min(height - side),
        (height - side) / 2,
        height - side - (height / 32).min(height - side),
    ];
    let mut out = [Area {
        x: 0,
        y: 0,
        width: side,
        height: side,
    }; 9];
    for (i, a) in out.iter_mut().enumerate() {
        a.x = xs[i % 3];
        a.y = ys[i / 3];
    }
    out
}

/// Which way the focus falls off across the frame.
///
/// Compared are the corners' figures relative to each corner's own best so far, not the raw
/// figures: how sharp an area can read depends on what is printed there (on the simulator's page
/// the raw corner figures of a level, focused head differ by 21 %), while every area of a level
/// head reaches its best at the same focus setting. So the hint needs a sweep through focus
/// first, as the operator does anyway.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TiltHint {
    /// (right corners - left corners) / their mean: positive when the right side is sharper.
    pub horizontal: f64,
    /// (bottom corners - top corners) / their mean: positive when the bottom is sharper.
    pub vertical: f64,
}

/// Corners that differ by more than this fraction of their mean are a tilt, not noise. Measured
/// on the simulator (`tests/focus_view.rs`): a level head reads at most 0.09 on either axis, the
/// axis across a 3 px tilt 0.19, the tilted axis 1.1.
pub const TILT_THRESHOLD: f64 = 0.3;

impl TiltHint {
    /// The hint from nine values in [`AREA_NAMES`] order (figures relative to their best).
    pub fn of(values: &[f64; 9]) -> Self {
        let rel = |a: f64, b: f64| {
            let m = 0.5 * (a + b);
            if m > 1e-9 {
                (a - b) / m
            } else {
                0.0
            }
        };
        let f = |i: usize| values[i];
        TiltHint {
            horizontal: rel(f(2) + f(8), f(0) + f(6)),
            vertical: rel(f(6) + f(8), f(0) + f(2)),
        }
    }

    /// Whether either axis is past [`TILT_THRESHOLD`].
    pub fn tilted(&self) -> bool {
        self.horizontal.abs() > TILT_THRESHOLD || self.vertical.abs() > TILT_THRESHOLD
    }

    /// What the operator reads: which side is soft, or that the corners agree.
    pub fn text(&self) -> String {
        let mut parts = Vec::new();
        if self.horizontal.abs() > TILT_THRESHOLD {
            let (soft, sharp) = if self.horizontal > 0.0 {
                ("left", "right")
            } else {
                ("right", "left")
            };
            parts.push(format!(
                "{soft} side softer than {sharp} ({:+.0} %)",
                100.0 * self.horizontal
            ));
        }
        if self.vertical.abs() > TILT_THRESHOLD {
            let (soft, sharp) = if self.vertical > 0.0 {
                ("top", "bottom")
            } else {
                ("bottom", "top")
            };
            parts.push(format!(
                "{soft} softer than {sharp} ({:+.0} %)",
                100.0 * self.vertical
            ));
        }
        if parts.is_empty() {
            "corners agree: the head sits level".into()
        } else {
            format!("tilt: {} - level the head", parts.join(", "))
        }
    }
}

/// The figures of the nine areas of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FocusReport {
    /// Areas in luminance-plane pixels, in [`AREA_NAMES`] order.
    pub areas: [Area; 9],
    pub figures: [Sharpness; 9],
    /// Frame pixels per luminance pixel (2 for raw Bayer).
    pub scale: u32,
}

impl FocusReport {
    /// Measures the nine areas of `luma`.
    pub fn measure(luma: &Luma) -> Self {
        let areas = nine_areas(luma.width, luma.height);
        let figures = areas.map(|a| tenengrad(luma, a));
        FocusReport {
            areas,
            figures,
            scale: luma.scale,
        }
    }

    /// Measures a frame of any format.
    pub fn of_frame(frame: &Frame) -> Result<Self, ImagingError> {
        Ok(Self::measure(&Luma::from_frame(frame)?))
    }

    /// Mean figure of the nine areas: the one number to focus by.
    pub fn mean(&self) -> f64 {
        self.figures.iter().map(|s| s.figure).sum::<f64>() / 9.0
    }

    pub fn figure(&self, area: usize) -> f64 {
        self.figures[area].figure
    }

    /// The area the frame pixel lies in, in frame pixels: `(x, y, width, height)`.
    pub fn frame_area(&self, i: usize) -> (u32, u32, u32, u32) {
        let a = self.areas[i];
        let s = self.scale;
        (a.x * s, a.y * s, a.width * s, a.height * s)
    }
}

/// The best figures seen since the last reset: what the operator turns the focus ring towards.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FocusTracker {
    best: Option<[f64; 9]>,
    best_mean: f64,
    last: Option<FocusReport>,
    frames: u64,
}

impl FocusTracker {
    pub fn new() -> Self {
        Self::default()
    }

    /// Takes one frame's figures.
    pub fn update(&mut self, report: FocusReport) {
        let mut best = self.best.unwrap_or([0.0; 9]);
        for (b, s) in best.iter_mut().zip(&report.figures) {
            *b = b.max(s.figure);
        }
        self.best = Some(best);
        self.best_mean = self.best_mean.max(report.mean());
        self.last = Some(report);
        self.frames += 1;
    }

    /// Forgets the best values (a new focusing attempt).
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    pub fn last(&self) -> Option<&FocusReport> {
        self.last.as_ref()
    }

    pub fn best(&self, area: usize) -> f64 {
        self.best.map_or(0.0, |b| b[area])
    }

    pub fn best_mean(&self) -> f64 {
        self.best_mean
    }

    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// The last frame's figure of each area over that area's best so far (1 at its best).
    pub fn relative(&self) -> Option<[f64; 9]> {
        let (last, best) = (self.last.as_ref()?, self.best?);
        let mut out = [0.0; 9];
        for (i, o) in out.iter_mut().enumerate() {
            *o = if best[i] > 1e-12 {
                last.figure(i) / best[i]
            } else {
                0.0
            };
        }
        Some(out)
    }

    /// The tilt hint of the last frame against the best so far (see [`TiltHint`]).
    pub fn tilt(&self) -> Option<TiltHint> {
        self.relative().map(|r| TiltHint::of(&r))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn noise_plane(w: u32, h: u32, seed: u64, gain: f32, offset: f32) -> Luma {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        Luma {
            width: w,
            height: h,
            scale: 1,
            data: (0..w * h)
                .map(|_| offset + gain * rng.gen::<f32>())
                .collect(),
        }
    }

    fn box_blur(l: &Luma, r: usize) -> Luma {
        let (w, h) = (l.width as usize, l.height as usize);
        let mut out = l.clone();
        for y in 0..h {
            for x in 0..w {
                let (mut s, mut n) = (0.0, 0.0);
                for yy in y.saturating_sub(r)..(y + r + 1).min(h) {
                    for xx in x.saturating_sub(r)..(x + r + 1).min(w) {
                        s += l.data[yy * w + xx];
                        n += 1.0;
                    }
                }
                out.data[y * w + x] = s / n;
            }
        }
        out
    }

    #[test]
    fn white_noise_reads_one_and_a_half_and_blur_lowers_an_edge() {
        let l = noise_plane(96, 96, 1, 200.0, 10.0);
        let all = Area {
            x: 0,
            y: 0,
            width: 96,
            height: 96,
        };
        let noise = tenengrad(&l, all).figure;
        // Measured 1.477 (the expectation for independent pixels is 1.5).
        assert!((noise - 1.5).abs() < 0.05, "{noise}");
        // A step edge: blurred into a ramp of width w, its gradient energy over its variance
        // falls as 1 / w. (Blurring white noise does not lower the figure: the noise's energy
        // at the highest frequencies is what Sobel passes least.)
        let mut edge = noise_plane(64, 64, 1, 0.0, 20.0);
        for (i, v) in edge.data.iter_mut().enumerate() {
            if i % 64 >= 32 {
                *v += 100.0;
            }
        }
        let mut last = tenengrad(&edge, all).figure;
        for r in 1..4 {
            let f = tenengrad(&box_blur(&edge, r), all).figure;
            assert!(f < 0.85 * last, "radius {r}: {f} after {last}");
            last = f;
        }
    }

    #[test]
    fn light_level_and_offset_do_not_move_the_figure() {
        let a = Area {
            x: 4,
            y: 4,
            width: 60,
            height: 60,
        };
        let base = tenengrad(&box_blur(&noise_plane(70, 70, 2, 100.0, 0.0), 1), a);
        let bright = tenengrad(&box_blur(&noise_plane(70, 70, 2, 230.0, 20.0), 1), a);
        assert!(
            (base.figure - bright.figure).abs() < 1e-4 * base.figure,
            "{base:?} {bright:?}"
        );
        assert!((bright.contrast / base.contrast - 2.3).abs() < 1e-3);
    }

    #[test]
    fn nine_areas_lie_inside_and_in_order() {
        for (w, h) in [(512u32, 384u32), (320, 240), (40, 20)] {
            let areas = nine_areas(w, h);
            for a in &areas {
                assert!(a.x + a.width <= w && a.y + a.height <= h, "{w}x{h} {a:?}");
            }
            assert!(areas[0].x < areas[1].x && areas[1].x < areas[2].x);
            assert!(areas[0].y < areas[3].y && areas[3].y < areas[6].y);
            assert_eq!(areas[4].x, (w - areas[4].width) / 2);
        }
        assert_eq!(area_index("center"), Some(4));
        assert_eq!(area_index("bottom-right"), Some(8));
        assert_eq!(area_index("middle"), None);
    }

    #[test]
    fn tilt_hint_names_the_soft_side() {
        let l = noise_plane(120, 120, 3, 200.0, 0.0);
        let sharp = FocusReport::measure(&l);
        let mut tracker = FocusTracker::new();
        tracker.update(sharp.clone());
        let level = tracker.tilt().unwrap();
        assert!(!level.tilted(), "{level:?}");
        let mut soft = sharp;
        for i in [2, 5, 8] {
            soft.figures[i].figure *= 0.3;
        }
        tracker.update(soft);
        let t = tracker.tilt().unwrap();
        assert!(
            t.horizontal < -TILT_THRESHOLD && t.vertical.abs() < 0.05,
            "{t:?}"
        );
        assert!(
            t.text().contains("right side softer than left"),
            "{}",
            t.text()
        );
    }

    #[test]
    fn bayer_frames_are_binned_and_bad_buffers_refused() {
        use crate::imaging::BayerPattern;
        let f = Frame {
            format: PixelFormat::Bayer8(BayerPattern::Rggb),
            width: 4,
            height: 2,
            sequence: 0,
            timestamp: std::time::Duration::ZERO,
            data: vec![0, 4, 8, 8, 4, 0, 8, 8],
        };
        let l = Luma::from_frame(&f).unwrap();
        assert_eq!((l.width, l.height, l.scale), (2, 1, 2));
        assert_eq!(l.data, vec![2.0, 8.0]);
        let bad = Frame {
            data: vec![0; 5],
            ..f
        };
        assert!(Luma::from_frame(&bad).is_err());
        let mut tracker = FocusTracker::new();
        let report = FocusReport::measure(&noise_plane(64, 64, 4, 100.0, 0.0));
        let m = report.mean();
        tracker.update(report);
        assert_eq!(tracker.best_mean(), m);
        assert_eq!(tracker.frames(), 1);
    }
}
