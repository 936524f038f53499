//! Soak: a long simulated scan (100 000 frames by default) circling over the same area, with the
//! crash-safe session journalling and checkpointing, whose memory must stay flat once the covered
//! area stops growing. Opt-in, minutes long, not in default CI: `#[ignore]`d, so that a default
//! run reports it as ignored rather than passed.
//!
//! ```text
//! cargo test --release --test fault_soak -- --ignored --nocapture
//! BRUSHCAM_SOAK_FRAMES=200000 cargo test --release --test fault_soak -- --ignored --nocapture
//! ```
//! Frames are cut from a texture at 160x120 (the cheap path: no sensor simulation), so the run
//! measures the engine, canvas, queue and session, not the renderer.

use std::time::{Duration, Instant};

use brushcam::mosaic::{Engine, EngineConfig};
use brushcam::session::{ScanSession, SessionInfo, SessionOptions};
use brushcam::stream::drop_oldest;

fn rss_bytes() -> u64 {
    std::fs::read_to_string("/proc/self/statm")
        .ok()
        .and_then(|s| {
            s.split_whitespace()
                .nth(1)
                .and_then(|v| v.parse::<u64>().ok())
        })
        .map_or(0, |pages| pages * 4096)
}

fn texture(w: usize, h: usize) -> Vec<u8> {
    let mut state = 12345u32;
    let noise: Vec<f32> = (0..w * h)
        .map(|_| {
            state = state.wrapping_mul(1664525).wrapping_add(1013904223);
            (state >> 24) as f32
        })
        .collect();
    (0..w * h)
        .map(|i| {
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            let mut s = 0.0;
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let xx = (x + dx).clamp(0, w as i64 - 1) as usize;
                    let yy = (y + dy).clamp(0, h as i64 - 1) as usize;
                    s += noise[yy * w + xx];
                }
            }
            (s / 9.0) as u8
        })
        .collect()
}

#[test]
#[ignore = "soak, minutes long: cargo test --release --test fault_soak -- --ignored"]
fn memory_stays_flat_over_a_long_scan() {
    let frames: u64 = std::env::var("BRUSHCAM_SOAK_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(100_000);
    let (tw, th) = (1024usize, 1024usize);
    let tex = texture(tw, th);
    let (w, h) = (160u32, 120u32);
    let mut engine = Engine::new(EngineConfig::default(), w, h).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let mut session = ScanSession::create(
        &tmp.path().join("soak"),
        SessionInfo {
            frame_width: w,
            frame_height: h,
            tile_size: engine.config().mosaic.tile_size,
            px_per_mm: None,
            started: "soak".into(),
            source: "fault_soak".into(),
        },
        SessionOptions {
            checkpoint_every: Duration::from_secs(2),
            fsync_every: 300,
        },
    )
    .unwrap();
    // Capture -> engine through the console's drop-oldest queue, one frame in flight.
    let (tx, rx) = drop_oldest::<(u64, Vec<u8>, Vec<u8>)>(4);
    let (mut gray, mut rgb) = (vec![0u8; (w * h) as usize], vec![0u8; (3 * w * h) as usize]);
    let radius = 200.0;
    let per_loop = 320.0;
    let started = Instant::now();
    let mut samples = Vec::new();
    let mut lost = 0u64;
    let mut checkpoints = 0u64;
    for k in 0..frames {
        let a = std::f64::consts::TAU * k as f64 / per_loop;
        let (cx, cy) = (512.0 + radius * a.cos(), 512.0 + radius * a.sin());
        let (x0, y0) = (
            (cx as usize) - w as usize / 2,
            (cy as usize) - h as usize / 2,
        );
        for y in 0..h as usize {
            let row = &tex[(y0 + y) * tw + x0..(y0 + y) * tw + x0 + w as usize];
            gray[y * w as usize..(y + 1) * w as usize].copy_from_slice(row);
        }
        for (px, &g) in rgb.chunks_exact_mut(3).zip(&gray) {
            px.fill(g);
        }
        tx.send((k, gray.clone(), rgb.clone()));
        let (seq, g, c) = rx.try_recv().expect("queued frame");
        let report = engine.process(&g, &c, 1).unwrap();
        if !report.status.is_tracked() {
            lost += 1;
        }
        session.record(seq, &report).unwrap();
        if session
            .maybe_checkpoint(engine.canvas_mut(), Instant::now())
            .unwrap()
            .is_some()
        {
            checkpoints += 1;
        }
        if k % 10_000 == 9_999 {
            let c = engine.canvas();
            let s = (
                k + 1,
                rss_bytes(),
                c.memory_bytes(),
                c.tile_count(),
                c.covered_pixels(),
                rx.len(),
            );
            eprintln!(
                "frame {:>7}: RSS {:.1} MB, canvas {:.1} MB in {} tiles, {} px covered, queue {}, {} lost, {:.0} s",
                s.0,
                s.1 as f64 / 1e6,
                s.2 as f64 / 1e6,
                s.3,
                s.4,
                s.5,
                lost,
                started.elapsed().as_secs_f64()
            );
            samples.push(s);
        }
    }
    let pose = engine.pose();
    eprintln!(
        "{frames} frames in {:.0} s, {checkpoints} checkpoints, final pose {pose:?}, {} queue drops",
        started.elapsed().as_secs_f64(),
        tx.dropped()
    );
    assert!(samples.len() >= 2);
    // After the first sample the scanner only re-visits covered ground: tiles and canvas bytes
    // stay put, and the process does not grow by more than the pose log's few bytes per frame.
    let (first, last) = (samples[0], samples[samples.len() - 1]);
    assert_eq!(first.3, last.3, "tile count grew");
    assert_eq!(first.2, last.2, "canvas memory grew");
    let per_frame = (last.1 as f64 - first.1 as f64) / (last.0 - first.0) as f64;
    assert!(per_frame < 64.0, "RSS grows {per_frame:.1} bytes per frame");
    assert_eq!(tx.dropped(), 0);
}
