//! RANSAC over tracker pairs with the 2-point minimal sample (thesis section 4.4, steps 1-5), then
//! the least-squares rigid fit on the consensus set.

use nalgebra::Vector2;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::config::RansacConfig;
use super::rigid::{fit_rigid, from_two_pairs};
use crate::geometry::Rigid2;

/// Outcome of one RANSAC run.
#[derive(Debug, Clone, PartialEq)]
pub struct RansacResult {
    /// The motion fitted on the consensus set (`b ≈ R a + t`).
    pub motion: Rigid2,
    /// Number of inlier pairs.
    pub inliers: usize,
    /// RMS residual of the inliers, pixels.
    pub rms: f64,
    /// Samples drawn.
    pub attempts: u32,
    /// Whether step 3 (immediate acceptance) ended the search.
    pub accepted_early: bool,
}

/// Reusable RANSAC state: scratch buffers live here so that a frame costs no allocation.
#[derive(Debug, Clone)]
pub struct Ransac {
    config: RansacConfig,
    best_mask: Vec<bool>,
    mask: Vec<bool>,
    in_a: Vec<Vector2<f64>>,
    in_b: Vec<Vector2<f64>>,
}

impl Ransac {
    pub fn new(config: RansacConfig) -> Self {
        Ransac {
            config,
            best_mask: Vec::new(),
            mask: Vec::new(),
            in_a: Vec::new(),
            in_b: Vec::new(),
        }
    }

    /// Inlier flags of the last successful [`Ransac::estimate`], one per pair.
    pub fn inlier_mask(&self) -> &[bool] {
        &self.best_mask
    }

    /// Estimates the motion from pairs `(a[i], b[i])`; `None` when fewer than `min_inliers` agree.
    pub fn estimate(
        &mut self,
        a: &[Vector2<f64>],
        b: &[Vector2<f64>],
        rng: &mut ChaCha8Rng,
    ) -> Option<RansacResult> {
        let n = a.len().min(b.len());
        let min_inliers = self.config.min_inliers as usize;
        self.best_mask.clear();
        self.best_mask.resize(n, false);
        if n < min_inliers.max(2) {
            return None;
        }
        let thr2 = self.config.inlier_threshold * self.config.inlier_threshold;
        let mut best_count = 0usize;
        let mut attempts = 0;
        let mut accepted_early = false;
        while attempts < self.config.max_attempts {
            attempts += 1;
            // Step 1: a random minimal sample.
            let i = rng.gen_range(0..n);
            let mut j = rng.gen_range(0..n - 1);
            if j >= i {
                j += 1;
            }
            let Some(candidate) = from_two_pairs(a[i], a[j], b[i], b[j]) else {
                continue;
            };
            // Step 2: the consensus set.
            let r = candidate.rotation();
            self.mask.clear();
            let mut count = 0;
            for k in 0..n {
                let inlier = (b[k] - (r * a[k] + candidate.t)).norm_squared() < thr2;
                count += inlier as usize;
                self.mask.push(inlier);
            }
            if count > best_count {
                best_count = count;
                std::mem::swap(&mut self.best_mask, &mut self.mask);
            }
            // Step 3: large enough, stop.
            if best_count >= self.config.accept_inliers as usize {
                accepted_early = true;
                break;
            }
            // Step 4 is the loop; step 5 falls through with the best set.
        }
        if best_count < min_inliers {
            return None;
        }
        self.collect(a, b);
        let first = fit_rigid(&self.in_a, &self.in_b)?;
        // The least-squares fit moves the model off the 2-point candidate, so re-select the
        // consensus set once with the refined motion and fit again: the reported set and motion
        // then agree with each other.
        let r = first.motion.rotation();
        let mut count = 0;
        for k in 0..n {
            let inlier = (b[k] - (r * a[k] + first.motion.t)).norm_squared() < thr2;
            self.best_mask[k] = inlier;
            count += inlier as usize;
        }
        if count < min_inliers {
            return None;
        }
        self.collect(a, b);
        let fit = fit_rigid(&self.in_a, &self.in_b)?;
        Some(RansacResult {
            motion: fit.motion,
            inliers: count,
            rms: fit.rms,
            attempts,
            accepted_early,
        })
    }

    fn collect(&mut self, a: &[Vector2<f64>], b: &[Vector2<f64>]) {
        self.in_a.clear();
        self.in_b.clear();
        for (k, &inlier) in self.best_mask.iter().enumerate() {
            if inlier {
                self.in_a.push(a[k]);
                self.in_b.push(b[k]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn pairs(
        seed: u64,
        n: usize,
        outlier_fraction: f64,
        m: Rigid2,
    ) -> (Vec<Vector2<f64>>, Vec<Vector2<f64>>, Vec<bool>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut a = Vec::new();
        let mut b = Vec::new();
        let mut truth = Vec::new();
        for _ in 0..n {
            let p = Vector2::new(rng.gen_range(-500.0..500.0), rng.gen_range(-380.0..380.0));
            let outlier = rng.gen_bool(outlier_fraction);
            let q = if outlier {
                // Gross tracking errors: anywhere within the search window, well off the motion.
                let off = Vector2::new(rng.gen_range(3.0..16.0), rng.gen_range(3.0..16.0));
                m.apply(p)
                    + off.component_mul(&Vector2::new(
                        if rng.gen() { 1.0 } else { -1.0 },
                        if rng.gen() { 1.0 } else { -1.0 },
                    ))
            } else {
                m.apply(p) + Vector2::new(rng.gen_range(-0.2..0.2), rng.gen_range(-0.2..0.2))
            };
            a.push(p);
            b.push(q);
            truth.push(!outlier);
        }
        (a, b, truth)
    }

    #[test]
    fn survives_half_outliers() {
        let m = Rigid2::new(0.02, 6.0, -9.0);
        for seed in 0..20 {
            let (a, b, truth) = pairs(seed, 100, 0.5, m);
            let mut ransac = Ransac::new(RansacConfig::default());
            let mut rng = ChaCha8Rng::seed_from_u64(seed + 100);
            let res = ransac.estimate(&a, &b, &mut rng).expect("motion found");
            assert!(
                (res.motion.theta - m.theta).abs() < 1e-3,
                "seed {seed}: {res:?}"
            );
            assert!((res.motion.t - m.t).norm() < 0.2, "seed {seed}: {res:?}");
            // Every reported inlier is a true inlier.
            for (k, &inl) in ransac.inlier_mask().iter().enumerate() {
                assert!(!inl || truth[k], "seed {seed}: outlier {k} accepted");
            }
            let n_true = truth.iter().filter(|t| **t).count();
            assert!(
                res.inliers as f64 >= 0.95 * n_true as f64,
                "seed {seed}: {} of {n_true}",
                res.inliers
            );
        }
    }

    #[test]
    fn too_few_inliers_is_lost() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let a: Vec<_> = (0..30)
            .map(|_| Vector2::new(rng.gen_range(-100.0..100.0), rng.gen_range(-100.0..100.0)))
            .collect();
        // Pure noise: no two pairs agree on one motion within 1 px beyond chance.
        let b: Vec<_> = (0..30)
            .map(|_| Vector2::new(rng.gen_range(-100.0..100.0), rng.gen_range(-100.0..100.0)))
            .collect();
        let mut ransac = Ransac::new(RansacConfig {
            min_inliers: 6,
            ..RansacConfig::default()
        });
        assert!(ransac.estimate(&a, &b, &mut rng).is_none());
        assert!(ransac.estimate(&a[..1], &b[..1], &mut rng).is_none());
    }

    #[test]
    fn immediate_acceptance_stops_early() {
        let m = Rigid2::new(0.0, 1.0, 1.0);
        let (a, b, _) = pairs(3, 100, 0.0, m);
        let mut ransac = Ransac::new(RansacConfig::default());
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let res = ransac.estimate(&a, &b, &mut rng).unwrap();
        assert!(res.accepted_early && res.attempts <= 3, "{res:?}");
    }
}
