//! The flat field from white snapshots against the simulator's truth (issue 6): the recovered map
//! matches the true illumination per Bayer site within 0.2 % RMS after normalisation, a corrected
//! white frame is flat over 16x16 blocks, and the screening rejects print, repeats and moves.

use std::sync::Arc;

use brushcam::calibration::{
    flat_field_from_white_frames, Combine, FlatFieldOptions, Rejection, Smoothing,
};
use brushcam::geometry::Pose;
use brushcam::imaging::{FlatField, Frame, PixelFormat};
use brushcam::sim::{CameraModel, LightLevels, Renderer, SensorModel, SensorSettings, Surface};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn settings() -> SensorSettings {
    // About what the workflow ends at: light near the linear limit, some gain.
    SensorSettings {
        gain_db: 4.0,
        ..SensorSettings::default()
    }
}

fn lights() -> LightLevels {
    LightLevels::square(0.6)
}

/// `n` snapshots of the paper stack at well separated positions.
fn white_snapshots(camera: CameraModel, n: usize, seed: u64) -> (Vec<Frame>, Renderer) {
    let paper = Arc::new(Surface::white_paper(seed));
    let mut r = Renderer::new(paper, camera, SensorModel::default(), seed + 1);
    let mut rng = ChaCha8Rng::seed_from_u64(seed + 2);
    let frames = (0..n)
        .map(|_| {
            let pose = Pose::new(
                rng.gen_range(0.0..4096.0),
                rng.gen_range(0.0..4096.0),
                rng.gen_range(-3.1..3.1),
            );
            r.render(pose, None, &settings(), &lights())
        })
        .collect();
    (frames, r)
}

/// RMS of (recovered / truth - 1) per Bayer site, both normalised to mean 1 on that site.
fn site_rms(ff: &FlatField, truth: &[f32], w: usize, h: usize) -> [f64; 4] {
    let mut out = [0.0; 4];
    for (k, o) in out.iter_mut().enumerate() {
        let (sx, sy) = (k & 1, k >> 1);
        let mut rec = Vec::new();
        let mut tru = Vec::new();
        for y in (sy..h).step_by(2) {
            for x in (sx..w).step_by(2) {
                let i = y * w + x;
                rec.push(1.0 / ff.gain(i).unwrap());
                tru.push(truth[i] as f64);
            }
        }
        let mr = rec.iter().sum::<f64>() / rec.len() as f64;
        let mt = tru.iter().sum::<f64>() / tru.len() as f64;
        let ss: f64 = rec
            .iter()
            .zip(&tru)
            .map(|(r, t)| ((r / mr) / (t / mt) - 1.0).powi(2))
            .sum();
        *o = (ss / rec.len() as f64).sqrt();
    }
    out
}

#[test]
fn recovered_flat_field_matches_the_true_illumination_per_bayer_site() {
    let cam = CameraModel::fo323c();
    let (w, h) = (cam.width as usize, cam.height as usize);
    let PixelFormat::Bayer8(pattern) = cam.format else {
        unreachable!()
    };
    let (frames, mut r) = white_snapshots(cam, 24, 11);
    let truth = r.illumination_field(&lights()).bayer_plane(pattern);

    let (ff, stats) = flat_field_from_white_frames(&frames, &FlatFieldOptions::default()).unwrap();
    assert_eq!(stats.used, 24, "nothing to reject: {:?}", stats.rejected);
    let rms = site_rms(&ff, &truth, w, h);
    eprintln!("smoothed, trimmed mean of 24: RMS per site {rms:?}");
    for (k, v) in rms.iter().enumerate() {
        assert!(*v < 0.002, "site {k}: {:.4} % RMS", 100.0 * v);
    }
    // For scale (issue 6): a plain mean without smoothing is noise-limited, several times worse.
    let plain = FlatFieldOptions {
        combine: Combine::TrimmedMean { fraction: 0.0 },
        smoothing: Smoothing::None,
        ..FlatFieldOptions::default()
    };
    let (ff_plain, _) = flat_field_from_white_frames(&frames, &plain).unwrap();
    let rms_plain = site_rms(&ff_plain, &truth, w, h);
    eprintln!("plain mean of 24: RMS per site {rms_plain:?}");
    for k in 0..4 {
        assert!(rms_plain[k] > 0.003 && rms_plain[k] > 2.0 * rms[k]);
    }
    // The stats describe the light: the square light is far from flat (thesis Fig. 15).
    assert!(stats.nonuniformity[1] > 0.3, "{:?}", stats.nonuniformity);
    assert!(stats.residual_rms[1] > 0.002 && stats.residual_rms[1] < 0.02);

    // A corrected white frame of a perfectly uniform target, averaged over 16x16 blocks away
    // from the border, is flat: the illumination is gone and only noise is left.
    let n = w * h;
    let uniform = Arc::new(
        Surface::from_linear_planes(
            64,
            64,
            [
                vec![0.86; 64 * 64],
                vec![0.84; 64 * 64],
                vec![0.78; 64 * 64],
            ],
            64.0,
        )
        .unwrap(),
    );
    let mut ru = Renderer::new(uniform, CameraModel::fo323c(), SensorModel::default(), 99);
    let mut acc = vec![0f64; n];
    let shots = 8;
    for k in 0..shots {
        let raw = ru.render(Pose::new(2048.0, 2048.0, 0.0), None, &settings(), &lights());
        assert_eq!(raw.sequence, k);
        let mut out = vec![0u8; n];
        ff.apply_raw(&raw.data, &mut out).unwrap();
        for (a, &v) in acc.iter_mut().zip(&out) {
            *a += v as f64 / shots as f64;
        }
    }
    let (worst, rms_blocks) = block_flatness(&acc, w, h, 16, 32);
    eprintln!(
        "corrected uniform white, 16x16 blocks: max {:.3} %, RMS {:.3} %",
        100.0 * worst,
        100.0 * rms_blocks
    );
    assert!(worst < 0.005, "max block deviation {:.3} %", 100.0 * worst);
    // The uncorrected frame is far from it.
    let raw = ru.render(Pose::new(2048.0, 2048.0, 0.0), None, &settings(), &lights());
    let rawf: Vec<f64> = raw.data.iter().map(|&v| v as f64).collect();
    let (worst_raw, _) = block_flatness(&rawf, w, h, 16, 32);
    assert!(worst_raw > 0.2, "{worst_raw}");
}

/// Largest and RMS relative deviation of 16x16 block means (all sites of the block together, so
/// each block holds whole 2x2 Bayer cells) from their mean, skipping `border` pixels.
fn block_flatness(img: &[f64], w: usize, h: usize, block: usize, border: usize) -> (f64, f64) {
    let mut means = Vec::new();
    let mut y = border;
    while y + block <= h - border {
        let mut x = border;
        while x + block <= w - border {
            let mut s = 0.0;
            for yy in y..y + block {
                s += img[yy * w + x..yy * w + x + block].iter().sum::<f64>();
            }
            means.push(s / (block * block) as f64);
            x += block;
        }
        y += block;
    }
    let m = means.iter().sum::<f64>() / means.len() as f64;
    let worst = means
        .iter()
        .map(|v| (v / m - 1.0).abs())
        .fold(0.0, f64::max);
    let rms =
        (means.iter().map(|v| (v / m - 1.0).powi(2)).sum::<f64>() / means.len() as f64).sqrt();
    (worst, rms)
}

#[test]
fn screening_rejects_print_repeats_and_moved_light() {
    let cam = CameraModel::fo323c();
    let (mut frames, mut r) = white_snapshots(cam.clone(), 6, 21);
    // 6: the same position as snapshot 2 (the operator did not move the device).
    let mut again = Renderer::new(
        Arc::new(Surface::white_paper(21)),
        cam.clone(),
        SensorModel::default(),
        500,
    );
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let poses: Vec<Pose> = (0..6)
        .map(|_| {
            Pose::new(
                rng.gen_range(0.0..4096.0),
                rng.gen_range(0.0..4096.0),
                rng.gen_range(-3.1..3.1),
            )
        })
        .collect();
    frames.push(again.render(poses[2], None, &settings(), &lights()));
    // 7: a printed page in view.
    let mut printed = Renderer::new(
        Arc::new(Surface::builtin(3)),
        cam.clone(),
        SensorModel::default(),
        501,
    );
    frames.push(printed.render(Pose::new(2048.0, 1536.0, 0.0), None, &settings(), &lights()));
    // 8: one segment much brighter (the device tilted, a segment's connector loose).
    let tilted = LightLevels {
        north: 1.0,
        ..lights()
    };
    frames.push(r.render(Pose::new(900.0, 700.0, 0.3), None, &settings(), &tilted));

    let (_, stats) = flat_field_from_white_frames(&frames, &FlatFieldOptions::default()).unwrap();
    eprintln!("{:?}", stats.rejected);
    let reason = |i: usize| stats.rejected.iter().find(|(j, _)| *j == i).map(|(_, r)| r);
    assert!(
        matches!(reason(6), Some(Rejection::SamePosition { with: 2, .. })),
        "{:?}",
        reason(6)
    );
    assert!(
        matches!(reason(7), Some(Rejection::Texture { .. })),
        "{:?}",
        reason(7)
    );
    assert!(
        matches!(reason(8), Some(Rejection::Motion { .. })),
        "{:?}",
        reason(8)
    );
    assert_eq!(stats.used, 6, "{:?}", stats.rejected);
}

#[test]
fn webcam_frames_give_a_per_channel_map_and_too_few_snapshots_is_an_error() {
    let cam = CameraModel::webcam();
    let (w, h) = (cam.width as usize, cam.height as usize);
    let (frames, mut r) = white_snapshots(cam, 12, 31);
    let truth = r.illumination_field(&lights()).clone();
    let (ff, stats) = flat_field_from_white_frames(&frames, &FlatFieldOptions::default()).unwrap();
    assert_eq!(ff.channels(), 3);
    assert_eq!(stats.used, 12, "{:?}", stats.rejected);
    for c in 0..3 {
        let rec: Vec<f64> = (0..w * h)
            .map(|i| 1.0 / ff.gain(3 * i + c).unwrap())
            .collect();
        let tru: Vec<f64> = truth.planes[c].iter().map(|&v| v as f64).collect();
        let mr = rec.iter().sum::<f64>() / rec.len() as f64;
        let mt = tru.iter().sum::<f64>() / tru.len() as f64;
        let rms = (rec
            .iter()
            .zip(&tru)
            .map(|(a, b)| ((a / mr) / (b / mt) - 1.0).powi(2))
            .sum::<f64>()
            / rec.len() as f64)
            .sqrt();
        eprintln!("webcam channel {c}: {:.3} % RMS", 100.0 * rms);
        // YUV 4:2:0 and its 8-bit conversion cost some accuracy, still well under 0.5 %.
        assert!(rms < 0.005, "channel {c}: {rms}");
    }
    let err = flat_field_from_white_frames(
        &frames[..1],
        &FlatFieldOptions {
            min_frames: 2,
            ..FlatFieldOptions::default()
        },
    )
    .unwrap_err();
    assert!(err.to_string().contains("only 1 usable"), "{err}");
}
