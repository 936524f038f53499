//! A calibrated simulated scan gives weaker seams than an uncalibrated one (issue 6): the engine
//! runs over the same short scan with and without the flat field computed from white snapshots,
//! and at every paste the new frame's border is compared with what the mosaic held at the same
//! place just before: the mean brightness jump across the frame border.

use std::sync::Arc;

use brushcam::calibration::{flat_field_from_white_frames, FlatFieldOptions};
use brushcam::geometry::{frame_centre, Pose};
use brushcam::imaging::{DemosaicMethod, FlatField, Frame, FramePipeline};
use brushcam::mosaic::{Engine, EngineConfig};
use brushcam::sim::{
    CameraModel, LightLevels, Renderer, Scan, SensorModel, SensorSettings, Surface,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn settings() -> SensorSettings {
    SensorSettings {
        gain_db: 4.0,
        ..SensorSettings::default()
    }
}

fn lights() -> LightLevels {
    LightLevels::square(0.6)
}

/// Mean over border segments of |mean(new - old)| in gray levels (green channel): at every frame
/// after the first, the mosaic as it was before the paste is sampled where the engine put each
/// pixel of the new frame's border.
fn seam_jumps(frames: &[Frame], truth: &[Pose], flat: Option<FlatField>) -> (f64, usize) {
    let (w, h) = (frames[0].width, frames[0].height);
    let mut engine = Engine::new(EngineConfig::default(), w, h).unwrap();
    let mut pipeline = FramePipeline::new(DemosaicMethod::Bilinear, flat);
    let c = frame_centre(w, h);
    let inset = 3i64;
    let segment = 64usize;
    let mut jumps = Vec::new();
    for (k, frame) in frames.iter().enumerate() {
        let p = pipeline.process(frame).unwrap();
        let before = engine.canvas().clone();
        let report = engine.process(p.gray, p.rgb, 1).unwrap();
        assert!(report.status.is_tracked(), "frame {k} lost: {report:?}");
        // The engine's registration should follow the truth closely (a check of the scan).
        let t = truth[k];
        assert!((report.pose.x - t.x).abs() < 2.0 && (report.pose.y - t.y).abs() < 2.0);
        if k > 0 {
            let pose = report.pose;
            let (s, co) = pose.theta.sin_cos();
            // The border, inset a little, walked edge by edge.
            let mut border: Vec<(i64, i64)> = Vec::new();
            let (wi, hi) = (w as i64, h as i64);
            border.extend((inset..wi - inset).map(|x| (x, inset)));
            border.extend((inset..hi - inset).map(|y| (wi - 1 - inset, y)));
            border.extend((inset..wi - inset).rev().map(|x| (x, hi - 1 - inset)));
            border.extend((inset..hi - inset).rev().map(|y| (inset, y)));
            for chunk in border.chunks(segment) {
                let mut diff = 0.0;
                let mut n = 0usize;
                for &(x, y) in chunk {
                    let (dx, dy) = (x as f64 - c.x, y as f64 - c.y);
                    let wx = co * dx - s * dy + pose.x;
                    let wy = s * dx + co * dy + pose.y;
                    // Mosaic pixel X holds the world point X + 0.5 (the canvas' convention).
                    let Some(old) = before.pixel(wx.floor() as i64, wy.floor() as i64) else {
                        continue;
                    };
                    let new = p.rgb[3 * (y as usize * w as usize + x as usize) + 1];
                    diff += new as f64 - old[1] as f64;
                    n += 1;
                }
                if n == chunk.len() {
                    jumps.push((diff / n as f64).abs());
                }
            }
        }
    }
    let n = jumps.len();
    (jumps.iter().sum::<f64>() / n.max(1) as f64, n)
}

#[test]
fn calibrated_scan_has_weaker_seams_than_uncalibrated() {
    let cam = CameraModel::fo323c();
    // The flat field, as step 7 takes it: white snapshots at scattered places.
    let paper = Arc::new(Surface::white_paper(41));
    let mut white = Renderer::new(paper, cam.clone(), SensorModel::default(), 42);
    let mut rng = ChaCha8Rng::seed_from_u64(43);
    let snapshots: Vec<Frame> = (0..16)
        .map(|_| {
            let pose = Pose::new(
                rng.gen_range(0.0..4096.0),
                rng.gen_range(0.0..4096.0),
                rng.gen_range(-3.1..3.1),
            );
            white.render(pose, None, &settings(), &lights())
        })
        .collect();
    let (flat, stats) =
        flat_field_from_white_frames(&snapshots, &FlatFieldOptions::default()).unwrap();
    assert_eq!(stats.used, 16);

    // A short diagonal sweep over a printed page: the hand speeds up gently (the trackers'
    // prediction follows a change of up to their 8 px search radius per frame) to 60 px a frame,
    // so each frame lands well inside the previous one's uneven light.
    let page = Arc::new(Surface::builtin(44));
    let (cx, cy) = page.world_centre();
    let mut poses = Vec::new();
    let (mut x, mut y, mut v) = (cx - 700.0, cy - 150.0, 0.0f64);
    for k in 0..22 {
        // Whole-pixel poses: old and new frame sample the same surface points, so the page's
        // own print cancels from the jump and only the light's mismatch (and noise) is left.
        let _ = k;
        poses.push(Pose::new(x, y, 0.0));
        v = (v + 6.0).min(60.0);
        x += v;
        y += (v / 3.0).round();
    }
    let scan = Scan::new(
        Renderer::new(page, cam, SensorModel::default(), 45),
        poses,
        settings(),
        lights(),
    )
    .without_motion_blur();
    let (frames, truth) = scan.render_all();

    let (raw, n_raw) = seam_jumps(&frames, &truth, None);
    let (calibrated, n_cal) = seam_jumps(&frames, &truth, Some(flat));
    eprintln!(
        "mean brightness jump across frame borders: uncalibrated {raw:.2} gray levels ({n_raw} segments), calibrated {calibrated:.2} ({n_cal})"
    );
    assert!(n_raw > 100 && n_cal > 100);
    assert!(
        calibrated < 0.25 * raw,
        "calibration should weaken the seams: {calibrated:.2} vs {raw:.2}"
    );
}
