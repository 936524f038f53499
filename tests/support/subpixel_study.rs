//! The sub-pixel study of issue 8 (test support, not the engine): bias and spread of the thesis'
//! inverse-SSE refinement (Eq. 2-3), the parabola fit, the per-template Lucas-Kanade step
//! ([`TemplateLk`]) and the engine's direct registration, on known sub-pixel shifts of real
//! texture with 8-bit noise. It renders from the simulator's [`Surface`], which is why it lives
//! under `tests/` and not in the engine.

#![allow(dead_code)]

use brushcam::geometry::Rigid2;
use brushcam::mosaic::direct::{Aligner, DirectConfig, KeyTemplate};
use brushcam::mosaic::pyramid::Pyramid;
use brushcam::mosaic::subpixel::{Interpolation, LkConfig, SubpixelError, TemplateLk};
use brushcam::mosaic::tracker::{Subpixel, TrackerSet};
use brushcam::sim::Surface;
use nalgebra::Vector2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Errors of the study.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StudyError {
    /// The study's settings cannot work (patch too small for the template and search, no samples).
    #[error("study settings: {0}")]
    Settings(String),
    /// The study found too few textured patches on the surface.
    #[error("only {found} of {wanted} patches have texture above {min_texture} (min eigenvalue, gray levels^2/px^2) after {attempts} attempts")]
    TooLittleTexture {
        found: usize,
        wanted: usize,
        min_texture: f64,
        attempts: usize,
    },
    #[error("template size {size} must be odd and at least 3")]
    BadTemplateSize { size: usize },
    #[error(transparent)]
    Subpixel(#[from] SubpixelError),
}

/// The estimators the study compares.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Estimator {
    /// The thesis' tracker: integer SSE minimum refined by inverse-SSE weighting (Eq. 2-3).
    InverseSse,
    /// The same SSE search with a parabola through the minimum and its neighbours, per axis.
    Parabola,
    /// [`TemplateLk`] from the integer SSE minimum, bilinear sampling.
    LkBilinear,
    /// [`TemplateLk`] from the integer SSE minimum, bicubic sampling.
    LkBicubic,
    /// The engine's direct registration ([`Aligner`]) of the whole patch, one pyramid level.
    DirectPatch,
}

impl Estimator {
    pub const ALL: [Estimator; 5] = [
        Estimator::InverseSse,
        Estimator::Parabola,
        Estimator::LkBilinear,
        Estimator::LkBicubic,
        Estimator::DirectPatch,
    ];

    pub fn label(self) -> &'static str {
        match self {
            Estimator::InverseSse => "inverse SSE (thesis)",
            Estimator::Parabola => "parabola",
            Estimator::LkBilinear => "IC-LK bilinear",
            Estimator::LkBicubic => "IC-LK bicubic",
            Estimator::DirectPatch => "direct (engine) patch",
        }
    }
}

/// Settings of the study.
#[derive(Debug, Clone, PartialEq)]
pub struct StudyConfig {
    /// Template side (the engine's tracker uses 15).
    pub template_size: usize,
    /// SSE search radius around the true integer position.
    pub search_radius: usize,
    /// Side of each rendered patch, pixels.
    pub patch: usize,
    /// Patches per fractional step (each is measured along x or y, alternately).
    pub samples_per_step: usize,
    /// Fractional shifts `0, 1/steps, ..., 1` (steps + 1 values).
    pub steps: usize,
    /// Gaussian noise added before quantising, gray levels.
    pub noise_sigma: f64,
    /// Smaller eigenvalue of the template's mean gradient matrix a patch needs (gray levels^2 per
    /// pixel^2): trackers sit on corners, so blank paper is not measured.
    pub min_texture: f64,
    pub seed: u64,
}

impl Default for StudyConfig {
    fn default() -> Self {
        StudyConfig {
            template_size: 15,
            search_radius: 3,
            patch: 48,
            samples_per_step: 200,
            steps: 10,
            noise_sigma: 1.5,
            min_texture: 20.0,
            seed: 8,
        }
    }
}

/// Bias and spread of one estimator at one fractional shift.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Stat {
    /// Mean error (estimate - truth), pixels.
    pub bias: f64,
    /// Standard deviation of the error, pixels.
    pub std: f64,
    /// Samples measured.
    pub n: usize,
    /// Samples where the estimator gave no answer.
    pub failed: usize,
}

/// The study's result: per estimator, per fractional shift.
#[derive(Debug, Clone, PartialEq)]
pub struct StudyTable {
    pub fractions: Vec<f64>,
    pub estimators: Vec<Estimator>,
    /// `stats[e][k]`: estimator `e` at fraction `fractions[k]`.
    pub stats: Vec<Vec<Stat>>,
}

/// A summary line of the markdown table: its name and how a [`Summary`] prints in it.
type SummaryRow = (&'static str, fn(&Summary) -> String);

/// Summary of one estimator over all fractions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    /// Largest |bias| over the fractions.
    pub max_abs_bias: f64,
    /// RMS of the biases over the fractions.
    pub rms_bias: f64,
    /// RMS of the per-fraction standard deviations.
    pub rms_std: f64,
    /// Total RMS error over every sample (bias and spread together).
    pub rmse: f64,
    pub failed: usize,
}

impl StudyTable {
    pub fn stat(&self, e: Estimator, k: usize) -> Option<Stat> {
        let i = self.estimators.iter().position(|&x| x == e)?;
        self.stats.get(i)?.get(k).copied()
    }

    pub fn summary(&self, e: Estimator) -> Option<Summary> {
        let i = self.estimators.iter().position(|&x| x == e)?;
        let s = &self.stats[i];
        let k = s.len().max(1) as f64;
        let (mut sse, mut n) = (0f64, 0usize);
        for st in s {
            // Per-fraction mean square error = bias^2 + variance (population form).
            let nn = st.n as f64;
            let var_pop = if st.n > 1 {
                st.std * st.std * (nn - 1.0) / nn
            } else {
                0.0
            };
            sse += nn * (st.bias * st.bias + var_pop);
            n += st.n;
        }
        Some(Summary {
            max_abs_bias: s.iter().map(|st| st.bias.abs()).fold(0.0, f64::max),
            rms_bias: (s.iter().map(|st| st.bias * st.bias).sum::<f64>() / k).sqrt(),
            rms_std: (s.iter().map(|st| st.std * st.std).sum::<f64>() / k).sqrt(),
            rmse: (sse / n.max(1) as f64).sqrt(),
            failed: s.iter().map(|st| st.failed).sum(),
        })
    }

    /// The table as markdown: one row per fraction, `bias / std` per estimator, then summaries.
    pub fn markdown(&self, title: &str) -> String {
        let mut out = format!("**{title}** (bias / std in px; error = estimate - truth)\n\n");
        out.push_str("| true fraction |");
        for e in &self.estimators {
            out.push_str(&format!(" {} |", e.label()));
        }
        out.push_str("\n|---|");
        for _ in &self.estimators {
            out.push_str("---|");
        }
        out.push('\n');
        for (k, f) in self.fractions.iter().enumerate() {
            out.push_str(&format!("| {f:.1} |"));
            for s in &self.stats {
                let st = s[k];
                out.push_str(&format!(" {:+.4} / {:.4} |", st.bias, st.std));
            }
            out.push('\n');
        }
        let rows: [SummaryRow; 5] = [
            ("max abs bias", |s| format!("{:.4}", s.max_abs_bias)),
            ("RMS bias", |s| format!("{:.4}", s.rms_bias)),
            ("RMS std", |s| format!("{:.4}", s.rms_std)),
            ("total RMSE", |s| format!("{:.4}", s.rmse)),
            ("failed", |s| format!("{}", s.failed)),
        ];
        for (name, f) in rows {
            out.push_str(&format!("| {name} |"));
            for &e in &self.estimators {
                let s = self.summary(e).map(|s| f(&s)).unwrap_or_default();
                out.push_str(&format!(" {s} |"));
            }
            out.push('\n');
        }
        out
    }
}

/// Gray level of the surface at world point `(wx, wy)` before noise: luma of the bicubic
/// reflectance, gamma-encoded into 10..245 (no clipping, as a well-exposed camera).
fn surface_gray(surface: &Surface, wx: f64, wy: f64) -> f64 {
    let (r, g, b) = (
        surface.sample(0, wx, wy) as f64,
        surface.sample(1, wx, wy) as f64,
        surface.sample(2, wx, wy) as f64,
    );
    let l = (0.2126 * r + 0.7152 * g + 0.0722 * b).clamp(0.0, 1.0);
    10.0 + 235.0 * l.powf(1.0 / 2.2)
}

/// Renders a `p` x `p` patch whose pixel `(i, j)` sees world point `(bx + i - dx, by + j - dy)`,
/// so content at pixel `x` of the unshifted patch appears at `x + d`.
fn render_patch(
    surface: &Surface,
    base: (f64, f64),
    shift: (f64, f64),
    p: usize,
    noise: Option<(&mut ChaCha8Rng, &Normal<f64>)>,
    out: &mut Vec<f64>,
) {
    out.clear();
    for j in 0..p {
        for i in 0..p {
            out.push(surface_gray(
                surface,
                base.0 + i as f64 - shift.0,
                base.1 + j as f64 - shift.1,
            ));
        }
    }
    if let Some((rng, normal)) = noise {
        for v in out.iter_mut() {
            *v += normal.sample(rng);
        }
    }
}

fn quantise(values: &[f64], out: &mut Vec<u8>) {
    out.clear();
    out.extend(values.iter().map(|v| v.round().clamp(0.0, 255.0) as u8));
}

/// Smaller eigenvalue of the mean gradient matrix over the centred `n` x `n` template.
fn texture_strength(values: &[f64], p: usize, n: usize) -> f64 {
    let (c, h) = (p / 2, n / 2);
    let (mut sxx, mut sxy, mut syy) = (0f64, 0f64, 0f64);
    for y in c - h..=c + h {
        for x in c - h..=c + h {
            let i = y * p + x;
            let gx = 0.5 * (values[i + 1] - values[i - 1]);
            let gy = 0.5 * (values[i + p] - values[i - p]);
            sxx += gx * gx;
            sxy += gx * gy;
            syy += gy * gy;
        }
    }
    let m = (n * n) as f64;
    let (a, b, d) = (sxx / m, sxy / m, syy / m);
    let tr = a + d;
    let disc = ((a - d) * (a - d) / 4.0 + b * b).sqrt();
    tr / 2.0 - disc
}

/// Measures every [`Estimator`] on patches of `surface` shifted by known sub-pixel amounts: for
/// each fraction `f` and sample, a textured patch at a random world position (random fractional
/// part too, so the renderer's own interpolation averages out) is rendered unshifted and shifted
/// by `k + f` along one axis (`k` a random integer in -1..=1) and by a random amount along the
/// other, each with independent seeded Gaussian noise, quantised to 8 bits. The template is cut at
/// the patch centre of the unshifted patch and searched in the shifted one.
pub fn study(surface: &Surface, config: &StudyConfig) -> Result<StudyTable, StudyError> {
    let n = config.template_size;
    let p = config.patch;
    let r = config.search_radius;
    if n < 3 || n & 1 == 0 {
        return Err(StudyError::BadTemplateSize { size: n });
    }
    // The SSE window (radius r + up to 2 px of shift) and the LK margins must stay inside.
    if p < n + 2 * (r + 2) + 6 {
        return Err(StudyError::Settings(format!(
            "patch {p} px is too small for template {n} and search radius {r} (needs {})",
            n + 2 * (r + 2) + 6
        )));
    }
    if config.samples_per_step < 2 || config.steps == 0 {
        return Err(StudyError::Settings(
            "needs at least 2 samples per step and 1 step".into(),
        ));
    }
    let normal = Normal::new(0.0, config.noise_sigma.max(0.0))
        .map_err(|e| StudyError::Settings(format!("noise sigma {}: {e}", config.noise_sigma)))?;
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let (ww, wh) = surface.world_size();
    let margin = p as f64 + 8.0;
    if ww < 2.0 * margin || wh < 2.0 * margin {
        return Err(StudyError::Settings(format!(
            "surface of {ww:.0}x{wh:.0} world px is too small for {p} px patches"
        )));
    }
    let fractions: Vec<f64> = (0..=config.steps)
        .map(|k| k as f64 / config.steps as f64)
        .collect();
    let estimators = Estimator::ALL.to_vec();
    let mut errors: Vec<Vec<Vec<f64>>> = vec![vec![Vec::new(); fractions.len()]; estimators.len()];
    let mut failed = vec![vec![0usize; fractions.len()]; estimators.len()];

    let mut lk = TemplateLk::new(n)?;
    let mut trackers: Vec<TrackerSet> =
        [Subpixel::Integer, Subpixel::InverseSse, Subpixel::Parabola]
            .into_iter()
            .map(|m| TrackerSet::new(n, r + 2, f32::MAX, m))
            .collect();
    let direct = DirectConfig {
        levels: 1,
        cell: 2,
        border: 3,
        min_gradient2: 4.0,
        iterations: 30,
        epsilon: 1e-5,
        ..DirectConfig::default()
    };
    let mut aligner = Aligner::default();
    let (mut key_pyr, mut frame_pyr) = (Pyramid::default(), Pyramid::default());
    let (mut clean, mut noisy) = (Vec::new(), Vec::new());
    let (mut ref_u8, mut shifted_u8) = (Vec::new(), Vec::new());
    let mut matches = Vec::new();
    let c = (p / 2) as i64;
    let pc = (p as f64 - 1.0) / 2.0;
    let max_attempts = 200 * config.samples_per_step * fractions.len();
    let mut attempts = 0usize;

    for (k, &frac) in fractions.iter().enumerate() {
        for s in 0..config.samples_per_step {
            // Find a textured spot.
            let base = loop {
                attempts += 1;
                if attempts > max_attempts {
                    return Err(StudyError::TooLittleTexture {
                        found: k * config.samples_per_step + s,
                        wanted: fractions.len() * config.samples_per_step,
                        min_texture: config.min_texture,
                        attempts,
                    });
                }
                let b = (
                    rng.gen_range(margin..ww - margin),
                    rng.gen_range(margin..wh - margin),
                );
                render_patch(surface, b, (0.0, 0.0), p, None, &mut clean);
                if texture_strength(&clean, p, n) >= config.min_texture {
                    break b;
                }
            };
            let along_x = s % 2 == 0;
            let main = rng.gen_range(-1i32..=1) as f64 + frac;
            let other = rng.gen_range(-1.0..1.0);
            let shift = if along_x {
                (main, other)
            } else {
                (other, main)
            };
            render_patch(
                surface,
                base,
                (0.0, 0.0),
                p,
                Some((&mut rng, &normal)),
                &mut noisy,
            );
            quantise(&noisy, &mut ref_u8);
            render_patch(
                surface,
                base,
                shift,
                p,
                Some((&mut rng, &normal)),
                &mut noisy,
            );
            quantise(&noisy, &mut shifted_u8);
            let truth = if along_x {
                c as f64 + shift.0
            } else {
                c as f64 + shift.1
            };
            let pick = |x: f64, y: f64| if along_x { x } else { y };

            // SSE trackers: integer, inverse SSE, parabola.
            let mut integer = None;
            for (t, set) in trackers.iter_mut().enumerate() {
                set.clear();
                set.add(&ref_u8, p, p, c as i32, c as i32);
                set.track(&shifted_u8, p, p, |x, y| (x, y), &mut matches);
                let m = matches.first().map(|m| (m.to.x, m.to.y));
                match t {
                    0 => integer = m,
                    1 => record(
                        &mut errors,
                        &mut failed,
                        0,
                        k,
                        m.map(|m| pick(m.0, m.1) - truth),
                    ),
                    _ => record(
                        &mut errors,
                        &mut failed,
                        1,
                        k,
                        m.map(|m| pick(m.0, m.1) - truth),
                    ),
                }
            }
            // LK from the integer minimum.
            let templ = lk.set_template(&ref_u8, p, p, c, c).is_ok();
            for (e, interpolation) in [(2, Interpolation::Bilinear), (3, Interpolation::Bicubic)] {
                let est = integer.filter(|_| templ).and_then(|start| {
                    let cfg = LkConfig {
                        interpolation,
                        ..LkConfig::default()
                    };
                    lk.refine(&shifted_u8, p, p, start, &cfg)
                        .map(|res| pick(res.x, res.y) - truth)
                });
                record(&mut errors, &mut failed, e, k, est);
            }
            // The engine's direct registration over the whole patch.
            key_pyr.build(&ref_u8, p, p, 1);
            frame_pyr.build(&shifted_u8, p, p, 1);
            let key = KeyTemplate::build(&key_pyr, &direct);
            let start = integer
                .map(|(x, y)| Rigid2::new(0.0, x - c as f64, y - c as f64))
                .unwrap_or_default();
            let est = aligner.align(&key, &frame_pyr, start, &direct).map(|a| {
                // Where the patch centre pixel `c` lands (centred coordinates are about
                // (p-1)/2, half a pixel off `c` for even patches).
                let q = a.motion.apply(Vector2::new(c as f64 - pc, c as f64 - pc));
                pick(q.x + pc, q.y + pc) - truth
            });
            record(&mut errors, &mut failed, 4, k, est);
        }
    }
    let stats = errors
        .iter()
        .zip(&failed)
        .map(|(per_frac, fails)| {
            per_frac
                .iter()
                .zip(fails)
                .map(|(e, &f)| stat(e, f))
                .collect()
        })
        .collect();
    Ok(StudyTable {
        fractions,
        estimators,
        stats,
    })
}

fn record(
    errors: &mut [Vec<Vec<f64>>],
    failed: &mut [Vec<usize>],
    e: usize,
    k: usize,
    value: Option<f64>,
) {
    // A gross miss (wrong integer minimum) is a failure, not a sub-pixel error.
    match value {
        Some(v) if v.abs() < 1.0 => errors[e][k].push(v),
        _ => failed[e][k] += 1,
    }
}

fn stat(errors: &[f64], failed: usize) -> Stat {
    let n = errors.len();
    if n == 0 {
        return Stat {
            failed,
            ..Stat::default()
        };
    }
    let mean = errors.iter().sum::<f64>() / n as f64;
    let var = if n > 1 {
        errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / (n - 1) as f64
    } else {
        0.0
    };
    Stat {
        bias: mean,
        std: var.sqrt(),
        n,
        failed,
    }
}

#[test]
fn stats_are_mean_and_sample_std() {
    let s = stat(&[1.0, 2.0, 3.0, 4.0], 2);
    assert!((s.bias - 2.5).abs() < 1e-12);
    assert!((s.std - (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
    assert_eq!((s.n, s.failed), (4, 2));
}
