//! Heights from gradients by Frankot-Chellappa: the integrable surface nearest (least squares, in
//! the Fourier domain) to the measured gradient field `p = dz/dx`, `q = dz/dy`:
//! `Z(u, v) = (-j u P - j v Q) / (u^2 + v^2)`, `Z(0, 0) = 0` (heights are known up to a constant).
//!
//! The FFT makes the field periodic; a sheet's gradients are not, and the jump at the border would
//! bend the whole surface. The field is therefore mirrored into a 2w x 2h one first (mirroring in
//! x flips the sign of p, in y that of q), which is periodic and integrable, and the first quadrant
//! of the result kept.

use rustfft::num_complex::Complex;
use rustfft::FftPlanner;

use super::{check_plane, ReliefError};

/// Surface gradients `(p, q)` of unit normals: `p = -nx / nz`, `q = -ny / nz`, the slope clamped
/// to `max_slope` (a normal near the horizontal would give an unbounded gradient).
pub fn gradients_from_normals(normals: &[[f32; 3]], max_slope: f32) -> (Vec<f32>, Vec<f32>) {
    let mut p = Vec::with_capacity(normals.len());
    let mut q = Vec::with_capacity(normals.len());
    for n in normals {
        let nz = n[2].max(1e-3);
        p.push((-n[0] / nz).clamp(-max_slope, max_slope));
        q.push((-n[1] / nz).clamp(-max_slope, max_slope));
    }
    (p, q)
}

/// Heights (zero mean) of a `width` x `height` gradient field, in the units of the grid spacing
/// times the gradient (pixels for gradients in px/px).
pub fn frankot_chellappa(
    p: &[f32],
    q: &[f32],
    width: usize,
    height: usize,
) -> Result<Vec<f32>, ReliefError> {
    check_plane("gradient p", p.len(), width, height)?;
    check_plane("gradient q", q.len(), width, height)?;
    let (w2, h2) = (2 * width, 2 * height);
    let mut pp = vec![Complex::new(0.0f64, 0.0); w2 * h2];
    let mut qq = pp.clone();
    for y in 0..h2 {
        let (sy, fy) = if y < height {
            (y, 1.0)
        } else {
            (h2 - 1 - y, -1.0)
        };
        for x in 0..w2 {
            let (sx, fx) = if x < width {
                (x, 1.0)
            } else {
                (w2 - 1 - x, -1.0)
            };
            let i = sy * width + sx;
            pp[y * w2 + x].re = fx * p[i] as f64;
            qq[y * w2 + x].re = fy * q[i] as f64;
        }
    }
    let mut planner = FftPlanner::<f64>::new();
    fft2(&mut planner, &mut pp, w2, h2, false);
    fft2(&mut planner, &mut qq, w2, h2, false);
    let freq = |k: usize, n: usize| {
        let k = if k < n.div_ceil(2) {
            k as f64
        } else {
            k as f64 - n as f64
        };
        std::f64::consts::TAU * k / n as f64
    };
    for y in 0..h2 {
        let v = freq(y, h2);
        for x in 0..w2 {
            let u = freq(x, w2);
            let i = y * w2 + x;
            let d = u * u + v * v;
            pp[i] = if d == 0.0 {
                Complex::new(0.0, 0.0)
            } else {
                // (-j u P - j v Q) / d
                let j = Complex::new(0.0, -1.0);
                (j * u * pp[i] + j * v * qq[i]) / d
            };
        }
    }
    fft2(&mut planner, &mut pp, w2, h2, true);
    let norm = (w2 * h2) as f64;
    let mut z: Vec<f32> = (0..width * height)
        .map(|i| (pp[(i / width) * w2 + i % width].re / norm) as f32)
        .collect();
    let mean = z.iter().map(|&v| v as f64).sum::<f64>() / z.len() as f64;
    for v in &mut z {
        *v -= mean as f32;
    }
    Ok(z)
}

/// In-place 2-D FFT (rows, then columns); unnormalised both ways.
pub(crate) fn fft2(
    planner: &mut FftPlanner<f64>,
    data: &mut [Complex<f64>],
    w: usize,
    h: usize,
    inverse: bool,
) {
    let row = if inverse {
        planner.plan_fft_inverse(w)
    } else {
        planner.plan_fft_forward(w)
    };
    for r in data.chunks_exact_mut(w) {
        row.process(r);
    }
    let col = if inverse {
        planner.plan_fft_inverse(h)
    } else {
        planner.plan_fft_forward(h)
    };
    let mut buf = vec![Complex::new(0.0, 0.0); h];
    for x in 0..w {
        for (y, b) in buf.iter_mut().enumerate() {
            *b = data[y * w + x];
        }
        col.process(&mut buf);
        for (y, b) in buf.iter().enumerate() {
            data[y * w + x] = *b;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rmse_zero_mean(a: &[f32], b: &[f32]) -> f64 {
        let n = a.len() as f64;
        let ma = a.iter().map(|&v| v as f64).sum::<f64>() / n;
        let mb = b.iter().map(|&v| v as f64).sum::<f64>() / n;
        (a.iter()
            .zip(b)
            .map(|(&x, &y)| ((x as f64 - ma) - (y as f64 - mb)).powi(2))
            .sum::<f64>()
            / n)
            .sqrt()
    }

    #[test]
    fn a_tilted_plane_integrates_back_to_itself() {
        let (w, h) = (80usize, 60usize);
        let truth: Vec<f32> = (0..w * h)
            .map(|i| 0.2 * (i % w) as f32 - 0.1 * (i / w) as f32)
            .collect();
        let z = frankot_chellappa(&vec![0.2; w * h], &vec![-0.1; w * h], w, h).unwrap();
        let e = rmse_zero_mean(&z, &truth);
        // Measured: 0.016 px on a plane spanning 22 px (the mirror's fold is a slope kink that
        // the band limit rounds).
        assert!(e < 0.05, "plane rmse {e}");
    }

    #[test]
    fn a_spherical_cap_from_its_analytic_gradients() {
        let (w, h) = (96usize, 96usize);
        let r = 120.0f64;
        let mut truth = vec![0.0f32; w * h];
        let (mut p, mut q) = (vec![0.0f32; w * h], vec![0.0f32; w * h]);
        for y in 0..h {
            for x in 0..w {
                let (dx, dy) = (x as f64 - 47.5, y as f64 - 47.5);
                let z = (r * r - dx * dx - dy * dy).sqrt();
                truth[y * w + x] = z as f32;
                p[y * w + x] = (-dx / z) as f32;
                q[y * w + x] = (-dy / z) as f32;
            }
        }
        let z = frankot_chellappa(&p, &q, w, h).unwrap();
        let e = rmse_zero_mean(&z, &truth);
        let span = truth.iter().cloned().fold(f32::MIN, f32::max)
            - truth.iter().cloned().fold(f32::MAX, f32::min);
        // Measured: 0.03 px on a cap 21 px deep.
        assert!(e < 0.1 && span > 15.0, "cap rmse {e}, span {span}");
    }

    #[test]
    fn gradients_of_normals_and_plane_checks() {
        let n = [[-0.6f32, 0.0, 0.8], [0.0, 0.0, 1.0]];
        let (p, q) = gradients_from_normals(&n, 10.0);
        assert!((p[0] - 0.75).abs() < 1e-6 && q[0] == 0.0 && p[1] == 0.0);
        assert!(frankot_chellappa(&[0.0; 5], &[0.0; 6], 3, 2).is_err());
    }
}
