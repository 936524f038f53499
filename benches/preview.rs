//! The console preview's cost: a 4000x3000 mosaic into a 200x60-cell half-block frame (200x120
//! sub-pixels), budget well under 5 ms (the console redraws at ~30 Hz on a shared machine).
//!
//! Run with `cargo bench --bench preview -- --quick`; the median is in
//! `target/criterion/<bench>/new/estimates.json`.
//!
//! - `halfblock 4000x3000 -> 200x60`: the widget alone on a mosaic-sized RGB + coverage buffer
//!   (sampling, hole marking, footprint outline, cell writes);
//! - `canvas 4000x3000 -> 200x60`: what the preview costs end to end from the engine's tiled
//!   canvas: `Canvas::overview_region` at the panel's sub-pixel size, then the widget.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;

use brushcam::console::color::ColorMode;
use brushcam::console::halfblock::{HalfBlock, ImageRef, Viewport};
use brushcam::geometry::Pose;
use brushcam::mosaic::config::BlendMode;
use brushcam::mosaic::Canvas;

const MW: u32 = 4000;
const MH: u32 = 3000;
const COLS: u16 = 200;
const ROWS: u16 = 60;

fn mosaic() -> (Vec<u8>, Vec<u8>) {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let rgb: Vec<u8> = (0..MW * MH * 3).map(|_| rng.gen()).collect();
    // Coverage with holes: a band and a few gaps uncovered.
    let covered: Vec<u8> = (0..MW * MH)
        .map(|i| {
            let (x, y) = (i % MW, i / MW);
            let gap = (1500..1700).contains(&x) && (1000..1400).contains(&y);
            if gap || y > 2900 {
                0
            } else {
                255
            }
        })
        .collect();
    (rgb, covered)
}

fn bench(c: &mut Criterion) {
    let (rgb, covered) = mosaic();
    let area = Rect::new(0, 0, COLS, ROWS);
    let mut buf = Buffer::empty(area);
    let mut hb = HalfBlock::new();
    let footprint = [
        (1000.0, 800.0),
        (2024.0, 800.0),
        (2024.0, 1568.0),
        (1000.0, 1568.0),
    ];
    c.bench_function("halfblock 4000x3000 -> 200x60", |b| {
        b.iter(|| {
            let img = ImageRef::new(MW, MH, &rgb, Some(&covered)).unwrap();
            let vp = Viewport::fit(MW, MH, COLS, ROWS);
            hb.render(
                &img,
                &vp,
                Some((&footprint, [0, 255, 0])),
                area,
                &mut buf,
                ColorMode::TrueColor,
            );
            black_box(&buf);
        })
    });
    c.bench_function("halfblock 4000x3000 -> 200x60 (256 colours)", |b| {
        b.iter(|| {
            let img = ImageRef::new(MW, MH, &rgb, Some(&covered)).unwrap();
            let vp = Viewport::fit(MW, MH, COLS, ROWS);
            hb.render(
                &img,
                &vp,
                Some((&footprint, [0, 255, 0])),
                area,
                &mut buf,
                ColorMode::Indexed256,
            );
            black_box(&buf);
        })
    });

    // A canvas of about 4000x3000 from 1024x768 frames on a grid.
    let mut canvas = Canvas::new(256);
    let frame: Vec<u8> = {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        (0..1024 * 768 * 3).map(|_| rng.gen()).collect()
    };
    for gy in 0..4 {
        for gx in 0..4 {
            let pose = Pose::new(gx as f64 * 990.0, gy as f64 * 740.0, 0.0);
            canvas.paste(&frame, 1024, 768, pose, BlendMode::Overwrite, 0);
        }
    }
    let b = canvas.bounds().unwrap();
    assert!(b.width() >= 3990 && b.height() >= 2900, "{b:?}");
    c.bench_function("canvas 4000x3000 -> 200x60", |bch| {
        bch.iter(|| {
            let ov = canvas.overview(COLS as u32, 2 * ROWS as u32).unwrap();
            let img = ImageRef::new(ov.width, ov.height, &ov.rgb, Some(&ov.covered)).unwrap();
            let vp = Viewport::fit(ov.width, ov.height, COLS, ROWS);
            hb.render(&img, &vp, None, area, &mut buf, ColorMode::TrueColor);
            black_box(&buf);
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
