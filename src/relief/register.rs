//! Translation between two frames by phase correlation, with a parabolic subpixel peak: how the
//! all-on frames interleaved in a strobed run are registered (the same light in both, so the
//! normalised cross-power spectrum sees the sheet, not the light).

use rustfft::num_complex::Complex;
use rustfft::FftPlanner;

use super::{check_plane, ReliefError};

/// `b(x, y) ~ a(x - dx, y - dy)`: the content moved by `(dx, dy)` pixels from `a` to `b`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shift {
    pub dx: f64,
    pub dy: f64,
    /// Height of the correlation peak (1 for identical images, near 0 for unrelated ones).
    pub peak: f64,
}

/// The shift from `a` to `b` (both `width` x `height`), found within half the frame. Each image is
/// mean-removed and Hann-windowed first so that the frame's border does not correlate with itself.
pub fn phase_correlate(
    a: &[f32],
    b: &[f32],
    width: usize,
    height: usize,
) -> Result<Shift, ReliefError> {
    check_plane("registration image a", a.len(), width, height)?;
    check_plane("registration image b", b.len(), width, height)?;
    let mut planner = FftPlanner::<f64>::new();
    let fa = spectrum(&mut planner, a, width, height);
    let fb = spectrum(&mut planner, b, width, height);
    let mut cross: Vec<Complex<f64>> = fa
        .iter()
        .zip(&fb)
        .map(|(x, y)| {
            let c = y * x.conj();
            let m = c.norm();
            if m > 1e-12 {
                c / m
            } else {
                Complex::new(0.0, 0.0)
            }
        })
        .collect();
    super::integrate::fft2(&mut planner, &mut cross, width, height, true);
    let n = (width * height) as f64;
    let at = |x: i64, y: i64| {
        let xx = x.rem_euclid(width as i64) as usize;
        let yy = y.rem_euclid(height as i64) as usize;
        cross[yy * width + xx].re / n
    };
    let (mut best, mut bx, mut by) = (f64::MIN, 0i64, 0i64);
    for y in 0..height as i64 {
        for x in 0..width as i64 {
            let v = at(x, y);
            if v > best {
                (best, bx, by) = (v, x, y);
            }
        }
    }
    // Foroosh, Zerubia and Berthod (2002): a subpixel shift makes the phase-correlation peak a
    // sampled Dirichlet kernel, whose main lobe and larger neighbour give the fraction as
    // `n / (n + c)` (a parabola through the three samples is biased by up to 0.2 px here).
    // The noise floor (what both neighbours share) is taken off first: without that a noisy
    // peak at zero shift reads as 0.37 px.
    let sub = |m: f64, c: f64, p: f64| {
        let floor = m.min(p).max(0.0);
        let (m, c, p) = (m - floor, c - floor, p - floor);
        if c <= 0.0 {
            return 0.0;
        }
        if p >= m && p > 0.0 {
            (p / (p + c)).min(0.5)
        } else if m > 0.0 {
            -(m / (m + c)).min(0.5)
        } else {
            0.0
        }
    };
    let ox = sub(at(bx - 1, by), best, at(bx + 1, by));
    let oy = sub(at(bx, by - 1), best, at(bx, by + 1));
    let wrap = |v: i64, n: usize| if v > n as i64 / 2 { v - n as i64 } else { v };
    Ok(Shift {
        dx: wrap(bx, width) as f64 + ox,
        dy: wrap(by, height) as f64 + oy,
        peak: best,
    })
}

fn spectrum(
    planner: &mut FftPlanner<f64>,
    img: &[f32],
    width: usize,
    height: usize,
) -> Vec<Complex<f64>> {
    let mean = img.iter().map(|&v| v as f64).sum::<f64>() / img.len() as f64;
    let hann = |k: usize, n: usize| 0.5 - 0.5 * (std::f64::consts::TAU * k as f64 / n as f64).cos();
    let mut out: Vec<Complex<f64>> = img
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            let (x, y) = (i % width, i / width);
            Complex::new((v as f64 - mean) * hann(x, width) * hann(y, height), 0.0)
        })
        .collect();
    super::integrate::fft2(planner, &mut out, width, height, false);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A broadband random texture (seeded noise, box-blurred twice over 3 px) sampled bilinearly
    /// at a subpixel offset. A sparse spectrum (a few sinusoids) would not do: phase correlation
    /// whitens the spectrum, and empty bins then carry only window leakage.
    fn texture(w: usize, h: usize, ox: f64, oy: f64) -> Vec<f32> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (gw, gh) = (w + 40, h + 40);
        let mut g: Vec<f64> = (0..gw * gh).map(|_| rng.gen_range(0.0..1.0)).collect();
        for _ in 0..2 {
            let src = g.clone();
            for y in 1..gh - 1 {
                for x in 1..gw - 1 {
                    let mut s = 0.0;
                    for dy in 0..3 {
                        for dx in 0..3 {
                            s += src[(y + dy - 1) * gw + x + dx - 1];
                        }
                    }
                    g[y * gw + x] = s / 9.0;
                }
            }
        }
        (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64 - ox + 20.0, (i / w) as f64 - oy + 20.0);
                let (x0, y0) = (x.floor(), y.floor());
                let (fx, fy) = (x - x0, y - y0);
                let at = |xx: f64, yy: f64| g[yy as usize * gw + xx as usize];
                ((1.0 - fx) * (1.0 - fy) * at(x0, y0)
                    + fx * (1.0 - fy) * at(x0 + 1.0, y0)
                    + (1.0 - fx) * fy * at(x0, y0 + 1.0)
                    + fx * fy * at(x0 + 1.0, y0 + 1.0)) as f32
            })
            .collect()
    }

    #[test]
    fn finds_an_integer_and_a_subpixel_shift() {
        let (w, h) = (128usize, 96usize);
        let a = texture(w, h, 0.0, 0.0);
        let b = texture(w, h, 7.0, -4.0);
        let s = phase_correlate(&a, &b, w, h).unwrap();
        assert!(
            (s.dx - 7.0).abs() < 0.05 && (s.dy + 4.0).abs() < 0.05,
            "{s:?}"
        );
        let c = texture(w, h, 3.4, 1.7);
        let s = phase_correlate(&a, &c, w, h).unwrap();
        // Measured: (3.30, 1.81), 0.1 px off; part of it is the bilinear resampling of the test
        // texture, whose phase response is not a pure shift.
        assert!(
            (s.dx - 3.4).abs() < 0.15 && (s.dy - 1.7).abs() < 0.15,
            "{s:?}"
        );
    }
}
