//! Sub-pixel accuracy of template trackers (issue 8): a per-template inverse-compositional
//! Lucas-Kanade translation step ([`TemplateLk`]). The study that measures it against the thesis'
//! inverse-SSE refinement on real texture is test support (`tests/support/subpixel_study.rs`),
//! since it renders from the simulator.
//!
//! The LK step is written by hand because it works on one small `u8` template with buffers reused
//! between calls; imageproc and friends offer no sub-pixel template refinement.

use nalgebra::{Matrix2, Vector2};

/// Errors of the sub-pixel refinement.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SubpixelError {
    /// The template (with the one-pixel gradient margin) does not fit in the image there.
    #[error("a {size}x{size} template at ({x}, {y}) leaves the {width}x{height} image (gradients need one more pixel on each side)")]
    TemplateOutside {
        x: i64,
        y: i64,
        size: usize,
        width: usize,
        height: usize,
    },
    /// The template has no texture in some direction: its gradient matrix is singular.
    #[error("the template at ({x}, {y}) is flat in some direction (gradient matrix determinant {det:.3e})")]
    FlatTemplate { x: i64, y: i64, det: f64 },
    /// The template size is even or below 3.
    #[error("template size {size} must be odd and at least 3")]
    BadTemplateSize { size: usize },
}

/// How the image is sampled between pixels by the LK step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Interpolation {
    /// Bilinear: cheap, but its smoothing varies with the fractional position and pulls the
    /// estimate a little towards integer and half-integer positions.
    Bilinear,
    /// Catmull-Rom bicubic: much closer to the band-limited image, so the pull nearly vanishes.
    Bicubic,
}

/// Parameters of the LK step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LkConfig {
    /// Gauss-Newton iterations at most.
    pub iterations: u32,
    /// Stop when the update is below this many pixels.
    pub epsilon: f64,
    pub interpolation: Interpolation,
    /// Give up when the estimate wanders further than this from the start (pixels).
    pub max_move: f64,
}

impl Default for LkConfig {
    fn default() -> Self {
        LkConfig {
            iterations: 20,
            epsilon: 1e-4,
            interpolation: Interpolation::Bicubic,
            max_move: 2.0,
        }
    }
}

/// Result of one LK refinement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LkResult {
    /// Refined template centre in the image, pixels.
    pub x: f64,
    pub y: f64,
    /// Iterations used.
    pub iterations: u32,
    /// RMS residual per template pixel at the end, gray levels.
    pub rms: f64,
    /// Whether the last update was below `epsilon`.
    pub converged: bool,
}

/// An odd `n` x `n` template cut at an integer position of a reference frame, refined in a new
/// frame by inverse-compositional Gauss-Newton on translation (Baker and Matthews): the template's
/// gradients and the 2x2 Hessian are computed once, each iteration only samples the new frame.
#[derive(Debug, Clone)]
pub struct TemplateLk {
    n: usize,
    values: Vec<f32>,
    gx: Vec<f32>,
    gy: Vec<f32>,
    h_inv: Matrix2<f64>,
    ready: bool,
}

impl TemplateLk {
    pub fn new(size: usize) -> Result<Self, SubpixelError> {
        if size < 3 || size & 1 == 0 {
            return Err(SubpixelError::BadTemplateSize { size });
        }
        let m = size * size;
        Ok(TemplateLk {
            n: size,
            values: vec![0.0; m],
            gx: vec![0.0; m],
            gy: vec![0.0; m],
            h_inv: Matrix2::zeros(),
            ready: false,
        })
    }

    pub fn size(&self) -> usize {
        self.n
    }

    /// Cuts the template centred at pixel `(x, y)` of `gray` (`width` x `height`) and precomputes
    /// its central-difference gradients and the inverse Hessian.
    pub fn set_template(
        &mut self,
        gray: &[u8],
        width: usize,
        height: usize,
        x: i64,
        y: i64,
    ) -> Result<(), SubpixelError> {
        let h = (self.n / 2) as i64;
        self.ready = false;
        if x - h < 1
            || y - h < 1
            || x + h + 1 >= width as i64
            || y + h + 1 >= height as i64
            || gray.len() < width * height
        {
            return Err(SubpixelError::TemplateOutside {
                x,
                y,
                size: self.n,
                width,
                height,
            });
        }
        let (mut sxx, mut sxy, mut syy) = (0f64, 0f64, 0f64);
        let mut k = 0;
        for j in -h..=h {
            for i in -h..=h {
                let idx = ((y + j) as usize) * width + (x + i) as usize;
                let gx = 0.5 * (gray[idx + 1] as f32 - gray[idx - 1] as f32);
                let gy = 0.5 * (gray[idx + width] as f32 - gray[idx - width] as f32);
                self.values[k] = gray[idx] as f32;
                self.gx[k] = gx;
                self.gy[k] = gy;
                sxx += (gx * gx) as f64;
                sxy += (gx * gy) as f64;
                syy += (gy * gy) as f64;
                k += 1;
            }
        }
        let hess = Matrix2::new(sxx, sxy, sxy, syy);
        let det = hess.determinant();
        // Relative to the trace squared, so that the test does not depend on contrast.
        if det <= 1e-6 * (sxx + syy).powi(2) || !det.is_finite() {
            return Err(SubpixelError::FlatTemplate { x, y, det });
        }
        self.h_inv = hess
            .try_inverse()
            .ok_or(SubpixelError::FlatTemplate { x, y, det })?;
        self.ready = true;
        Ok(())
    }

    /// Refines the template's position in `gray` starting from centre `start` (for example the
    /// integer SSE minimum). `None` when no template is set, the template leaves the image or the
    /// estimate runs off by more than `max_move`.
    pub fn refine(
        &self,
        gray: &[u8],
        width: usize,
        height: usize,
        start: (f64, f64),
        config: &LkConfig,
    ) -> Option<LkResult> {
        if !self.ready || gray.len() < width * height {
            return None;
        }
        let h = (self.n / 2) as f64;
        let mut p = Vector2::new(start.0, start.1);
        let (mut iterations, mut converged, mut rms) = (0, false, f64::NAN);
        // Bicubic needs one more pixel before and two after; bilinear one after.
        let (lo, hi) = match config.interpolation {
            Interpolation::Bilinear => (0.0, 1.0),
            Interpolation::Bicubic => (1.0, 2.0),
        };
        for _ in 0..config.iterations.max(1) {
            let (x0, y0) = (p.x - h, p.y - h);
            if x0 < lo
                || y0 < lo
                || x0 + 2.0 * h >= width as f64 - hi
                || y0 + 2.0 * h >= height as f64 - hi
            {
                return None;
            }
            iterations += 1;
            let (mut bx, mut by, mut e2) = (0f64, 0f64, 0f64);
            let mut k = 0;
            for j in 0..self.n {
                for i in 0..self.n {
                    let (sx, sy) = (x0 + i as f64, y0 + j as f64);
                    let v = match config.interpolation {
                        Interpolation::Bilinear => bilinear(gray, width, sx, sy),
                        Interpolation::Bicubic => bicubic(gray, width, sx, sy),
                    };
                    let e = (v - self.values[k]) as f64;
                    bx += self.gx[k] as f64 * e;
                    by += self.gy[k] as f64 * e;
                    e2 += e * e;
                    k += 1;
                }
            }
            rms = (e2 / (self.n * self.n) as f64).sqrt();
            // Inverse compositional: W(x; p) <- W(x; p) o W(x; dp)^-1 = x + p - dp.
            let dp = self.h_inv * Vector2::new(bx, by);
            p -= dp;
            if (p.x - start.0).hypot(p.y - start.1) > config.max_move {
                return None;
            }
            if dp.norm() < config.epsilon {
                converged = true;
                break;
            }
        }
        Some(LkResult {
            x: p.x,
            y: p.y,
            iterations,
            rms,
            converged,
        })
    }
}

#[inline]
fn bilinear(d: &[u8], w: usize, x: f64, y: f64) -> f32 {
    let (xi, yi) = (x.floor() as usize, y.floor() as usize);
    let (fx, fy) = ((x - xi as f64) as f32, (y - yi as f64) as f32);
    let i = yi * w + xi;
    let (a, b, c, e) = (
        d[i] as f32,
        d[i + 1] as f32,
        d[i + w] as f32,
        d[i + w + 1] as f32,
    );
    let top = a + fx * (b - a);
    let bottom = c + fx * (e - c);
    top + fy * (bottom - top)
}

#[inline]
fn bicubic(d: &[u8], w: usize, x: f64, y: f64) -> f32 {
    let (xi, yi) = (x.floor() as usize, y.floor() as usize);
    let wx = crate::imaging::interp::catmull_rom((x - xi as f64) as f32);
    let wy = crate::imaging::interp::catmull_rom((y - yi as f64) as f32);
    let mut acc = 0f32;
    for (r, &wr) in wy.iter().enumerate() {
        let row = (yi + r - 1) * w + xi - 1;
        let s = &d[row..row + 4];
        acc += wr
            * (wx[0] * s[0] as f32
                + wx[1] * s[1] as f32
                + wx[2] * s[2] as f32
                + wx[3] * s[3] as f32);
    }
    acc
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A smooth band-limited texture sampled at a shift.
    fn texture(w: usize, h: usize, dx: f64, dy: f64) -> Vec<u8> {
        (0..w * h)
            .map(|i| {
                let x = (i % w) as f64 - dx;
                let y = (i / w) as f64 - dy;
                let v = 128.0
                    + 50.0 * (0.31 * x + 0.2 * y).sin()
                    + 40.0 * (0.17 * x - 0.43 * y).cos()
                    + 20.0 * (0.52 * x + 0.11 * y).sin();
                v.round().clamp(0.0, 255.0) as u8
            })
            .collect()
    }

    #[test]
    fn lk_recovers_known_shift() {
        let (w, h) = (64usize, 64usize);
        let a = texture(w, h, 0.0, 0.0);
        let mut lk = TemplateLk::new(15).unwrap();
        lk.set_template(&a, w, h, 32, 32).unwrap();
        for (dx, dy) in [(0.3, -0.2), (1.7, 0.45), (-0.5, 0.9)] {
            let b = texture(w, h, dx, dy);
            for interpolation in [Interpolation::Bilinear, Interpolation::Bicubic] {
                let cfg = LkConfig {
                    interpolation,
                    ..LkConfig::default()
                };
                let start = ((32.0 + dx).round(), (32.0 + dy).round());
                let r = lk.refine(&b, w, h, start, &cfg).expect("converges");
                // Only the 8-bit rounding of both images limits the estimate.
                let tol = match interpolation {
                    Interpolation::Bilinear => 0.05,
                    Interpolation::Bicubic => 0.02,
                };
                assert!(
                    (r.x - 32.0 - dx).abs() < tol && (r.y - 32.0 - dy).abs() < tol,
                    "{interpolation:?} ({dx}, {dy}) -> {r:?}"
                );
                assert!(r.converged);
            }
        }
    }

    #[test]
    fn lk_refuses_flat_and_outside_templates() {
        let (w, h) = (32usize, 32usize);
        let flat = vec![100u8; w * h];
        let mut lk = TemplateLk::new(9).unwrap();
        assert!(matches!(
            lk.set_template(&flat, w, h, 16, 16),
            Err(SubpixelError::FlatTemplate { .. })
        ));
        // A vertical edge only: flat along y.
        let edge: Vec<u8> = (0..w * h)
            .map(|i| if i % w < 16 { 50 } else { 200 })
            .collect();
        assert!(matches!(
            lk.set_template(&edge, w, h, 16, 16),
            Err(SubpixelError::FlatTemplate { .. })
        ));
        let t = texture(w, h, 0.0, 0.0);
        assert!(matches!(
            lk.set_template(&t, w, h, 4, 16),
            Err(SubpixelError::TemplateOutside { x: 4, .. })
        ));
        assert!(lk
            .refine(&t, w, h, (16.0, 16.0), &LkConfig::default())
            .is_none());
        assert!(TemplateLk::new(8).is_err());
    }

    #[test]
    fn interpolators_reproduce_pixels_and_ramps() {
        let (w, h) = (8usize, 8usize);
        let ramp: Vec<u8> = (0..w * h)
            .map(|i| (10 * (i % w) + 3 * (i / w)) as u8)
            .collect();
        for (x, y) in [(2.0, 3.0), (2.25, 3.5), (4.75, 1.125)] {
            let want = (10.0 * x + 3.0 * y) as f32;
            assert!((bilinear(&ramp, w, x, y) - want).abs() < 1e-4);
            // Catmull-Rom reproduces linear functions exactly too.
            assert!((bicubic(&ramp, w, x, y) - want).abs() < 1e-3);
        }
    }
}
