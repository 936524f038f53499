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
//! - `graphics compose ...`: the kitty / sixel preview's draw-path work for the same panel with
//!   10x20-pixel cells: sampling at pixel resolution, hole marking, footprint, and the change test
//!   against the last picture sent (what every draw pays);
//! - `kitty encode ...`, `sixel encode ...`: the encoder thread's work per changed picture, at the
//!   full 2000x1200 panel and at a 100x30-cell panel (1000x600), to compare with the half-block
//!   widget above.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;

use brushcam::console::color::ColorMode;
use brushcam::console::graphics::{encode, EncodeJob, GraphicsMode, GraphicsPreview};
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

    graphics(c, &rgb, &covered, &footprint);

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

/// The graphics preview: compose on the draw path, encode on the worker.
fn graphics(c: &mut Criterion, rgb: &[u8], covered: &[u8], footprint: &[(f64, f64)]) {
    const CELL: (u16, u16) = (10, 20);
    let area = Rect::new(0, 0, COLS, ROWS);
    let (grid, cells) = GraphicsPreview::grid_for(area, CELL);
    let mut gp = GraphicsPreview::inline();
    let mut buf = Buffer::empty(area);
    // The engine sends an overview at the panel's pixel size; the 4000x3000 case is the worst.
    let (gw, gh) = (grid.0 as u32, grid.1 as u32);
    let small_rgb: Vec<u8> = (0..gw * gh * 3).map(|i| (i % 251) as u8).collect();
    let small_cov: Vec<u8> = (0..gw * gh)
        .map(|i| if (i % gw) / 40 == 17 { 0 } else { 255 })
        .collect();
    let sources = [
        ("4000x3000", MW, MH, rgb, covered),
        ("overview", gw, gh, &small_rgb[..], &small_cov[..]),
    ];
    let compose = |gp: &mut GraphicsPreview, grid: (usize, usize), src: usize| {
        let (_, w, h, rgb, covered) = sources[src];
        let img = ImageRef::new(w, h, rgb, Some(covered)).unwrap();
        let vp = Viewport::fit_grid(w, h, grid.0, grid.1);
        let fp: Vec<(f64, f64)> = footprint
            .iter()
            .map(|p| (p.0 * w as f64 / MW as f64, p.1 * h as f64 / MH as f64))
            .collect();
        let hb = &mut gp.composer;
        hb.checker = (10, 10);
        hb.sample_grid(&img, &vp, grid.0, grid.1);
        hb.mark_holes();
        hb.outline_width(&vp, &fp, [0, 255, 0], 2);
    };
    for (src, (label, w, h, _, _)) in sources.iter().enumerate() {
        // One encode so that the change test below compares against a sent picture.
        compose(&mut gp, grid, src);
        let now = std::time::Instant::now();
        gp.render(GraphicsMode::Kitty, cells, false, area, &mut buf, now);
        let name = format!(
            "graphics compose {label} {w}x{h} -> 200x60 cells ({}x{} px)",
            grid.0, grid.1
        );
        c.bench_function(&name, |b| {
            b.iter(|| {
                compose(&mut gp, grid, src);
                // Unchanged picture: the change test runs, no encode.
                let now = std::time::Instant::now();
                gp.render(GraphicsMode::Kitty, cells, false, area, &mut buf, now);
                black_box(&buf);
            })
        });
    }
    let mut group = c.benchmark_group("graphics encode");
    group.sample_size(10);
    for (label, cols, rows) in [("200x60", COLS, ROWS), ("100x30", COLS / 2, ROWS / 2)] {
        let (grid, cells) = GraphicsPreview::grid_for(Rect::new(0, 0, cols, rows), CELL);
        compose(&mut gp, grid, 0);
        let pixels: Vec<u8> = gp.composer.pixels().iter().flatten().copied().collect();
        for mode in [GraphicsMode::Kitty, GraphicsMode::Sixel] {
            let name = format!(
                "{} encode {label} cells ({}x{} px)",
                mode.name(),
                grid.0,
                grid.1
            );
            group.bench_function(&name, |b| {
                b.iter(|| {
                    let e = encode(EncodeJob {
                        mode,
                        grid,
                        rgb: pixels.clone(),
                        cells,
                        tmux: false,
                        kitty_id: 1,
                    })
                    .unwrap();
                    black_box(e);
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
