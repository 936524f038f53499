//! Issue 8's sub-pixel study on real texture (the photograph in tests/fixtures/ and a generated
//! printed page): bias and spread of the thesis' inverse-SSE refinement against the parabola fit,
//! a per-template inverse-compositional Lucas-Kanade step and the engine's direct registration, on
//! known sub-pixel shifts with 8-bit noise. Run with `--nocapture` to see the tables (markdown, for the closing note).
//!
//! The thresholds come from measured runs (see the report) with a safety factor; what is asserted
//! is the ordering the issue asks for, not the exact numbers.

mod common;

#[path = "support/subpixel_study.rs"]
mod subpixel_study;

use brushcam::sim::Surface;
use subpixel_study::{study, Estimator, StudyConfig, StudyTable};

fn surfaces() -> Vec<(&'static str, Surface)> {
    vec![
        // As printed at 300 dpi (the engine tests' placement).
        (
            "photograph (grace_hopper.jpg, scale 1.5)",
            Surface::from_image_file(&common::fixture("grace_hopper.jpg"), 1.5)
                .expect("photograph loads"),
        ),
        (
            "printed page (generated, seed 457, scale 1)",
            Surface::printed_page(common::PRINTED_PAGE_SEED),
        ),
    ]
}

fn run(config: &StudyConfig) -> Vec<(&'static str, StudyTable)> {
    surfaces()
        .into_iter()
        .map(|(name, s)| (name, study(&s, config).expect("study runs")))
        .collect()
}

/// The better estimator (IC-LK with bicubic sampling) against the thesis' inverse SSE: smaller
/// worst-case bias and smaller spread on both surfaces, with margins from the measured figures.
#[test]
fn lk_beats_inverse_sse_on_real_texture() {
    let config = StudyConfig::default();
    let tables = run(&config);
    assert_eq!(tables.len(), 2, "both surfaces studied");
    for (name, t) in &tables {
        println!(
            "\n{}\n",
            t.markdown(&format!(
                "{name}: template {}x{}, noise sigma {} levels, {} patches per fraction",
                config.template_size,
                config.template_size,
                config.noise_sigma,
                config.samples_per_step
            ))
        );
        let thesis = t.summary(Estimator::InverseSse).unwrap();
        let lk = t.summary(Estimator::LkBicubic).unwrap();
        let parabola = t.summary(Estimator::Parabola).unwrap();
        eprintln!("{name}: thesis {thesis:?}\n  lk {lk:?}\n  parabola {parabola:?}");
        // Measured (seed 8), thesis / LK bicubic: max |bias| 0.093 / 0.017 px (photograph) and
        // 0.067 / 0.016 px (generated page), ratios 5.4 and 4.2; RMS bias ratios 5.4 and 4.0;
        // RMS std 0.187 / 0.026 and 0.162 / 0.050 px, ratios 7.2 and 3.2. Asserted with about
        // 1.5x slack.
        assert!(
            lk.max_abs_bias * 3.0 < thesis.max_abs_bias,
            "{name}: LK bias {lk:?} vs thesis {thesis:?}"
        );
        assert!(
            lk.rms_bias * 2.5 < thesis.rms_bias,
            "{name}: LK bias {lk:?} vs thesis {thesis:?}"
        );
        assert!(
            lk.rms_std * 2.0 < thesis.rms_std,
            "{name}: LK spread {lk:?} vs thesis {thesis:?}"
        );
        assert!(
            lk.rmse * 2.0 < thesis.rmse,
            "{name}: LK {lk:?} vs thesis {thesis:?}"
        );
        // The thesis' bias has the shape Eq. 2-3 predicts for a locally quadratic SSE (estimate
        // f^2 / (f^2 + (1-f)^2)): pulled towards the nearer integer, below it for fractions
        // 0.2-0.4, above it for 0.6-0.8 (measured about -0.07 and +0.06 px).
        let mean_bias = |e: Estimator, ks: std::ops::RangeInclusive<usize>| {
            let n = ks.clone().count() as f64;
            ks.map(|k| t.stat(e, k).unwrap().bias).sum::<f64>() / n
        };
        let (low, high) = (
            mean_bias(Estimator::InverseSse, 2..=4),
            mean_bias(Estimator::InverseSse, 6..=8),
        );
        assert!(low < -0.03 && high > 0.03, "{name}: {low} {high}");
        // The parabola sits between: better than the thesis, worse than LK.
        assert!(parabola.rmse < thesis.rmse, "{name}");
        assert!(lk.rmse < parabola.rmse, "{name}");
        // The sample design holds: every estimator measured nearly every patch.
        for e in Estimator::ALL {
            let s = t.summary(e).unwrap();
            let total = config.samples_per_step * t.fractions.len();
            assert!(s.failed * 50 < total, "{name}: {e:?} failed {}", s.failed);
        }
    }
}
