//! Criterion benches of the image pipeline at the camera's frame sizes, each with its budget.
//!
//! Run with `cargo bench --bench imaging -- --quick` (the machine is shared).

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use brushcam::imaging::{BayerPattern, DemosaicMethod, Demosaicer};

const W: u32 = 1024;
const H: u32 = 768;

fn raw_frame(w: u32, h: u32) -> Vec<u8> {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    (0..w * h).map(|_| rng.gen()).collect()
}

fn demosaic_benches(c: &mut Criterion) {
    let raw = raw_frame(W, H);
    let mut rgb = vec![0u8; 3 * (W * H) as usize];
    let mut gray = vec![0u8; (W * H) as usize];

    // Budget: OpenCV 5 needs 0.34 ms on one core of this machine; ours should be comparable.
    let mut d = Demosaicer::new(DemosaicMethod::Bilinear);
    c.bench_function("bilinear demosaic 1024x768 (budget ~0.34 ms)", |b| {
        b.iter(|| d.demosaic(black_box(&raw), W, H, BayerPattern::Rggb, &mut rgb))
    });
    c.bench_function("bilinear demosaic + gray 1024x768 (budget 1.0 ms)", |b| {
        b.iter(|| {
            d.demosaic_rgb_gray(
                black_box(&raw),
                W,
                H,
                BayerPattern::Rggb,
                &mut rgb,
                &mut gray,
            )
        })
    });
    c.bench_function("bilinear straight to gray 1024x768 (budget 1.0 ms)", |b| {
        b.iter(|| d.demosaic_gray(black_box(&raw), W, H, BayerPattern::Rggb, &mut gray))
    });
    // Budget: 4 ms.
    let mut m = Demosaicer::new(DemosaicMethod::Mhc);
    c.bench_function("MHC demosaic 1024x768 (budget 4 ms)", |b| {
        b.iter(|| m.demosaic(black_box(&raw), W, H, BayerPattern::Rggb, &mut rgb))
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(20)
        .warm_up_time(std::time::Duration::from_millis(500))
        .measurement_time(std::time::Duration::from_secs(2));
    targets = demosaic_benches
}
criterion_main!(benches);
