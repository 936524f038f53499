//! Criterion benches of the image pipeline at the camera's frame sizes, each with its budget.
//!
//! Run with `cargo bench --bench imaging -- --quick` (the machine is shared). Budgets are for one
//! core of the project machine; OpenCV 5 demosaics a 1024x768 frame bilinearly in 0.34 ms there.
//!
//! On a loaded machine wall-clock medians include preemption. For CPU time, run a fixed number of
//! iterations of one bench under `perf stat` (task-clock / iterations = CPU time a frame):
//! `IMAGING_FIXED=500 perf stat -e task-clock target/release/deps/imaging-<hash> --bench "MHC demosaic 1"`
//! (`IMAGING_FIXED` makes each selected bench run exactly that many iterations, without criterion).

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use brushcam::imaging::{
    rgb_to_yuv420p, yuv420p_to_rgb, BayerPattern, DemosaicMethod, Demosaicer, FlatField, Frame,
    FramePipeline, LensModel, PixelFormat, UndistortMap,
};

const W: u32 = 1024;
const H: u32 = 768;

fn bytes(n: usize, seed: u64) -> Vec<u8> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| rng.gen()).collect()
}

fn flat_field(w: u32, h: u32) -> FlatField {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let gains: Vec<f32> = (0..w * h).map(|_| rng.gen_range(0.8..2.5)).collect();
    let dark = (0..w * h).map(|_| rng.gen_range(0..8u8)).collect();
    FlatField::from_gains(w, h, 1, &gains, Some(dark)).expect("valid gains")
}

/// Runs `f` a fixed number of times when `IMAGING_FIXED` is set, else hands it to criterion.
fn bench(c: &mut Criterion, name: &str, mut f: impl FnMut()) {
    match std::env::var("IMAGING_FIXED")
        .ok()
        .and_then(|v| v.parse::<u64>().ok())
    {
        Some(n) => {
            let selected = std::env::args()
                .skip(1)
                .filter(|a| !a.starts_with('-'))
                .all(|a| name.contains(&a));
            if selected {
                for _ in 0..n {
                    f();
                }
                eprintln!("{name}: {n} iterations");
            }
        }
        None => {
            c.bench_function(name, |b| b.iter(&mut f));
        }
    }
}

fn bayer_benches(c: &mut Criterion) {
    let n = (W * H) as usize;
    let raw = bytes(n, 1);
    let ff = flat_field(W, H);
    let mut rgb = vec![0u8; 3 * n];
    let mut gray = vec![0u8; n];
    let p = BayerPattern::Rggb;

    let mut d = Demosaicer::new(DemosaicMethod::Bilinear);
    // Budget: comparable to OpenCV's 0.34 ms.
    bench(
        c,
        "bilinear demosaic 1024x768 [budget 0.34 ms, OpenCV]",
        || {
            black_box(d.demosaic(black_box(&raw), W, H, p, &mut rgb)).ok();
        },
    );
    // Budget: 1.0 ms (the engine's whole-frame pipeline share at 300 fr/s).
    bench(
        c,
        "bilinear demosaic + flat field + gray 1024x768 [budget 1.0 ms]",
        || {
            let out = d.demosaic_flat(
                black_box(&raw),
                W,
                H,
                p,
                &ff,
                Some(&mut rgb),
                Some(&mut gray),
            );
            black_box(out).ok();
        },
    );
    // Budget: 1.0 ms (the tracker's fast path, no RGB buffer).
    bench(
        c,
        "bilinear + flat field straight to gray 1024x768 [budget 1.0 ms]",
        || {
            black_box(d.demosaic_flat(black_box(&raw), W, H, p, &ff, None, Some(&mut gray))).ok();
        },
    );
    let mut m = Demosaicer::new(DemosaicMethod::Mhc);
    // Budget: 4 ms.
    bench(c, "MHC demosaic 1024x768 [budget 4 ms]", || {
        black_box(m.demosaic(black_box(&raw), W, H, p, &mut rgb)).ok();
    });
    // Budget: 4 ms.
    bench(
        c,
        "MHC demosaic + flat field + gray 1024x768 [budget 4 ms]",
        || {
            let out = m.demosaic_flat(
                black_box(&raw),
                W,
                H,
                p,
                &ff,
                Some(&mut rgb),
                Some(&mut gray),
            );
            black_box(out).ok();
        },
    );
    // Budget: 0.2 ms (a streaming pass over 4 MB of raw, gains, dark and output: memory-bound).
    let mut corrected = vec![0u8; n];
    bench(c, "flat field apply_raw 1024x768 [budget 0.2 ms]", || {
        black_box(ff.apply_raw(black_box(&raw), &mut corrected)).ok();
    });
    // Budget: 1.0 ms, the fused kernel plus a little bookkeeping.
    let frame = Frame::new(PixelFormat::Bayer8(p), W, H, raw.clone()).expect("frame size");
    let mut pipe = FramePipeline::new(DemosaicMethod::Bilinear, Some(ff.clone()));
    bench(
        c,
        "FramePipeline bilinear Bayer 1024x768 [budget 1.0 ms]",
        || {
            black_box(pipe.process(black_box(&frame)).map(|o| o.gray[0])).ok();
        },
    );
}

fn yuv_benches(c: &mut Criterion) {
    let (w, h) = (320u32, 240u32);
    let rgb_in = bytes(3 * (w * h) as usize, 3);
    let mut yuv = vec![0u8; PixelFormat::Yuv420p.buffer_len(w, h)];
    let mut rgb = vec![0u8; rgb_in.len()];
    rgb_to_yuv420p(&rgb_in, w, h, &mut yuv).expect("sizes match");
    // Budget: 0.2 ms (tiny next to a 33 ms webcam frame period).
    bench(c, "YUV420P -> RGB 320x240 [budget 0.2 ms]", || {
        black_box(yuv420p_to_rgb(black_box(&yuv), w, h, &mut rgb)).ok();
    });
    // Budget: 0.5 ms (the simulator's webcam output).
    bench(c, "RGB -> YUV420P 320x240 [budget 0.5 ms]", || {
        black_box(rgb_to_yuv420p(black_box(&rgb_in), w, h, &mut yuv)).ok();
    });
}

/// Lens correction (issue 8): the remap LUT applied to the gray and RGB outputs, at both camera
/// sizes, with the webcam's barrel lens (k1 = -0.06) scaled to each frame size.
fn undistort_benches(c: &mut Criterion) {
    for (w, h, budget_gray, budget_rgb) in [(W, H, "0.6", "1.5"), (320, 240, "0.06", "0.15")] {
        let k = w as f64 / 320.0;
        let lens = LensModel {
            fx: 300.0 * k,
            fy: 300.0 * k,
            cx: (w as f64 - 1.0) / 2.0,
            cy: (h as f64 - 1.0) / 2.0,
            k1: -0.06,
            k2: 0.0,
            p1: 0.0,
            p2: 0.0,
            k3: 0.0,
        };
        let map = UndistortMap::new(&lens, w, h).expect("lens map");
        let n = (w * h) as usize;
        let gray_in = bytes(n, 4);
        let rgb_in = bytes(3 * n, 5);
        let (mut gray, mut rgb) = (vec![0u8; n], vec![0u8; 3 * n]);
        bench(
            c,
            &format!("undistort gray {w}x{h} [budget {budget_gray} ms]"),
            || {
                black_box(map.remap_gray(black_box(&gray_in), &mut gray)).ok();
            },
        );
        bench(
            c,
            &format!("undistort rgb {w}x{h} [budget {budget_rgb} ms]"),
            || {
                black_box(map.remap_rgb(black_box(&rgb_in), &mut rgb)).ok();
            },
        );
    }
    // The whole webcam path as `brushcam mosaic` runs it: YUV420P -> RGB -> gray -> lens.
    let (w, h) = (320u32, 240u32);
    let mut yuv = vec![0u8; PixelFormat::Yuv420p.buffer_len(w, h)];
    rgb_to_yuv420p(&bytes(3 * (w * h) as usize, 6), w, h, &mut yuv).expect("sizes match");
    let frame = Frame::new(PixelFormat::Yuv420p, w, h, yuv).expect("frame size");
    let lens = LensModel {
        fx: 300.0,
        fy: 300.0,
        cx: 159.5,
        cy: 119.5,
        k1: -0.06,
        k2: 0.0,
        p1: 0.0,
        p2: 0.0,
        k3: 0.0,
    };
    let mut pipe = FramePipeline::new(DemosaicMethod::Bilinear, None)
        .with_undistort(Some(UndistortMap::new(&lens, w, h).expect("lens map")));
    bench(
        c,
        "FramePipeline YUV420P + lens 320x240 [budget 0.4 ms]",
        || {
            black_box(pipe.process(black_box(&frame)).map(|o| o.gray[0])).ok();
        },
    );
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(20)
        .warm_up_time(std::time::Duration::from_millis(500))
        .measurement_time(std::time::Duration::from_secs(2));
    targets = bayer_benches, yuv_benches, undistort_benches
}
criterion_main!(benches);
