//! A height-mapped sheet for the directional-light (photometric stereo) work of issue 17: the
//! surface knows its true heights, normals and albedo, and [`ReliefRenderer`] draws it under any
//! mix of the square light's segments and the ring.
//!
//! Light model (say what is simulated, so that the tests know what they measure):
//! - each segment is an equivalent point source at the centroid of its LEDs (the geometry of
//!   [`SensorModel::segment_patterns`](super::SensorModel)), so the direction to it changes across
//!   the frame (about 50 degrees of elevation at the centre for the FO323C, 34 at the far edge);
//! - shading is Lambertian: a pixel with normal `n` lit by a segment whose unit direction there is
//!   `l` gets `max(0, n.l) / l.z` times what a flat pixel gets, so that a flat sheet renders
//!   exactly as the flat-surface simulator does (the segment's irradiance pattern, with its LED
//!   spread and vignetting, is the existing one);
//! - no cast shadows and no interreflection (the reliefs are a few pixels high, the slopes small);
//! - for several segments at once the shaded irradiances add; the "brighter is redder" tint is the
//!   flat-surface tint of the summed irradiance (it belongs to the LEDs' drive, not the paper);
//! - no motion blur, no lens distortion: relief sets are taken at rest or strobed with short
//!   exposures, and the relief tests are about the light, not the optics.
//!
//! World units are camera pixels, one texel per pixel, as in the flat simulator at scale 1.

use std::sync::Arc;
use std::time::Duration;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::camera::CameraModel;
use super::sensor::{LightLevels, SensorModel, SensorSettings};
use super::SimError;
use crate::geometry::{frame_centre, Pose};
use crate::imaging::{Frame, PixelFormat};

/// A sheet with relief: height (camera pixels, towards the camera), albedo (0..=1) and the normals
/// of the height field, on a grid of `width` x `height` texels (texel `i` centred at world `i + 0.5`).
#[derive(Debug, Clone)]
pub struct ReliefSurface {
    width: usize,
    height: usize,
    heights: Vec<f32>,
    albedo: Vec<f32>,
    /// Unit normals `(-dh/dx, -dh/dy, 1) / |.|` by central differences of `heights`.
    normals: Vec<[f32; 3]>,
}

/// What a frame sees of the relief at a pose, in frame pixel coordinates: the truth a recovery is
/// measured against.
#[derive(Debug, Clone, PartialEq)]
pub struct ReliefTruth {
    pub width: u32,
    pub height: u32,
    pub albedo: Vec<f32>,
    /// Unit normals in frame coordinates (x right, y down, z towards the camera).
    pub normals: Vec<[f32; 3]>,
    /// Heights in camera pixels.
    pub heights: Vec<f32>,
}

/// A 5x7 bitmap of the few capitals the embossing needs (rows top to bottom, bit 4 leftmost).
fn glyph(c: char) -> [u8; 7] {
    match c {
        'B' => [0x1e, 0x11, 0x11, 0x1e, 0x11, 0x11, 0x1e],
        'R' => [0x1e, 0x11, 0x11, 0x1e, 0x14, 0x12, 0x11],
        'U' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0e],
        'S' => [0x0f, 0x10, 0x10, 0x0e, 0x01, 0x01, 0x1e],
        'H' => [0x11, 0x11, 0x11, 0x1f, 0x11, 0x11, 0x11],
        'C' => [0x0e, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0e],
        'A' => [0x0e, 0x11, 0x11, 0x1f, 0x11, 0x11, 0x11],
        'M' => [0x11, 0x1b, 0x15, 0x15, 0x11, 0x11, 0x11],
        _ => [0; 7],
    }
}

impl ReliefSurface {
    /// A sheet of paper `width` x `height` px: a cockle (a wave of about 3 px over the sheet), paper
    /// fibres (ridges of 0.4 px, slightly brighter), the word BRUSHCAM embossed 2.5 px high, and
    /// printed ink (dark bars and dots) standing 0.5 px proud of the paper. Deterministic in `seed`.
    pub fn paper_sheet(width: u32, height: u32, seed: u64) -> ReliefSurface {
        let (w, h) = (width.max(8) as usize, height.max(8) as usize);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut heights = vec![0.0f32; w * h];
        let mut albedo = vec![0.82f32; w * h];
        // Cockle: a smooth two-dimensional wave, slopes under 2 degrees.
        let (lx, ly) = (w as f64 * 0.9, h as f64 * 1.1);
        let phase: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
        for y in 0..h {
            for x in 0..w {
                let v = (std::f64::consts::TAU * x as f64 / lx + phase).sin()
                    * (std::f64::consts::TAU * y as f64 / ly).sin();
                heights[y * w + x] = (3.0 * v) as f32;
            }
        }
        // Embossed text: glyph cells raised, then rounded by a blur (a blind stamp's soft edges).
        let mut emboss = vec![0.0f32; w * h];
        let word = "BRUSHCAM";
        let cell = ((w as f64 * 0.7) / (word.len() as f64 * 6.0)).clamp(3.0, 14.0) as usize;
        let x0 = w / 2 - (word.len() * 6 * cell) / 2;
        let y0 = h / 2 - 7 * cell / 2;
        for (k, c) in word.chars().enumerate() {
            let g = glyph(c);
            for (r, bits) in g.iter().enumerate() {
                for col in 0..5 {
                    if bits & (0x10 >> col) == 0 {
                        continue;
                    }
                    let (gx, gy) = (x0 + (k * 6 + col) * cell, y0 + r * cell);
                    for y in gy..(gy + cell).min(h) {
                        for x in gx..(gx + cell).min(w) {
                            emboss[y * w + x] = 2.5;
                        }
                    }
                }
            }
        }
        smooth(&mut emboss, w, h, (cell / 3).max(2));
        // Printed ink: bars and dots in a band above and below the text, dark and standing proud.
        let mut ink = vec![0.0f32; w * h];
        let bars = 6 + (w / 120);
        for _ in 0..bars {
            let bw = rng.gen_range(w / 30..w / 8).max(4);
            let bh = rng.gen_range(3..10usize.max(h / 40));
            let bx = rng.gen_range(0..w - bw);
            let top = rng.gen_bool(0.5);
            let by = if top {
                rng.gen_range(h / 12..(y0.saturating_sub(bh + 4)).max(h / 12 + 1))
            } else {
                rng.gen_range((y0 + 8 * cell).min(h - bh - 1)..h - bh)
            };
            for y in by..by + bh {
                for x in bx..bx + bw {
                    ink[y * w + x] = 1.0;
                }
            }
        }
        for _ in 0..(w * h / 6000).max(4) {
            let (cx, cy) = (rng.gen_range(0..w) as f64, rng.gen_range(0..h) as f64);
            let r: f64 = rng.gen_range(2.0..7.0);
            if (cy - (y0 as f64 + 3.5 * cell as f64)).abs() < 5.0 * cell as f64 {
                continue;
            }
            let ri = r.ceil() as i64;
            for dy in -ri..=ri {
                for dx in -ri..=ri {
                    let (x, y) = (cx as i64 + dx, cy as i64 + dy);
                    let inside = x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h;
                    if inside && ((dx * dx + dy * dy) as f64) <= r * r {
                        ink[y as usize * w + x as usize] = 1.0;
                    }
                }
            }
        }
        smooth(&mut ink, w, h, 1);
        // Fibres: short straight ridges of Gaussian cross-section, random orientation.
        let mut fibre = vec![0.0f32; w * h];
        for _ in 0..(w * h / 900).max(8) {
            let (fx, fy) = (rng.gen_range(0.0..w as f64), rng.gen_range(0.0..h as f64));
            let len: f64 = rng.gen_range(15.0..60.0);
            let a: f64 = rng.gen_range(0.0..std::f64::consts::PI);
            let (dx, dy) = (a.cos(), a.sin());
            let amp: f64 = rng.gen_range(0.25..0.55);
            let sigma = 1.3f64;
            let reach = (3.0 * sigma).ceil() as i64;
            let (xa, xb) = (
                fx.min(fx + dx * len) as i64 - reach,
                fx.max(fx + dx * len) as i64 + reach,
            );
            let (ya, yb) = (
                fy.min(fy + dy * len) as i64 - reach,
                fy.max(fy + dy * len) as i64 + reach,
            );
            for y in ya.max(0)..=yb.min(h as i64 - 1) {
                for x in xa.max(0)..=xb.min(w as i64 - 1) {
                    let (px, py) = (x as f64 - fx, y as f64 - fy);
                    let t = (px * dx + py * dy).clamp(0.0, len);
                    let (ex, ey) = (px - t * dx, py - t * dy);
                    let d2 = ex * ex + ey * ey;
                    let v = amp * (-d2 / (2.0 * sigma * sigma)).exp();
                    let f = &mut fibre[y as usize * w + x as usize];
                    *f = f.max(v as f32);
                }
            }
        }
        for i in 0..w * h {
            heights[i] += emboss[i] + 0.5 * ink[i] + fibre[i];
            albedo[i] = albedo[i] * (1.0 - 0.78 * ink[i]) + 0.06 * fibre[i];
        }
        ReliefSurface {
            normals: normals_of(&heights, w, h),
            width: w,
            height: h,
            heights,
            albedo,
        }
    }

    /// A surface from its heights (camera pixels) and albedo, row-major; fails on a size mismatch
    /// or a side under 2 texels.
    pub fn from_heights(
        width: u32,
        height: u32,
        heights: Vec<f32>,
        albedo: Vec<f32>,
    ) -> Result<ReliefSurface, SimError> {
        let (w, h) = (width as usize, height as usize);
        if w < 2 || h < 2 || heights.len() != w * h || albedo.len() != w * h {
            return Err(SimError::SurfaceSize { width, height });
        }
        let normals = normals_of(&heights, w, h);
        Ok(ReliefSurface {
            width: w,
            height: h,
            heights,
            albedo,
            normals,
        })
    }

    /// Texels (width, height) = world extent in camera pixels.
    pub fn size(&self) -> (u32, u32) {
        (self.width as u32, self.height as u32)
    }

    /// Centre of the sheet in world coordinates.
    pub fn world_centre(&self) -> (f64, f64) {
        (self.width as f64 / 2.0, self.height as f64 / 2.0)
    }

    pub fn heights(&self) -> &[f32] {
        &self.heights
    }

    pub fn albedo(&self) -> &[f32] {
        &self.albedo
    }

    pub fn normals(&self) -> &[[f32; 3]] {
        &self.normals
    }

    /// Bilinear albedo, height and (world-frame, renormalised) normal at world point `(wx, wy)`,
    /// clamped at the edges.
    pub fn sample(&self, wx: f64, wy: f64) -> (f32, f32, [f32; 3]) {
        let (u, v) = (wx - 0.5, wy - 0.5);
        let (x0, y0) = (u.floor(), v.floor());
        let (fx, fy) = ((u - x0) as f32, (v - y0) as f32);
        let cl = |a: f64, n: usize| (a.max(0.0) as usize).min(n - 1);
        let (xa, xb) = (cl(x0, self.width), cl(x0 + 1.0, self.width));
        let (ya, yb) = (cl(y0, self.height), cl(y0 + 1.0, self.height));
        let idx = [
            ya * self.width + xa,
            ya * self.width + xb,
            yb * self.width + xa,
            yb * self.width + xb,
        ];
        let wts = [
            (1.0 - fx) * (1.0 - fy),
            fx * (1.0 - fy),
            (1.0 - fx) * fy,
            fx * fy,
        ];
        let (mut a, mut hgt, mut n) = (0.0f32, 0.0f32, [0.0f32; 3]);
        for (&i, &k) in idx.iter().zip(&wts) {
            a += k * self.albedo[i];
            hgt += k * self.heights[i];
            for (nc, &v) in n.iter_mut().zip(&self.normals[i]) {
                *nc += k * v;
            }
        }
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt().max(1e-12);
        (a, hgt, [n[0] / len, n[1] / len, n[2] / len])
    }
}

/// Unit normals of a height field by central differences (one-sided at the edges).
fn normals_of(heights: &[f32], w: usize, h: usize) -> Vec<[f32; 3]> {
    let at = |x: usize, y: usize| heights[y * w + x] as f64;
    let mut normals = vec![[0.0f32, 0.0, 1.0]; w * h];
    for y in 0..h {
        for x in 0..w {
            let (xa, xb) = (x.saturating_sub(1), (x + 1).min(w - 1));
            let (ya, yb) = (y.saturating_sub(1), (y + 1).min(h - 1));
            let p = (at(xb, y) - at(xa, y)) / (xb - xa).max(1) as f64;
            let q = (at(x, yb) - at(x, ya)) / (yb - ya).max(1) as f64;
            let n = (p * p + q * q + 1.0).sqrt();
            normals[y * w + x] = [(-p / n) as f32, (-q / n) as f32, (1.0 / n) as f32];
        }
    }
    normals
}

/// Two passes of a box blur of radius `r` (close to a Gaussian of sigma `r * 0.8`), clamped edges.
fn smooth(plane: &mut [f32], w: usize, h: usize, r: usize) {
    let mut tmp = vec![0.0f32; plane.len()];
    for _ in 0..2 {
        for y in 0..h {
            for x in 0..w {
                let (a, b) = (x.saturating_sub(r), (x + r).min(w - 1));
                let s: f32 = plane[y * w + a..=y * w + b].iter().sum();
                tmp[y * w + x] = s / (b - a + 1) as f32;
            }
        }
        for y in 0..h {
            let (a, b) = (y.saturating_sub(r), (y + r).min(h - 1));
            for x in 0..w {
                let s: f32 = (a..=b).map(|yy| tmp[yy * w + x]).sum();
                plane[y * w + x] = s / (b - a + 1) as f32;
            }
        }
    }
}

/// The equivalent point source of each light (N, E, S, W, ring) in frame pixel coordinates
/// `(x, y, z)` (z towards the camera, the sheet at z = 0): the centroid of its LEDs in the
/// geometry of `SensorModel::segment_patterns` (square segments 1.25 half-heights beyond the
/// frame's edge centres at 1.5 half-heights up; the ring centred, 3 half-heights up).
pub fn segment_sources(width: u32, height: u32) -> [[f64; 3]; 5] {
    let c = frame_centre(width, height);
    let (hw, hh) = (width as f64 / 2.0, height as f64 / 2.0);
    let z = 1.5 * hh;
    [
        [c.x, c.y - 1.25 * hh, z],
        [c.x + hw + 0.25 * hh, c.y, z],
        [c.x, c.y + 1.25 * hh, z],
        [c.x - hw - 0.25 * hh, c.y, z],
        [c.x, c.y, 3.0 * hh],
    ]
}

/// Renders a [`ReliefSurface`] for one camera through the simulator's sensor chain (see the
/// module doc for the light model). Frame `k` gets noise stream `k` of the seed.
pub struct ReliefRenderer {
    surface: Arc<ReliefSurface>,
    camera: CameraModel,
    sensor: SensorModel,
    seed: u64,
    frame_index: u64,
    patterns: [Vec<f32>; 5],
    sources: [[f64; 3]; 5],
}

impl ReliefRenderer {
    pub fn new(
        surface: Arc<ReliefSurface>,
        camera: CameraModel,
        sensor: SensorModel,
        seed: u64,
    ) -> ReliefRenderer {
        let patterns = sensor.segment_patterns(camera.width, camera.height);
        let sources = segment_sources(camera.width, camera.height);
        ReliefRenderer {
            surface,
            camera,
            sensor,
            seed,
            frame_index: 0,
            patterns,
            sources,
        }
    }

    pub fn camera(&self) -> &CameraModel {
        &self.camera
    }

    pub fn surface(&self) -> &Arc<ReliefSurface> {
        &self.surface
    }

    pub fn set_frame_index(&mut self, index: u64) {
        self.frame_index = index;
    }

    /// The true per-segment irradiance patterns on a flat sheet (N, E, S, W, ring; level 1).
    pub fn patterns(&self) -> &[Vec<f32>; 5] {
        &self.patterns
    }

    /// The equivalent point sources (see [`segment_sources`]).
    pub fn sources(&self) -> [[f64; 3]; 5] {
        self.sources
    }

    /// What the frame at `pose` sees: albedo, normals (frame coordinates) and heights.
    pub fn truth(&self, pose: Pose) -> ReliefTruth {
        let (w, h) = (self.camera.width, self.camera.height);
        let n = (w * h) as usize;
        let mut t = ReliefTruth {
            width: w,
            height: h,
            albedo: Vec::with_capacity(n),
            normals: Vec::with_capacity(n),
            heights: Vec::with_capacity(n),
        };
        let (s, c) = pose.theta.sin_cos();
        for y in 0..h {
            for x in 0..w {
                let (wx, wy) = pose.pixel_to_world(x as f64, y as f64, w, h);
                let (a, hg, nw) = self.surface.sample(wx, wy);
                t.albedo.push(a);
                t.heights.push(hg);
                t.normals.push(to_frame(nw, s as f32, c as f32));
            }
        }
        t
    }

    /// The next frame at `pose` under `lights`, in the camera's format.
    pub fn render(&mut self, pose: Pose, settings: &SensorSettings, lights: &LightLevels) -> Frame {
        let (w, h) = (self.camera.width, self.camera.height);
        let n = (w * h) as usize;
        let levels = [
            lights.north,
            lights.east,
            lights.south,
            lights.west,
            lights.ring,
        ]
        .map(|v| v.clamp(0.0, 1.0));
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(self.frame_index);
        let index = self.frame_index;
        self.frame_index += 1;
        let (s, c) = pose.theta.sin_cos();
        // Linear RGB sensor output (DN after gamma, before quantisation).
        let mut rgb = [vec![0.0f32; n], vec![0.0f32; n], vec![0.0f32; n]];
        let bayer = match self.camera.format {
            PixelFormat::Bayer8(p) => Some(p),
            _ => None,
        };
        let exposure_rate = self.sensor.electrons_per_s * settings.exposure_s;
        let read2 = self.sensor.read_noise_e * self.sensor.read_noise_e;
        for y in 0..h {
            for x in 0..w {
                let i = (y * w + x) as usize;
                let (wx, wy) = pose.pixel_to_world(x as f64, y as f64, w, h);
                let (a, _, nw) = self.surface.sample(wx, wy);
                let nf = to_frame(nw, s as f32, c as f32);
                let (mut flat, mut shaded) = (0.0f64, 0.0f64);
                for ((&level, pattern), src) in levels.iter().zip(&self.patterns).zip(&self.sources)
                {
                    if level <= 0.0 {
                        continue;
                    }
                    let e = pattern[i] as f64 * level;
                    let l = [src[0] - x as f64, src[1] - y as f64, src[2]];
                    let len = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
                    let ndotl =
                        (nf[0] as f64 * l[0] + nf[1] as f64 * l[1] + nf[2] as f64 * l[2]) / len;
                    flat += e;
                    shaded += e * ndotl.max(0.0) / (l[2] / len);
                }
                let channels: &[usize] = match bayer {
                    Some(p) => &[crate::imaging::channel_index(p.channel_at(x, y))][..],
                    None => &[0, 1, 2][..],
                };
                for &ch in channels {
                    let field = if flat > 0.0 {
                        shaded * flat.powf(self.sensor.tint[ch])
                    } else {
                        0.0
                    };
                    let rate = self.sensor.channel_sensitivity[ch] * exposure_rate;
                    let e = a as f64 * field * rate;
                    let z: f64 = rng.sample(StandardNormal);
                    let noisy = (e + z * (e + read2).sqrt()).max(0.0);
                    // The noisy electron count through the rest of the chain.
                    let rho = if rate > 0.0 { noisy / rate } else { 0.0 };
                    rgb[ch][i] = self.sensor.expected_dn(ch, rho, 1.0, settings) as f32;
                }
            }
        }
        let q = |v: f32| (v + 0.5).clamp(0.0, 255.0) as u8;
        let format = self.camera.format;
        let mut data = vec![0u8; format.buffer_len(w, h)];
        match format {
            PixelFormat::Bayer8(p) => {
                for y in 0..h {
                    for x in 0..w {
                        let i = (y * w + x) as usize;
                        let ch = crate::imaging::channel_index(p.channel_at(x, y));
                        data[i] = q(rgb[ch][i]);
                    }
                }
            }
            PixelFormat::Gray8 => {
                for (i, o) in data.iter_mut().enumerate() {
                    *o = q((rgb[0][i] + rgb[1][i] + rgb[2][i]) / 3.0);
                }
            }
            PixelFormat::Rgb8 => {
                for (i, px) in data.chunks_exact_mut(3).enumerate() {
                    for ch in 0..3 {
                        px[ch] = q(rgb[ch][i]);
                    }
                }
            }
            PixelFormat::Yuv420p => {
                let mut packed = vec![0u8; 3 * n];
                for (i, px) in packed.chunks_exact_mut(3).enumerate() {
                    for ch in 0..3 {
                        px[ch] = q(rgb[ch][i]);
                    }
                }
                if let Err(e) = crate::imaging::rgb_to_yuv420p(&packed, w, h, &mut data) {
                    tracing::error!(error = %e, "YUV420P conversion of a relief frame");
                }
            }
        }
        Frame {
            format,
            width: w,
            height: h,
            sequence: index,
            timestamp: Duration::from_secs_f64(index as f64 / self.camera.fps),
            data,
        }
    }
}

/// A world-frame normal seen from a camera rotated by theta (`sin`, `cos`): `R(-theta) n`.
fn to_frame(n: [f32; 3], s: f32, c: f32) -> [f32; 3] {
    [c * n[0] + s * n[1], -s * n[0] + c * n[1], n[2]]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small_camera() -> CameraModel {
        CameraModel {
            name: "relief-test".into(),
            width: 96,
            height: 72,
            format: PixelFormat::Gray8,
            px_per_mm: 18.0,
            fps: 30.0,
            lens: None,
        }
    }

    #[test]
    fn flat_sheet_renders_as_the_flat_field_and_tilt_favours_the_facing_segment() {
        let (w, h) = (200u32, 160u32);
        let flat = Arc::new(
            ReliefSurface::from_heights(
                w,
                h,
                vec![0.0; (w * h) as usize],
                vec![0.8; (w * h) as usize],
            )
            .unwrap(),
        );
        let settings = SensorSettings::default();
        let mut r = ReliefRenderer::new(flat, small_camera(), SensorModel::default(), 1);
        let pose = Pose::new(100.0, 80.0, 0.0);
        let f = r.render(pose, &settings, &LightLevels::all(0.0));
        assert!(f.data.iter().all(|&v| v <= 1), "dark without light");
        // A slope rising to the east (normal tilted west) is lit more by the west segment.
        let tilt: Vec<f32> = (0..(w * h) as usize)
            .map(|i| 0.3 * (i as u32 % w) as f32)
            .collect();
        let tilted =
            Arc::new(ReliefSurface::from_heights(w, h, tilt, vec![0.8; (w * h) as usize]).unwrap());
        let mut r = ReliefRenderer::new(tilted, small_camera(), SensorModel::default(), 1);
        let mean = |f: &Frame| f.data.iter().map(|&v| v as f64).sum::<f64>() / f.data.len() as f64;
        let east = mean(&r.render(
            pose,
            &settings,
            &LightLevels {
                east: 1.0,
                ..LightLevels::OFF
            },
        ));
        let west = mean(&r.render(
            pose,
            &settings,
            &LightLevels {
                west: 1.0,
                ..LightLevels::OFF
            },
        ));
        // Measured: west 26.5, east 16.6 DN (the two patterns have equal means on a flat sheet).
        assert!(west > 1.4 * east, "west {west} east {east}");
        let t = r.truth(pose);
        let nx = t.normals[(36 * 96 + 48) as usize][0];
        assert!((nx + 0.3 / 1.09f32.sqrt()).abs() < 1e-3, "normal x {nx}");
    }

    #[test]
    fn paper_sheet_is_deterministic_and_has_each_feature() {
        let a = ReliefSurface::paper_sheet(400, 300, 5);
        let b = ReliefSurface::paper_sheet(400, 300, 5);
        assert_eq!(a.heights(), b.heights());
        let hs = a.heights();
        // The embossing's edges are the only steep steps (cockle and fibres rise under 0.5 px
        // over 3 px): measured 1.6 px.
        let step = (0..300 * 397)
            .map(|i| (hs[(i / 397) * 400 + i % 397 + 3] - hs[(i / 397) * 400 + i % 397]).abs())
            .fold(0.0f32, f32::max);
        assert!(step > 1.0, "embossed step {step}");
        let min_albedo = a.albedo().iter().cloned().fold(f32::MAX, f32::min);
        let max_albedo = a.albedo().iter().cloned().fold(f32::MIN, f32::max);
        assert!(min_albedo < 0.3, "ink is dark: {min_albedo}");
        assert!(
            max_albedo > 0.83,
            "fibres are brighter than the paper: {max_albedo}"
        );
        assert!(a
            .normals()
            .iter()
            .all(|n| (n[0] * n[0] + n[1] * n[1] + n[2] * n[2] - 1.0).abs() < 1e-4));
    }
}
