//! Finding a frame in what is already mapped: phase correlation of low-resolution thumbnails
//! (one coarse pyramid level, about 128 px wide) between a frame and stored keyframes, giving
//! whole-thumbnail-pixel translation candidates for the fine direct registration to confirm.
//!
//! Used twice by the keyframe method: to acquire the motion when there is no prediction to go by
//! (a start from standstill, the first frame after a keyframe that failed) and to relocalise
//! after the track was lost (near the last pose first, then across every stored keyframe in
//! bounded slices a frame, so a frame never costs more than its budget and runs stay
//! deterministic). Keyframe spectra are computed once, when the keyframe is taken; a search
//! costs one forward FFT of the frame and one inverse FFT per keyframe tried.

use std::sync::Arc;

use rustfft::num_complex::Complex32;
use rustfft::{Fft, FftPlanner};

use super::pyramid::{Plane, Pyramid};

/// Thumbnails are the first pyramid level at most this wide.
const THUMB_MAX_WIDTH: usize = 160;

/// Phase-correlation peaks kept per correlation.
pub const PEAKS: usize = 3;

/// The pyramid level used for thumbnails of frames `width` wide, within `levels` built levels.
pub fn thumbnail_level(width: usize, levels: usize) -> usize {
    let mut l = 0;
    while l + 1 < levels && (width >> l) > THUMB_MAX_WIDTH {
        l += 1;
    }
    l
}

/// A keyframe's thumbnail spectrum (windowed, zero-mean), in the correlator's layout.
#[derive(Debug, Clone, Default)]
pub struct Spectrum {
    pub level: usize,
    pub width: usize,
    pub height: usize,
    data: Vec<Complex32>,
}

impl Spectrum {
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
}

/// One translation candidate: level-0 pixels (keyframe points to frame points), and the height
/// of the phase-correlation peak (1 for identical images, near 0 for unrelated ones).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Peak {
    pub tx: f64,
    pub ty: f64,
    pub strength: f32,
}

/// FFT plans and scratch for one thumbnail size; nothing is allocated once the size is known,
/// except a keyframe's own spectrum.
#[derive(Default)]
pub struct PhaseCorrelator {
    size: (usize, usize),
    level: usize,
    row_fwd: Option<Arc<dyn Fft<f32>>>,
    col_fwd: Option<Arc<dyn Fft<f32>>>,
    row_inv: Option<Arc<dyn Fft<f32>>>,
    col_inv: Option<Arc<dyn Fft<f32>>>,
    window: Vec<f32>,
    buf: Vec<Complex32>,
    tmp: Vec<Complex32>,
    scratch: Vec<Complex32>,
    /// The current frame's spectrum, valid when `frame_valid`.
    frame: Vec<Complex32>,
    frame_valid: bool,
    surface: Vec<f32>,
}

impl std::fmt::Debug for PhaseCorrelator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PhaseCorrelator")
            .field("size", &self.size)
            .field("level", &self.level)
            .field("frame_valid", &self.frame_valid)
            .finish()
    }
}

impl PhaseCorrelator {
    /// Plans for the thumbnail level of `pyramid` (done once per frame size).
    fn prepare(&mut self, pyramid: &Pyramid) -> bool {
        let level = thumbnail_level(pyramid.base.width, pyramid.len());
        let (w, h) = level_size(pyramid, level);
        if w < 8 || h < 8 {
            return false;
        }
        if self.size != (w, h) || self.level != level || self.row_fwd.is_none() {
            let mut planner = FftPlanner::<f32>::new();
            self.row_fwd = Some(planner.plan_fft_forward(w));
            self.col_fwd = Some(planner.plan_fft_forward(h));
            self.row_inv = Some(planner.plan_fft_inverse(w));
            self.col_inv = Some(planner.plan_fft_inverse(h));
            self.size = (w, h);
            self.level = level;
            // Separable Hann window: the thumbnail's borders would otherwise correlate as edges.
            let hann = |i: usize, n: usize| {
                0.5 - 0.5 * (std::f32::consts::TAU * (i as f32 + 0.5) / n as f32).cos()
            };
            self.window = (0..w * h)
                .map(|i| hann(i % w, w) * hann(i / w, h))
                .collect();
            let n = w * h;
            self.buf = vec![Complex32::default(); n];
            self.tmp = vec![Complex32::default(); n];
            self.frame = vec![Complex32::default(); n];
            self.surface = vec![0.0; n];
            let need = [&self.row_fwd, &self.col_fwd, &self.row_inv, &self.col_inv]
                .iter()
                .filter_map(|f| f.as_ref().map(|f| f.get_inplace_scratch_len()))
                .max()
                .unwrap_or(0);
            self.scratch = vec![Complex32::default(); need];
        }
        true
    }

    /// Windowed, zero-mean forward 2-D FFT of the thumbnail level of `pyramid` into `self.tmp`
    /// (transposed layout: `w` rows of `h`).
    fn forward(&mut self, pyramid: &Pyramid) {
        let (w, h) = self.size;
        let level = self.level;
        let n = w * h;
        let mean = {
            let mut s = 0f64;
            for i in 0..n {
                s += at(pyramid, level, i) as f64;
            }
            (s / n as f64) as f32
        };
        for i in 0..n {
            self.buf[i] = Complex32::new((at(pyramid, level, i) - mean) * self.window[i], 0.0);
        }
        if let Some(f) = &self.row_fwd {
            f.process_with_scratch(&mut self.buf, &mut self.scratch);
        }
        transpose(&self.buf, &mut self.tmp, w, h);
        if let Some(f) = &self.col_fwd {
            f.process_with_scratch(&mut self.tmp, &mut self.scratch);
        }
    }

    /// A keyframe's spectrum from its pyramid (allocates the spectrum it returns).
    pub fn spectrum(&mut self, pyramid: &Pyramid) -> Spectrum {
        if !self.prepare(pyramid) {
            return Spectrum::default();
        }
        self.forward(pyramid);
        Spectrum {
            level: self.level,
            width: self.size.0,
            height: self.size.1,
            data: self.tmp.clone(),
        }
    }

    /// Forgets the current frame's spectrum (a new frame arrived).
    pub fn new_frame(&mut self) {
        self.frame_valid = false;
    }

    /// Phase correlation of the current frame (`pyramid`, its spectrum computed on first use
    /// after [`Self::new_frame`]) against `key`: the strongest `PEAKS` translation candidates,
    /// strongest first. Empty when the sizes differ.
    pub fn correlate(&mut self, key: &Spectrum, pyramid: &Pyramid, peaks: &mut Vec<Peak>) {
        peaks.clear();
        if key.is_empty() || !self.prepare(pyramid) {
            return;
        }
        let (w, h) = self.size;
        if (key.width, key.height, key.level) != (w, h, self.level) {
            return;
        }
        if !self.frame_valid {
            self.forward(pyramid);
            std::mem::swap(&mut self.frame, &mut self.tmp);
            self.frame_valid = true;
        }
        // Normalised cross-power spectrum F_frame conj(F_key): its inverse peaks at the shift of
        // the frame's content against the keyframe's.
        for ((t, f), k) in self.tmp.iter_mut().zip(&self.frame).zip(&key.data) {
            let c = f * k.conj();
            let m = c.norm();
            *t = if m > 1e-12 {
                c / m
            } else {
                Complex32::default()
            };
        }
        if let Some(f) = &self.col_inv {
            f.process_with_scratch(&mut self.tmp, &mut self.scratch);
        }
        transpose(&self.tmp, &mut self.buf, h, w);
        if let Some(f) = &self.row_inv {
            f.process_with_scratch(&mut self.buf, &mut self.scratch);
        }
        let norm = 1.0 / (w * h) as f32;
        for (s, b) in self.surface.iter_mut().zip(&self.buf) {
            *s = b.re * norm;
        }
        let scale = (1u64 << self.level) as f64;
        for _ in 0..PEAKS {
            let (mut best, mut at_i) = (f32::MIN, usize::MAX);
            for (i, &v) in self.surface.iter().enumerate() {
                if v > best {
                    best = v;
                    at_i = i;
                }
            }
            if at_i == usize::MAX || best <= 0.0 {
                break;
            }
            let (px, py) = (at_i % w, at_i / w);
            // Subpixel peak by a parabola through the neighbours (wrapping, as the FFT does).
            let v = |x: usize, y: usize| self.surface[(y % h) * w + (x % w)];
            let sub = |m: f32, c: f32, p: f32| {
                let d = m - 2.0 * c + p;
                if d < 0.0 {
                    (0.5 * (m - p) / d).clamp(-0.5, 0.5) as f64
                } else {
                    0.0
                }
            };
            let fx = sub(v(px + w - 1, py), best, v(px + 1, py));
            let fy = sub(v(px, py + h - 1), best, v(px, py + 1));
            let signed = |p: usize, n: usize| {
                if p > n / 2 {
                    p as f64 - n as f64
                } else {
                    p as f64
                }
            };
            // The peak's energy spreads over its neighbours at a subpixel shift: sum the 3x3.
            let mut strength = 0.0;
            for dy in [h - 1, 0, 1] {
                for dx in [w - 1, 0, 1] {
                    strength += v(px + dx, py + dy).max(0.0);
                }
            }
            peaks.push(Peak {
                tx: (signed(px, w) - fx) * scale,
                ty: (signed(py, h) - fy) * scale,
                strength,
            });
            // Suppress the peak's neighbourhood before the next one.
            for dy in 0..5 {
                for dx in 0..5 {
                    let (x, y) = ((px + w + dx - 2) % w, (py + h + dy - 2) % h);
                    self.surface[y * w + x] = f32::MIN;
                }
            }
        }
    }
}

fn level_size(p: &Pyramid, level: usize) -> (usize, usize) {
    match level {
        0 => (p.base.width, p.base.height),
        l => (p.coarse[l - 1].width, p.coarse[l - 1].height),
    }
}

#[inline]
fn at(p: &Pyramid, level: usize, i: usize) -> f32 {
    match level {
        0 => p.base.at(i),
        l => p.coarse[l - 1].data[i],
    }
}

/// `src` (`h` rows of `w`) into `dst` (`w` rows of `h`).
fn transpose(src: &[Complex32], dst: &mut [Complex32], w: usize, h: usize) {
    for y in 0..h {
        for x in 0..w {
            dst[x * h + y] = src[y * w + x];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn texture(w: usize, h: usize, dx: f64, dy: f64) -> Vec<u8> {
        (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64 - dx, (i / w) as f64 - dy);
                let v = 128.0
                    + 40.0 * (0.031 * x + 0.017 * y).sin()
                    + 30.0 * (0.057 * x - 0.043 * y).cos()
                    + 25.0 * (0.11 * x + 0.07 * y + 1.0).sin() * (0.013 * y).cos();
                v.round().clamp(0.0, 255.0) as u8
            })
            .collect()
    }

    #[test]
    fn thumbnail_levels_stay_near_128_px() {
        assert_eq!(thumbnail_level(1024, 4), 3);
        assert_eq!(thumbnail_level(1024, 2), 1);
        assert_eq!(thumbnail_level(320, 4), 1);
        assert_eq!(thumbnail_level(160, 4), 0);
    }

    /// The frame's content shifted by (t) against the keyframe's: the strongest peak is the
    /// shift, in level-0 pixels, to within a level-3 pixel.
    #[test]
    fn finds_known_translations() {
        let (w, h) = (1024usize, 768usize);
        let key = texture(w, h, 0.0, 0.0);
        let mut kp = Pyramid::default();
        kp.build(&key, w, h, 4);
        let mut pc = PhaseCorrelator::default();
        let spectrum = pc.spectrum(&kp);
        assert_eq!(
            (spectrum.width, spectrum.height, spectrum.level),
            (128, 96, 3)
        );
        let mut peaks = Vec::new();
        for (tx, ty) in [(28.0, 0.0), (-150.0, 37.0), (301.0, -203.0)] {
            let frame = texture(w, h, tx, ty);
            let mut fp = Pyramid::default();
            fp.build(&frame, w, h, 4);
            pc.new_frame();
            pc.correlate(&spectrum, &fp, &mut peaks);
            let p = peaks[0];
            assert!(
                (p.tx - tx).abs() < 8.0 && (p.ty - ty).abs() < 8.0,
                "({tx}, {ty}) -> {p:?}"
            );
            assert!(p.strength > 0.1, "{p:?}");
        }
        // Unrelated content: no strong peak.
        let other: Vec<u8> = (0..w * h)
            .map(|i| ((i * 7919 + (i / w) * 104_729) % 251) as u8)
            .collect();
        let mut fp = Pyramid::default();
        fp.build(&other, w, h, 4);
        pc.new_frame();
        pc.correlate(&spectrum, &fp, &mut peaks);
        assert!(peaks.iter().all(|p| p.strength < 0.1), "{peaks:?}");
    }
}
