//! Scene simulator against independent references: closed-form surfaces, the pose geometry of
//! `geometry.rs`, the documented sensor chain and noise statistics.

use std::f64::consts::TAU;
use std::sync::Arc;

use brushcam::geometry::Pose;
use brushcam::imaging::{BayerChannel, BayerPattern, PixelFormat};
use brushcam::sim::{
    path, CameraModel, LensDistortion, LightLevels, Renderer, Scan, SensorModel, SensorSettings,
    Surface,
};

/// A smooth analytic surface: a few sinusoids with periods of 23-61 px.
fn smooth(x: f64, y: f64, c: usize) -> f64 {
    let ph = c as f64 * 0.7;
    0.5 + 0.15 * (TAU * x / 37.0 + ph).sin() * (TAU * y / 53.0).cos()
        + 0.1 * (TAU * (x + 0.5 * y) / 61.0 - ph).sin()
        + 0.05 * (TAU * y / 23.0 + 1.3).cos()
}

/// Texel (i, j) centre is at world (i + 0.5, j + 0.5) for scale 1.
fn smooth_surface(w: u32, h: u32) -> Surface {
    let planes = [0usize, 1, 2].map(|c| {
        let mut p = Vec::with_capacity((w * h) as usize);
        for j in 0..h {
            for i in 0..w {
                p.push(smooth(i as f64 + 0.5, j as f64 + 0.5, c) as f32);
            }
        }
        p
    });
    Surface::from_linear_planes(w, h, planes, 1.0).unwrap()
}

fn uniform_surface(rgb: [f32; 3]) -> Surface {
    let n = 64 * 64;
    Surface::from_linear_planes(64, 64, rgb.map(|v| vec![v; n]), 1.0).unwrap()
}

fn small_camera(format: PixelFormat) -> CameraModel {
    CameraModel {
        name: "test".into(),
        width: 64,
        height: 48,
        format,
        px_per_mm: 18.0,
        fps: 30.0,
        lens: None,
    }
}

#[test]
fn subpixel_pose_matches_closed_form_and_shifted_render() {
    let surface = Arc::new(smooth_surface(400, 300));
    let cam = small_camera(PixelFormat::Bayer8(BayerPattern::Rggb));
    let mut r = Renderer::new(surface, cam, SensorModel::default(), 1);
    let base = Pose::new(200.0, 150.0, 0.0);
    let shifted = Pose::new(200.25, 150.0, 0.0);
    let a = r.sample_reflectance(base, None, 0.001);
    let b = r.sample_reflectance(shifted, None, 0.001);
    let (w, h) = (64u32, 48u32);
    let mut max_closed = 0.0f64;
    let mut max_shift = 0.0f64;
    for y in 2..h - 2 {
        for x in 2..w - 3 {
            let i = (y * w + x) as usize;
            let (wx, wy) = shifted.pixel_to_world(x as f64, y as f64, w, h);
            max_closed = max_closed.max((b.planes[1][i] as f64 - smooth(wx, wy, 1)).abs());
            // The same point is a quarter pixel right of pixel x in the unshifted render: a
            // four-point cubic through a's row (Lagrange, independent of Catmull-Rom).
            let t = 0.25;
            let l = [
                -t * (t - 1.0) * (t - 2.0) / 6.0,
                (t + 1.0) * (t - 1.0) * (t - 2.0) / 2.0,
                -(t + 1.0) * t * (t - 2.0) / 2.0,
                (t + 1.0) * t * (t - 1.0) / 6.0,
            ];
            let v: f64 = (0..4).map(|k| l[k] * a.planes[1][i + k - 1] as f64).sum();
            max_shift = max_shift.max((b.planes[1][i] as f64 - v).abs());
        }
    }
    // Signal amplitude is about 0.3; both errors are well under 1 % of it.
    assert!(max_closed < 1.5e-3, "render vs closed form: {max_closed}");
    assert!(max_shift < 1.5e-3, "render vs shifted render: {max_shift}");
}

#[test]
fn rotated_pose_samples_the_world_point_of_each_pixel() {
    let surface = Arc::new(smooth_surface(400, 300));
    let cam = small_camera(PixelFormat::Rgb8);
    let mut r = Renderer::new(surface, cam, SensorModel::default(), 1);
    let pose = Pose::new(210.3, 140.7, 0.4);
    let img = r.sample_reflectance(pose, None, 0.001);
    let mut max_err = 0.0f64;
    for &(x, y) in &[(0u32, 0u32), (63, 0), (0, 47), (63, 47), (31, 23), (10, 40)] {
        let (wx, wy) = pose.pixel_to_world(x as f64, y as f64, 64, 48);
        for c in 0..3 {
            let got = img.planes[c][(y * 64 + x) as usize] as f64;
            max_err = max_err.max((got - smooth(wx, wy, c)).abs());
        }
    }
    assert!(max_err < 1.5e-3, "{max_err}");
}

#[test]
fn lens_render_samples_through_the_undistorted_ray() {
    let surface = Arc::new(smooth_surface(400, 300));
    let lens = LensDistortion {
        fx: 40.0,
        fy: 40.0,
        cx: 31.5,
        cy: 23.5,
        k1: -0.06,
        k2: 0.0,
        p1: 0.0,
        p2: 0.0,
    };
    let cam = small_camera(PixelFormat::Rgb8).with_lens(Some(lens));
    let mut r = Renderer::new(surface, cam, SensorModel::default(), 1);
    let pose = Pose::new(200.0, 150.0, 0.1);
    let img = r.sample_reflectance(pose, None, 0.001);
    // An ideal pixel q is imaged at distort(q): the render there shows the world point of q.
    let mut max_err = 0.0f64;
    let mut max_disp = 0.0f64;
    for &(qx, qy) in &[(5.0, 5.0), (58.0, 4.0), (31.5, 23.5), (12.0, 40.0)] {
        let (dx, dy) = lens.distort_pixel(qx, qy);
        let (px, py) = (dx.round(), dy.round());
        let (ux, uy) = lens.undistort_pixel(px, py);
        let (wx, wy) = pose.pixel_to_world(ux, uy, 64, 48);
        let got = img.planes[1][(py as u32 * 64 + px as u32) as usize] as f64;
        max_err = max_err.max((got - smooth(wx, wy, 1)).abs());
        max_disp = max_disp.max(((dx - qx).powi(2) + (dy - qy).powi(2)).sqrt());
    }
    assert!(max_err < 1.5e-3, "{max_err}");
    assert!(
        max_disp > 1.0,
        "the distortion is visible at the corners: {max_disp}"
    );
}

#[test]
fn motion_blur_attenuates_a_sinusoid_as_a_box_filter() {
    // Vertical stripes of period 16 px; a 12 px/frame motion with exposure 1/60 s at 30 fr/s smears
    // 6 px: the box average of sin(2 pi x / P) over L is sin(pi L / P) / (pi L / P) of the amplitude
    // (the renderer samples it every half pixel, which changes the factor by under 1 %).
    let (w, h) = (800u32, 200u32);
    let p = 16.0;
    let planes = [0, 1, 2].map(|_| {
        let mut v = Vec::new();
        for _ in 0..h {
            for i in 0..w {
                v.push((0.5 + 0.3 * (TAU * (i as f64 + 0.5) / p).sin()) as f32);
            }
        }
        v
    });
    let surface = Arc::new(Surface::from_linear_planes(w, h, planes, 1.0).unwrap());
    let mut r = Renderer::new(
        surface,
        small_camera(PixelFormat::Rgb8),
        SensorModel::default(),
        1,
    );
    let pose = Pose::new(400.0, 100.0, 0.0);
    let prev = Pose::new(388.0, 100.0, 0.0);
    let amp = |img: &brushcam::sim::LinearRgb| {
        let row = &img.planes[1][20 * 64..21 * 64];
        let mean = row.iter().map(|&v| v as f64).sum::<f64>() / 64.0;
        (2.0 * row.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / 64.0).sqrt()
    };
    let sharp = amp(&r.sample_reflectance(pose, None, 1.0 / 60.0));
    let blurred = amp(&r.sample_reflectance(pose, Some(prev), 1.0 / 60.0));
    let l = 6.0;
    let want = (std::f64::consts::PI * l / p).sin() / (std::f64::consts::PI * l / p);
    assert!((sharp - 0.3).abs() < 0.01, "{sharp}");
    assert!(
        (blurred / sharp - want).abs() < 0.02,
        "{} vs {want}",
        blurred / sharp
    );
    // A short exposure barely blurs.
    let short = amp(&r.sample_reflectance(pose, Some(prev), 0.0005));
    assert!((short / sharp - 1.0).abs() < 0.01);
}

/// Mean and variance of each pixel over `n` frames at a fixed pose.
fn pixel_stats(
    r: &mut Renderer,
    n: usize,
    s: &SensorSettings,
    l: &LightLevels,
) -> (Vec<f64>, Vec<f64>) {
    let pose = Pose::new(32.0, 32.0, 0.0);
    let mut sum = Vec::new();
    let mut sum2 = Vec::new();
    for _ in 0..n {
        let f = r.render(pose, None, s, l);
        sum.resize(f.data.len(), 0.0);
        sum2.resize(f.data.len(), 0.0);
        for (i, &v) in f.data.iter().enumerate() {
            sum[i] += v as f64;
            sum2[i] += (v as f64).powi(2);
        }
    }
    let mean: Vec<f64> = sum.iter().map(|s| s / n as f64).collect();
    let var: Vec<f64> = sum2
        .iter()
        .zip(&mean)
        .map(|(s2, m)| (s2 / n as f64 - m * m) * n as f64 / (n - 1) as f64)
        .collect();
    (mean, var)
}

#[test]
fn bayer_sites_carry_their_own_channel_for_every_pattern() {
    let sensor = SensorModel::default();
    let settings = SensorSettings::default();
    let lights = LightLevels::default();
    let rgb = [0.9f32, 0.5, 0.2];
    for pattern in BayerPattern::ALL {
        let cam = small_camera(PixelFormat::Bayer8(pattern));
        let mut r = Renderer::new(Arc::new(uniform_surface(rgb)), cam, sensor.clone(), 3);
        let field = r.illumination_field(&lights).clone();
        let (mean, _) = pixel_stats(&mut r, 8, &settings, &lights);
        for (x, y) in [(10u32, 10u32), (11, 10), (10, 11), (11, 11)] {
            let c = match pattern.channel_at(x, y) {
                BayerChannel::Red => 0,
                BayerChannel::Green => 1,
                BayerChannel::Blue => 2,
            };
            let want = sensor.expected_dn(c, rgb[c] as f64, field.at(c, x, y) as f64, &settings);
            let got = mean[(y * 64 + x) as usize];
            assert!(
                (got - want).abs() < 1.5,
                "{pattern:?} ({x},{y}): {got} vs {want}"
            );
        }
    }
}

#[test]
fn noise_follows_shot_and_read_noise_and_rises_with_gain() {
    let sensor = SensorModel::default();
    let lights = LightLevels::default();
    let cam = small_camera(PixelFormat::Bayer8(BayerPattern::Rggb));
    let mut r = Renderer::new(
        Arc::new(uniform_surface([0.6, 0.6, 0.6])),
        cam,
        sensor.clone(),
        9,
    );
    let field = r.illumination_field(&lights).clone();
    let check = |r: &mut Renderer, gain_db: f64| -> f64 {
        let s = SensorSettings {
            gain_db,
            ..SensorSettings::default()
        };
        let (mean, var) = pixel_stats(r, 48, &s, &lights);
        // Green sites only: var = (e + read^2) g^2 + 1/12 (rounding).
        let g = sensor.dn_per_e * 10f64.powf(gain_db / 20.0);
        let (mut got, mut want, mut n) = (0.0, 0.0, 0.0);
        for y in 4..44u32 {
            for x in 4..60u32 {
                if (x + y) % 2 == 1 {
                    let i = (y * 64 + x) as usize;
                    let e = 0.6 * field.at(1, x, y) as f64 * sensor.electrons_per_s * s.exposure_s;
                    assert!(mean[i] < 250.0, "test stays below clipping");
                    want += (e + sensor.read_noise_e.powi(2)) * g * g + 1.0 / 12.0;
                    got += var[i];
                    n += 1.0;
                }
            }
        }
        let (got, want) = (got / n, want / n);
        assert!(
            (got / want - 1.0).abs() < 0.08,
            "gain {gain_db} dB: var {got} vs {want}"
        );
        got
    };
    let v0 = check(&mut r, 0.0);
    let v6 = check(&mut r, 6.0);
    assert!(
        v6 > 3.0 * v0,
        "6 dB gain quadruples the variance: {v0} -> {v6}"
    );
}

#[test]
fn exposure_is_linear_below_the_knee_and_bends_above() {
    let sensor = SensorModel::default();
    let lights = LightLevels::square(0.3);
    let cam = small_camera(PixelFormat::Bayer8(BayerPattern::Rggb));
    let mut r = Renderer::new(
        Arc::new(uniform_surface([0.8, 0.8, 0.8])),
        cam,
        sensor.clone(),
        5,
    );
    let green_mean = |r: &mut Renderer, exposure_s: f64| {
        let s = SensorSettings {
            exposure_s,
            ..SensorSettings::default()
        };
        let (mean, _) = pixel_stats(r, 4, &s, &lights);
        let mut acc = 0.0;
        let mut n = 0.0;
        for y in 20..28u32 {
            for x in 28..36u32 {
                if (x + y) % 2 == 1 {
                    acc += mean[(y * 64 + x) as usize];
                    n += 1.0;
                }
            }
        }
        acc / n
    };
    let m1 = green_mean(&mut r, 0.001);
    let m2 = green_mean(&mut r, 0.002);
    assert!((m2 / m1 - 2.0).abs() < 0.02, "below the knee: {m1} -> {m2}");
    // Just above the knee (about 3650 e- at 4 ms) the response has started to bend, softly: a few
    // per cent below the line, not a clip; further up it approaches the full well (160 DN at 0 dB).
    let m4 = green_mean(&mut r, 0.004);
    let m5 = green_mean(&mut r, 0.005);
    assert!(m4 / m1 > 3.8 && m4 / m1 < 3.99, "bend at 4x: {}", m4 / m1);
    assert!(m4 > sensor.linear_limit_dn(1, &SensorSettings::default()));
    assert!(m5 > m4 + 3.0 && m5 <= 160.0 && m5 < 4.8 * m1, "{m4} {m5}");
}

#[test]
fn illumination_truth_is_what_white_frames_average_to() {
    let sensor = SensorModel::default();
    let lights = LightLevels {
        north: 0.9,
        east: 0.2,
        south: 0.5,
        west: 0.0,
        ring: 0.7,
    };
    let cam = small_camera(PixelFormat::Bayer8(BayerPattern::Rggb));
    let mut r = Renderer::new(
        Arc::new(uniform_surface([0.7, 0.7, 0.7])),
        cam,
        sensor.clone(),
        2,
    );
    let truth = r
        .illumination_field(&lights)
        .bayer_plane(BayerPattern::Rggb);
    let settings = SensorSettings::default();
    let (mean, _) = pixel_stats(&mut r, 32, &settings, &lights);
    // Per site: mean / field is a constant (sensitivity x rate x exposure x dn) within noise.
    let mut worst = 0.0f64;
    for c in [0usize, 1, 2] {
        let k =
            sensor.channel_sensitivity[c] * sensor.electrons_per_s * 0.001 * sensor.dn_per_e * 0.7;
        for y in 0..48u32 {
            for x in 0..64u32 {
                let site = (y % 2) * 2 + (x % 2);
                let ch = [0usize, 1, 1, 2][site as usize];
                if ch == c {
                    let i = (y * 64 + x) as usize;
                    let want = truth[i] as f64 * k;
                    worst = worst.max((mean[i] - want).abs() / want);
                }
            }
        }
    }
    assert!(worst < 0.06, "worst relative deviation {worst}");
}

#[test]
fn renders_are_deterministic_per_seed_and_frame_index() {
    let surface = Arc::new(Surface::white_paper(1));
    let cam = small_camera(PixelFormat::Bayer8(BayerPattern::Rggb));
    let s = SensorSettings::default();
    let l = LightLevels::default();
    let pose = Pose::new(500.0, 500.0, 0.0);
    let mut a = Renderer::new(surface.clone(), cam.clone(), SensorModel::default(), 7);
    let mut b = Renderer::new(surface.clone(), cam.clone(), SensorModel::default(), 7);
    let mut c = Renderer::new(surface, cam, SensorModel::default(), 8);
    let fa0 = a.render(pose, None, &s, &l);
    let fa1 = a.render(pose, None, &s, &l);
    let fb0 = b.render(pose, None, &s, &l);
    let fc0 = c.render(pose, None, &s, &l);
    assert_eq!(fa0.data, fb0.data);
    assert_ne!(fa0.data, fa1.data, "each frame has its own noise");
    assert_ne!(fa0.data, fc0.data);
    assert_eq!((fa0.sequence, fa1.sequence), (0, 1));
    b.set_frame_index(1);
    assert_eq!(b.render(pose, None, &s, &l).data, fa1.data);
    assert!(fa1.timestamp > fa0.timestamp);
}

#[test]
fn colour_outputs_have_the_right_layout_and_neutral_chroma() {
    // Equal sensitivities and no tint: a gray surface gives gray pixels.
    let sensor = SensorModel {
        channel_sensitivity: [1.0, 1.0, 1.0],
        tint: [0.0, 0.0, 0.0],
        ..SensorModel::default()
    };
    let surface = Arc::new(uniform_surface([0.5, 0.5, 0.5]));
    for format in [PixelFormat::Yuv420p, PixelFormat::Rgb8, PixelFormat::Gray8] {
        let mut r = Renderer::new(surface.clone(), small_camera(format), sensor.clone(), 1);
        let f = r.render(
            Pose::new(32.0, 32.0, 0.0),
            None,
            &SensorSettings::default(),
            &LightLevels::default(),
        );
        assert_eq!(f.data.len(), format.buffer_len(64, 48));
        assert_eq!(f.format, format);
        if format == PixelFormat::Yuv420p {
            let chroma = &f.data[64 * 48..];
            let mean = chroma.iter().map(|&v| v as f64).sum::<f64>() / chroma.len() as f64;
            assert!((mean - 128.0).abs() < 0.5, "{mean}");
            let y_mean = f.data[..64 * 48].iter().map(|&v| v as f64).sum::<f64>() / 3072.0;
            assert!(y_mean > 20.0, "{y_mean}");
        }
        if format == PixelFormat::Rgb8 {
            let (mut r_sum, mut b_sum) = (0.0, 0.0);
            for px in f.data.chunks(3) {
                r_sum += px[0] as f64;
                b_sum += px[2] as f64;
            }
            assert!((r_sum - b_sum).abs() / r_sum < 0.01);
        }
    }
}

#[test]
fn scan_yields_frames_with_relative_truth() {
    let surface = Arc::new(smooth_surface(600, 400));
    let poses = path::closed_loop(&path::ClosedLoop {
        frames: 12,
        radius_x: 30.0,
        radius_y: 20.0,
        centre: (300.0, 200.0),
        ..path::ClosedLoop::default()
    });
    let r = Renderer::new(
        surface,
        small_camera(PixelFormat::Bayer8(BayerPattern::Rggb)),
        SensorModel::default(),
        1,
    );
    let scan = Scan::new(
        r,
        poses.clone(),
        SensorSettings::default(),
        LightLevels::default(),
    );
    assert_eq!(scan.len(), 12);
    let (frames, truth) = scan.render_all();
    assert_eq!(frames.len(), 12);
    assert_eq!(truth[0], Pose::ORIGIN);
    // The truth is each pose seen from the first, written out here (not through `geometry`):
    // the offset rotated back by the first pose's angle, and the angle difference.
    let expect = |p: &Pose, o: &Pose| {
        let (s, c) = o.theta.sin_cos();
        let (dx, dy) = (p.x - o.x, p.y - o.y);
        (c * dx + s * dy, -s * dx + c * dy, p.theta - o.theta)
    };
    let same_angle = |a: f64, b: f64| {
        let d = (a - b).rem_euclid(TAU);
        d.min(TAU - d) < 1e-12
    };
    for (k, (t, p)) in truth.iter().zip(&poses).enumerate() {
        let (x, y, theta) = expect(p, &poses[0]);
        assert!(
            (t.x - x).abs() < 1e-9 && (t.y - y).abs() < 1e-9 && same_angle(t.theta, theta),
            "frame {k}: truth {t:?}, expected ({x}, {y}, {theta})"
        );
    }
    // The same from a rotated first pose, where the rotation matters.
    let turned: Vec<Pose> = poses
        .iter()
        .map(|p| Pose::new(p.x, p.y, p.theta + 0.7))
        .collect();
    let rel = path::relative_truth(&turned);
    assert!(rel
        .iter()
        .skip(1)
        .any(|p| p.x.abs() > 1.0 && p.y.abs() > 1.0));
    for (k, (t, p)) in rel.iter().zip(&turned).enumerate() {
        let (x, y, theta) = expect(p, &turned[0]);
        assert!(
            (t.x - x).abs() < 1e-9 && (t.y - y).abs() < 1e-9 && same_angle(t.theta, theta),
            "rotated frame {k}: {t:?}, expected ({x}, {y}, {theta})"
        );
    }
    assert_eq!(frames[11].sequence, 11);
}

#[test]
fn builtin_surface_is_large_and_real_images_load() {
    let s = Surface::builtin(3);
    let (w, h) = s.texels();
    assert!(w >= 4000 && h >= 3000);
    // The generated printed page: a portrait page at the scanner's resolution, deterministic,
    // white paper with dark text covering a few per cent of it.
    let page = Surface::printed_page(457);
    assert_eq!(page.texels(), (3000, 4000));
    assert_eq!(page.world_size(), (3000.0, 4000.0));
    let again = Surface::printed_page(457);
    let other = Surface::printed_page(458);
    let (mut ink, mut differs) = (0usize, false);
    for j in (0..4000).step_by(7) {
        for i in (0..3000).step_by(5) {
            let g = page.texel(1, i, j);
            assert_eq!(g, again.texel(1, i, j), "seeded: ({i}, {j})");
            differs |= g != other.texel(1, i, j);
            ink += (g < 0.3) as usize;
        }
    }
    let samples = (4000 / 7 + 1) * (3000 / 5);
    let ink_share = ink as f64 / samples as f64;
    eprintln!("generated printed page: ink covers {ink_share:.4} of it");
    assert!(differs, "another seed, another page");
    // Measured (seed 457): 0.122.
    assert!((0.06..0.24).contains(&ink_share), "ink covers {ink_share}");
    let photo =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/grace_hopper.jpg");
    assert!(
        photo.is_file(),
        "test fixture {} is missing",
        photo.display()
    );
    let g = Surface::from_image_file(&photo, 8.0).unwrap();
    assert_eq!(g.world_size(), (4096.0, 4800.0));
    // Downscaling for the webcam prefilters to about the requested size.
    let small = Surface::from_image_file(&photo, 0.31).unwrap();
    assert_eq!(small.texels(), (159, 186), "512x600 texels shrunk by 0.31");
    let (ww, wh) = small.world_size();
    assert!(
        (ww - 158.72).abs() < 1e-9 && (wh - 186.0).abs() < 1e-9,
        "{ww} {wh}"
    );
}
