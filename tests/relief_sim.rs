//! Photometric stereo and Frankot-Chellappa against the simulator's truth (issue 17): a relief
//! sheet rendered under each segment of the square light, flat-fielded with the white target
//! under the same segment, solved, integrated and compared with the sheet's true normals,
//! heights and albedo. Run: `cargo test --test relief_sim -- --nocapture` prints the figures.

use std::sync::Arc;

use brushcam::geometry::Pose;
use brushcam::imaging::PixelFormat;
use brushcam::relief::{
    frankot_chellappa, gradients_from_normals, photometric_stereo, FlatField, LightDir,
    Observation, PsOptions,
};
use brushcam::sim::relief::{ReliefRenderer, ReliefSurface};
use brushcam::sim::{CameraModel, LightLevels, SensorModel, SensorSettings};

const W: u32 = 384;
const H: u32 = 288;

fn camera() -> CameraModel {
    CameraModel {
        name: "relief-gray".into(),
        width: W,
        height: H,
        format: PixelFormat::Gray8,
        px_per_mm: 18.0,
        fps: 30.0,
        lens: None,
    }
}

fn settings() -> SensorSettings {
    // A single segment at full level stays under the sensor's knee here; at 3 ms the frame's lit
    // edge bends, and the normals tilt outwards by 0.6 degrees (the height error grows 30-fold).
    SensorSettings {
        exposure_s: 0.0015,
        ..SensorSettings::default()
    }
}

fn only(k: usize) -> LightLevels {
    let mut l = [0.0; 5];
    l[k] = 1.0;
    LightLevels {
        north: l[0],
        east: l[1],
        south: l[2],
        west: l[3],
        ring: l[4],
    }
}

/// Mean of `n` frames under one light, as f32.
fn mean_frames(r: &mut ReliefRenderer, pose: Pose, light: &LightLevels, n: usize) -> Vec<f32> {
    let mut acc = vec![0.0f32; (W * H) as usize];
    for _ in 0..n {
        let f = r.render(pose, &settings(), light);
        for (a, &v) in acc.iter_mut().zip(&f.data) {
            *a += v as f32 / n as f32;
        }
    }
    acc
}

struct Solved {
    albedo: Vec<f32>,
    normals: Vec<[f32; 3]>,
    truth: brushcam::sim::relief::ReliefTruth,
    corrected: Vec<Vec<f32>>,
}

fn solve(point_lights: bool, lights: &[usize]) -> Solved {
    let sheet = Arc::new(ReliefSurface::paper_sheet(W + 64, H + 64, 17));
    let white = Arc::new(
        ReliefSurface::from_heights(
            W + 64,
            H + 64,
            vec![0.0; ((W + 64) * (H + 64)) as usize],
            vec![0.9; ((W + 64) * (H + 64)) as usize],
        )
        .unwrap(),
    );
    let pose = Pose::new((W + 64) as f64 / 2.0, (H + 64) as f64 / 2.0, 0.0);
    let mut wr = ReliefRenderer::new(white, camera(), SensorModel::default(), 5);
    let mut sr = ReliefRenderer::new(sheet, camera(), SensorModel::default(), 6);
    let sources = sr.sources();
    let c = [(W as f64 - 1.0) / 2.0, (H as f64 - 1.0) / 2.0];
    let mut corrected = Vec::new();
    let mut dirs = Vec::new();
    for &k in lights {
        let ff = FlatField::from_frames(
            &[&mean_frames(&mut wr, pose, &only(k), 8)],
            W as usize,
            H as usize,
        )
        .unwrap();
        let mut img = mean_frames(&mut sr, pose, &only(k), 1);
        ff.apply(&mut img, 1.0).unwrap();
        // The white target's albedo (0.9) makes the result relative to it; scale back.
        for v in &mut img {
            *v *= 0.9;
        }
        corrected.push(img);
        let s = sources[k];
        dirs.push(if point_lights {
            LightDir::Point(s)
        } else {
            LightDir::Distant([s[0] - c[0], s[1] - c[1], s[2]])
        });
    }
    let obs: Vec<Observation> = corrected
        .iter()
        .zip(&dirs)
        .map(|(image, &light)| Observation { image, light })
        .collect();
    let r = photometric_stereo(W as usize, H as usize, &obs, &PsOptions::default()).unwrap();
    Solved {
        albedo: r.albedo,
        normals: r.normals,
        truth: sr.truth(pose),
        corrected,
    }
}

/// Mean and 95th percentile of the angle between recovered and true normals, degrees, away from a
/// 4-px border.
fn angular_error(s: &Solved) -> (f64, f64) {
    let mut e = Vec::new();
    for y in 4..H as usize - 4 {
        for x in 4..W as usize - 4 {
            let i = y * W as usize + x;
            let (a, b) = (s.normals[i], s.truth.normals[i]);
            let d = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]).clamp(-1.0, 1.0) as f64;
            e.push(d.acos().to_degrees());
        }
    }
    e.sort_by(|a, b| a.total_cmp(b));
    (
        e.iter().sum::<f64>() / e.len() as f64,
        e[e.len() * 95 / 100],
    )
}

fn rmse_zero_mean(a: &[f32], b: &[f32]) -> f64 {
    let n = a.len() as f64;
    let ma = a.iter().map(|&v| v as f64).sum::<f64>() / n;
    let mb = b.iter().map(|&v| v as f64).sum::<f64>() / n;
    (a.iter()
        .zip(b)
        .map(|(&x, &y)| ((x as f64 - ma) - (y as f64 - mb)).powi(2))
        .sum::<f64>()
        / n)
        .sqrt()
}

/// The plane removed by least squares over the frame.
fn detrend(z: &[f32]) -> Vec<f32> {
    let (w, h) = (W as usize, H as usize);
    let (mut sxx, mut syy, mut sxz, mut syz, mut sz) = (0.0, 0.0, 0.0, 0.0, 0.0);
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    for (i, &v) in z.iter().enumerate() {
        let (x, y) = ((i % w) as f64 - cx, (i / w) as f64 - cy);
        sxx += x * x;
        syy += y * y;
        sxz += x * v as f64;
        syz += y * v as f64;
        sz += v as f64;
    }
    let (a, b, c) = (sxz / sxx, syz / syy, sz / z.len() as f64);
    z.iter()
        .enumerate()
        .map(|(i, &v)| {
            (v as f64 - a * ((i % w) as f64 - cx) - b * ((i / w) as f64 - cy) - c) as f32
        })
        .collect()
}

#[test]
fn normals_heights_and_albedo_match_the_simulated_sheet() {
    let s = solve(true, &[0, 1, 2, 3]);
    let (mean, p95) = angular_error(&s);
    let (p, q) = gradients_from_normals(&s.normals, 4.0);
    let z = frankot_chellappa(&p, &q, W as usize, H as usize).unwrap();
    let h_rmse = rmse_zero_mean(&z, &s.truth.heights);
    let h_local = rmse_zero_mean(&detrend(&z), &detrend(&s.truth.heights));
    let h_std = rmse_zero_mean(&s.truth.heights, &vec![0.0; s.truth.heights.len()]);
    let a_err = s
        .albedo
        .iter()
        .zip(&s.truth.albedo)
        .map(|(&a, &t)| ((a - t) / t).abs() as f64)
        .sum::<f64>()
        / s.albedo.len() as f64;
    println!(
        "relief_sim: normals mean {mean:.2} deg, p95 {p95:.2} deg; height rmse {h_rmse:.3} px \
         ({:.4} mm), {h_local:.3} px with the best plane removed from both, of a {h_std:.3} px \
         relief; albedo mean relative error {a_err:.4}",
        h_rmse / 18.0
    );
    // Measured: mean 1.60 deg, p95 3.32 deg (single frames: the shot noise dominates).
    assert!(mean < 2.2 && p95 < 4.2, "angular error {mean} / {p95}");
    // Measured: 0.026 px, the same detrended (a slope bias of 0.1 degree would be 0.7 px
    // across the frame: the bound guards the low frequencies).
    assert!(
        h_rmse < 0.06 && h_local < 0.06,
        "height rmse {h_rmse}, detrended {h_local}"
    );
    // Measured: 0.0111.
    assert!(a_err < 0.02, "albedo error {a_err}");
}

#[test]
fn distant_light_approximation_costs_accuracy() {
    let near = angular_error(&solve(true, &[0, 1, 2, 3]));
    let far = angular_error(&solve(false, &[0, 1, 2, 3]));
    println!("relief_sim: point sources {near:?} deg, distant approximation {far:?} deg");
    // Measured: mean 1.60 deg with the point sources, 1.71 with one direction per segment.
    assert!(far.0 > near.0, "{near:?} vs {far:?}");
}

#[test]
fn albedo_does_not_depend_on_the_light_direction() {
    let all = solve(true, &[0, 1, 2, 3]);
    let nes = solve(true, &[0, 1, 2]);
    let esw = solve(true, &[1, 2, 3]);
    let rel = |a: &[f32], b: &[f32]| {
        a.iter()
            .zip(b)
            .map(|(&x, &y)| ((x - y) / y.max(1e-3)).abs() as f64)
            .sum::<f64>()
            / a.len() as f64
    };
    let subsets = rel(&nes.albedo, &esw.albedo).max(rel(&nes.albedo, &all.albedo));
    // The single-light images themselves differ by the shading the albedo removes.
    let images = rel(&all.corrected[0], &all.corrected[2]);
    println!("relief_sim: albedo N,E,S vs E,S,W {subsets:.4}; north vs south image {images:.4}");
    // Measured: 0.0210 between subsets, 0.0894 between the north and south images.
    assert!(subsets < 0.03 && images > 0.05, "{subsets} {images}");
}
