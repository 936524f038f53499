//! Least-squares rigid fit of point pairs: Umeyama's closed form (thesis Eq. 14-20, scale fixed to
//! 1) through nalgebra's SVD, and the equivalent 2-D closed form used in the hot path.

use nalgebra::{Matrix2, Vector2};

use crate::geometry::Rigid2;

/// Result of a rigid fit with its residual.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidFit {
    /// Motion mapping points `a` to points `b`: `b ≈ R a + t`.
    pub motion: Rigid2,
    /// Root mean squared distance `|b - (R a + t)|` over the pairs.
    pub rms: f64,
}

/// Umeyama's method with the SVD, exactly as Eq. 15-20 with `c = 1`.
/// Returns `None` for fewer than two pairs or degenerate (coincident) points.
pub fn umeyama_svd(a: &[Vector2<f64>], b: &[Vector2<f64>]) -> Option<RigidFit> {
    let n = a.len();
    if n < 2 || b.len() != n {
        return None;
    }
    let (mu_a, mu_b) = means(a, b);
    let mut sigma = Matrix2::zeros();
    let mut var_a = 0.0;
    for (pa, pb) in a.iter().zip(b) {
        let da = pa - mu_a;
        sigma += (pb - mu_b) * da.transpose();
        var_a += da.norm_squared();
    }
    if var_a <= 1e-12 {
        return None;
    }
    sigma /= n as f64;
    let svd = sigma.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    // Eq. 18: flip the last axis when U V^T would be a reflection.
    let d = if u.determinant() * v_t.determinant() < 0.0 {
        -1.0
    } else {
        1.0
    };
    let s = Matrix2::new(1.0, 0.0, 0.0, d);
    let r = u * s * v_t;
    let theta = r[(1, 0)].atan2(r[(0, 0)]);
    let t = mu_b - r * mu_a;
    let motion = Rigid2 { theta, t };
    Some(RigidFit {
        motion,
        rms: rms(&motion, a, b),
    })
}

/// The same least-squares optimum in closed form for 2-D: `theta = atan2(sum a'×b', sum a'·b')` on
/// centred points. No SVD, no allocation: this is what RANSAC calls per frame.
pub fn fit_rigid(a: &[Vector2<f64>], b: &[Vector2<f64>]) -> Option<RigidFit> {
    let n = a.len();
    if n < 2 || b.len() != n {
        return None;
    }
    let (mu_a, mu_b) = means(a, b);
    let (mut dot, mut cross, mut var_a) = (0.0, 0.0, 0.0);
    for (pa, pb) in a.iter().zip(b) {
        let da = pa - mu_a;
        let db = pb - mu_b;
        dot += da.dot(&db);
        cross += da.x * db.y - da.y * db.x;
        var_a += da.norm_squared();
    }
    if var_a <= 1e-12 {
        return None;
    }
    let theta = cross.atan2(dot);
    let (s, c) = theta.sin_cos();
    let t = mu_b - Matrix2::new(c, -s, s, c) * mu_a;
    let motion = Rigid2 { theta, t };
    Some(RigidFit {
        motion,
        rms: rms(&motion, a, b),
    })
}

/// Exact rigid motion from two pairs (RANSAC's minimal sample): the rotation between the two
/// difference vectors, then the translation of their midpoints.
pub fn from_two_pairs(
    a0: Vector2<f64>,
    a1: Vector2<f64>,
    b0: Vector2<f64>,
    b1: Vector2<f64>,
) -> Option<Rigid2> {
    let da = a1 - a0;
    let db = b1 - b0;
    if da.norm_squared() < 1e-9 || db.norm_squared() < 1e-9 {
        return None;
    }
    let theta = (da.x * db.y - da.y * db.x).atan2(da.dot(&db));
    let (s, c) = theta.sin_cos();
    let r = Matrix2::new(c, -s, s, c);
    let t = (b0 + b1) * 0.5 - r * ((a0 + a1) * 0.5);
    Some(Rigid2 { theta, t })
}

fn means(a: &[Vector2<f64>], b: &[Vector2<f64>]) -> (Vector2<f64>, Vector2<f64>) {
    let n = a.len() as f64;
    let sa: Vector2<f64> = a.iter().sum();
    let sb: Vector2<f64> = b.iter().sum();
    (sa / n, sb / n)
}

fn rms(m: &Rigid2, a: &[Vector2<f64>], b: &[Vector2<f64>]) -> f64 {
    let r = m.rotation();
    let sum: f64 = a
        .iter()
        .zip(b)
        .map(|(pa, pb)| (pb - (r * pa + m.t)).norm_squared())
        .sum();
    (sum / a.len() as f64).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn cloud(
        seed: u64,
        n: usize,
        motion: Rigid2,
        noise: f64,
    ) -> (Vec<Vector2<f64>>, Vec<Vector2<f64>>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let a: Vec<_> = (0..n)
            .map(|_| Vector2::new(rng.gen_range(-500.0..500.0), rng.gen_range(-380.0..380.0)))
            .collect();
        let b = a
            .iter()
            .map(|p| {
                motion.apply(*p)
                    + Vector2::new(rng.gen_range(-noise..=noise), rng.gen_range(-noise..=noise))
            })
            .collect();
        (a, b)
    }

    #[test]
    fn exact_motion_recovered() {
        let m = Rigid2::new(0.03, 7.25, -3.5);
        let (a, b) = cloud(1, 30, m, 0.0);
        for fit in [umeyama_svd(&a, &b).unwrap(), fit_rigid(&a, &b).unwrap()] {
            assert!((fit.motion.theta - m.theta).abs() < 1e-12);
            assert!((fit.motion.t - m.t).norm() < 1e-9);
            assert!(fit.rms < 1e-9);
        }
    }

    /// Brute force: the least-squares angle minimises the residual, so a fine scan over theta around
    /// the estimate (with the optimal translation for each) never finds a smaller residual.
    #[test]
    fn closed_form_is_least_squares_optimum() {
        let (a, b) = cloud(2, 40, Rigid2::new(-0.2, 1.0, 2.0), 3.0);
        let fit = fit_rigid(&a, &b).unwrap();
        for k in -200..=200 {
            let theta = fit.motion.theta + k as f64 * 1e-4;
            let (s, c) = theta.sin_cos();
            let r = Matrix2::new(c, -s, s, c);
            let (mu_a, mu_b) = means(&a, &b);
            let m = Rigid2 {
                theta,
                t: mu_b - r * mu_a,
            };
            assert!(rms(&m, &a, &b) >= fit.rms - 1e-12);
        }
    }

    #[test]
    fn two_pairs_exact() {
        let m = Rigid2::new(1.0, -4.0, 9.0);
        let (a0, a1) = (Vector2::new(3.0, 4.0), Vector2::new(-10.0, 2.0));
        let got = from_two_pairs(a0, a1, m.apply(a0), m.apply(a1)).unwrap();
        assert!((got.theta - 1.0).abs() < 1e-12 && (got.t - m.t).norm() < 1e-12);
        assert!(from_two_pairs(a0, a0, a0, a0).is_none());
    }

    #[test]
    fn degenerate_inputs() {
        let p = vec![Vector2::new(1.0, 1.0); 5];
        assert!(fit_rigid(&p, &p).is_none());
        assert!(umeyama_svd(&p[..1], &p[..1]).is_none());
    }

    proptest! {
        /// The SVD form (Umeyama as published) and the 2-D closed form agree on noisy data.
        #[test]
        fn svd_and_closed_form_agree(seed in 0u64..1000, theta in -3.0f64..3.0, tx in -50.0f64..50.0, ty in -50.0f64..50.0) {
            let (a, b) = cloud(seed, 12, Rigid2::new(theta, tx, ty), 2.0);
            let s = umeyama_svd(&a, &b).unwrap();
            let c = fit_rigid(&a, &b).unwrap();
            let dtheta = crate::geometry::wrap_angle(s.motion.theta - c.motion.theta);
            prop_assert!(dtheta.abs() < 1e-9);
            prop_assert!((s.motion.t - c.motion.t).norm() < 1e-6);
            prop_assert!((s.rms - c.rms).abs() < 1e-9);
        }
    }
}
