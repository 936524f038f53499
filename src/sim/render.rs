//! The renderer: what the simulated camera sees of the surface at a rigid pose, through the lens,
//! under the light, through the sensor, in the camera's output format.
//!
//! A render is two passes over reused buffers: sampling the surface's reflectance at every output
//! pixel (only the Bayer site's own channel for raw cameras), then the sensor chain of
//! [`super::sensor`] with seeded noise. Nothing is allocated per frame except the returned
//! [`Frame`] of [`Renderer::render`]; [`Renderer::render_into`] reuses the caller's frame.

use std::sync::Arc;
use std::time::Duration;

use super::camera::CameraModel;
use super::focus::FocusField;
use super::sensor::{apply_gamma, channel_index, gain_linear, wb, IlluminationField};
use super::sensor::{LightLevels, SensorModel, SensorSettings};
use super::surface::Surface;
use crate::geometry::{frame_centre, wrap_angle, Pose};
use crate::imaging::{Frame, PixelFormat};

/// Three float planes (R, G, B) of a camera-sized image.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearRgb {
    pub width: u32,
    pub height: u32,
    pub planes: [Vec<f32>; 3],
}

/// Renders frames of one surface for one camera. Deterministic: frame `k` of a renderer built with
/// seed `s` always gets the same noise (see [`Renderer::set_frame_index`]).
pub struct Renderer {
    surface: Arc<Surface>,
    camera: CameraModel,
    sensor: SensorModel,
    seed: u64,
    frame_index: u64,
    /// Unit patterns of N, E, S, W and ring, vignetting folded in.
    patterns: [Vec<f32>; 5],
    /// The combined field for the last light levels.
    field: Option<(LightLevels, IlluminationField)>,
    /// Electrons per second per unit reflectance at each pixel for its Bayer channel.
    site_rate: Vec<f32>,
    /// Ideal (undistorted) pixel coordinates of every output pixel, when the camera has a lens model.
    ideal: Option<Vec<[f64; 2]>>,
    /// Reflectance scratch: one plane for Bayer, three for colour formats.
    refl: [Vec<f32>; 3],
    /// Standard-normal quantiles at (i + 0.5) / 65536: a table lookup per noise sample.
    normals: Vec<f32>,
    gamma_lut: GammaLut,
    /// Packed RGB8 scratch for the YUV420P conversion.
    rgb8: Vec<u8>,
    /// One row of standard-normal noise samples.
    noise_row: Vec<f32>,
    /// The sensor's 8-bit output per channel (colour formats), before packing.
    out8: [Vec<u8>; 3],
    /// Defocus blur radius in camera pixels (0: in focus): a scanner lifted off the surface.
    defocus_px: f64,
    /// The lens' focus and the head's tilt: a blur varying across the frame (the focus view).
    focus: FocusField,
    focus_sat: Vec<f64>,
    focus_tmp: Vec<f32>,
    /// What `refl` holds (plane 0 of a Bayer camera, all three of a colour one) when it is a
    /// sampling still valid: the sub-poses and focus it was sampled with. A scanner at rest (the console idle on its desk) is sampled once and
    /// only the sensor and its noise are rendered per frame: the sampling is most of a frame's
    /// cost, and the output is the same bits as sampling it again.
    sampled: Option<(Vec<Pose>, FocusField)>,
    /// The electrons of the resting scanner's sampling (see `sampled`).
    electrons: Option<ElectronCache>,
}

/// Mean electrons per pixel for one sampling, light and shutter time (`key`: the shutter time's
/// bits and the light levels). Only the mean: the frame is memory-bound, and reading a second
/// plane of noise deviations costs more than taking the square root again.
struct ElectronCache {
    key: (u64, LightLevels),
    e: Vec<f32>,
}

impl Renderer {
    pub fn new(surface: Arc<Surface>, camera: CameraModel, sensor: SensorModel, seed: u64) -> Self {
        let patterns = sensor.segment_patterns(camera.width, camera.height);
        let ideal = camera.lens.map(|lens| {
            let mut map = Vec::with_capacity((camera.width * camera.height) as usize);
            for y in 0..camera.height {
                for x in 0..camera.width {
                    let (u, v) = lens.undistort_pixel(x as f64, y as f64);
                    map.push([u, v]);
                }
            }
            map
        });
        let n = (camera.width * camera.height) as usize;
        Renderer {
            surface,
            camera,
            sensor,
            seed,
            frame_index: 0,
            patterns,
            field: None,
            site_rate: vec![0.0; n],
            ideal,
            refl: [vec![0.0; n], Vec::new(), Vec::new()],
            normals: half_normal_table(),
            gamma_lut: GammaLut::new(1.0),
            rgb8: Vec::new(),
            noise_row: Vec::new(),
            out8: Default::default(),
            defocus_px: 0.0,
            focus: FocusField::SHARP,
            focus_sat: Vec::new(),
            focus_tmp: Vec::new(),
            sampled: None,
            electrons: None,
        }
    }

    /// Sets the lens' focus and tilt for the following renders ([`FocusField::SHARP`], the
    /// default, changes nothing).
    pub fn set_focus_field(&mut self, focus: FocusField) {
        self.focus = focus;
    }

    pub fn focus_field(&self) -> FocusField {
        self.focus
    }

    /// Applies the focus field to sampled reflectance planes (`stride` 2 for Bayer sites).
    fn blur_focus(&mut self, plane: &mut [f32], stride: usize) {
        let size = (self.camera.width, self.camera.height);
        self.focus.apply(
            plane,
            size,
            stride,
            &mut self.focus_sat,
            &mut self.focus_tmp,
        );
    }

    /// Sets the defocus blur radius (camera pixels) of the following renders: a uniform disk, as
    /// a lens sees the surface when the scanner is lifted off it. 0 (the default) is in focus.
    pub fn set_defocus(&mut self, radius_px: f64) {
        self.defocus_px = if radius_px.is_finite() {
            radius_px.max(0.0)
        } else {
            0.0
        };
    }

    pub fn camera(&self) -> &CameraModel {
        &self.camera
    }

    pub fn sensor(&self) -> &SensorModel {
        &self.sensor
    }

    pub fn surface(&self) -> &Arc<Surface> {
        &self.surface
    }

    /// Index the next render gets (its noise stream, sequence number and timestamp).
    pub fn frame_index(&self) -> u64 {
        self.frame_index
    }

    pub fn set_frame_index(&mut self, index: u64) {
        self.frame_index = index;
    }

    /// The true illumination field at these light levels (light pattern x vignetting x tint).
    pub fn illumination_field(&mut self, lights: &LightLevels) -> &IlluminationField {
        self.update_field(lights);
        match &self.field {
            Some((_, f)) => f,
            None => unreachable!("update_field always sets the field"),
        }
    }

    /// Renders the next frame in the camera's format. `previous` is the pose of the frame before,
    /// for motion blur along the motion during the exposure.
    pub fn render(
        &mut self,
        pose: Pose,
        previous: Option<Pose>,
        settings: &SensorSettings,
        lights: &LightLevels,
    ) -> Frame {
        let mut frame = Frame {
            format: self.camera.format,
            width: self.camera.width,
            height: self.camera.height,
            sequence: 0,
            timestamp: Duration::ZERO,
            data: Vec::new(),
        };
        self.render_into(pose, previous, settings, lights, &mut frame);
        frame
    }

    /// As [`Renderer::render`], into an existing frame whose buffer is reused.
    pub fn render_into(
        &mut self,
        pose: Pose,
        previous: Option<Pose>,
        settings: &SensorSettings,
        lights: &LightLevels,
        frame: &mut Frame,
    ) {
        self.update_field(lights);
        if self.gamma_lut.gamma != settings.gamma {
            self.gamma_lut = GammaLut::new(settings.gamma);
        }
        let (w, h) = (self.camera.width, self.camera.height);
        let n = (w * h) as usize;
        let format = self.camera.format;
        frame.format = format;
        frame.width = w;
        frame.height = h;
        frame.sequence = self.frame_index;
        frame.timestamp = Duration::from_secs_f64(self.frame_index as f64 / self.camera.fps);
        frame.data.resize(format.buffer_len(w, h), 0);
        let frame_index = self.frame_index;
        self.frame_index += 1;
        let subposes = self.blur_poses(pose, previous, settings.exposure_s);
        match format {
            PixelFormat::Bayer8(pattern) => {
                let mut refl = std::mem::take(&mut self.refl[0]);
                let key = (subposes, self.focus);
                let resting = self.sampled.as_ref() == Some(&key);
                if !resting {
                    self.sample_bayer(&key.0, pattern, &mut refl);
                    self.blur_focus(&mut refl, 2);
                    self.sampled = Some(key);
                    self.electrons = None;
                }
                let chain = Chain::new(&self.sensor, settings);
                let mut noise = NoiseSource::new(&self.normals, self.seed, frame_index);
                let w = w as usize;
                self.noise_row.resize(w, 0.0);
                // At rest, each pixel's mean electrons and their noise's standard deviation stay
                // until the light or the shutter changes: computed once, then only the noise
                // and the rest of the chain per frame (the same operations on the same values,
                // so the same bits).
                let ekey = (settings.exposure_s.to_bits(), *lights);
                let cache = if resting {
                    let mut cache = self.electrons.take().filter(|c| c.key == ekey);
                    cache.get_or_insert_with(|| {
                        let mut e = vec![0.0; n];
                        chain.electrons((&refl, &self.site_rate, chain.exposure), &mut e);
                        ElectronCache { key: ekey, e }
                    });
                    cache
                } else {
                    None
                };
                for y in 0..h as usize {
                    let row = y * w..(y + 1) * w;
                    let src = match &cache {
                        Some(c) => Electrons::Cached(&c.e[row.clone()]),
                        None => Electrons::Sampled(
                            &refl[row.clone()],
                            &self.site_rate[row.clone()],
                            chain.exposure,
                        ),
                    };
                    chain.row(
                        &self.gamma_lut,
                        noise.next_row(),
                        src,
                        chain.row_gains(pattern, y),
                        &mut self.noise_row,
                        &mut frame.data[row],
                    );
                }
                self.electrons = cache;
                self.refl[0] = refl;
            }
            PixelFormat::Gray8 | PixelFormat::Rgb8 | PixelFormat::Yuv420p => {
                // As for Bayer frames, a resting scanner's sampling is kept (the sensor output
                // goes to `out8`, so the planes survive the frame): on the webcam's lens map the
                // sampling is most of a frame.
                let mut refl = std::mem::take(&mut self.refl);
                let key = (subposes, self.focus);
                if self.sampled.as_ref() != Some(&key) {
                    self.sample_rgb(&key.0, &mut refl);
                    for p in refl.iter_mut() {
                        self.blur_focus(p, 1);
                    }
                    self.sampled = Some(key);
                }
                let chain = Chain::new(&self.sensor, settings);
                let mut noise = NoiseSource::new(&self.normals, self.seed, frame_index);
                let field = match &self.field {
                    Some((_, f)) => f,
                    None => unreachable!("update_field always sets the field"),
                };
                let wu = w as usize;
                self.noise_row.resize(wu, 0.0);
                let mut out8 = std::mem::take(&mut self.out8);
                for (c, (plane, o)) in refl.iter().zip(out8.iter_mut()).enumerate() {
                    o.resize(n, 0);
                    let rate = (self.sensor.channel_sensitivity[c] * self.sensor.electrons_per_s)
                        as f32
                        * chain.exposure;
                    let gain = chain.dn_gain[c];
                    let rows = plane.chunks_exact(wu).zip(field.planes[c].chunks_exact(wu));
                    for ((r, f), o) in rows.zip(o.chunks_exact_mut(wu)) {
                        chain.row(
                            &self.gamma_lut,
                            noise.next_row(),
                            Electrons::Sampled(r, f, rate),
                            [gain, gain],
                            &mut self.noise_row,
                            o,
                        );
                    }
                }
                match format {
                    PixelFormat::Rgb8 => {
                        for (i, px) in frame.data.chunks_exact_mut(3).enumerate() {
                            px[0] = out8[0][i];
                            px[1] = out8[1][i];
                            px[2] = out8[2][i];
                        }
                    }
                    PixelFormat::Gray8 => {
                        for (i, o) in frame.data.iter_mut().enumerate() {
                            let s = out8[0][i] as f32 + out8[1][i] as f32 + out8[2][i] as f32;
                            *o = (s / 3.0 + 0.5) as u8;
                        }
                    }
                    _ => {
                        // Video-range BT.601, the imaging pipeline's (and the webcams') default.
                        self.rgb8.resize(3 * n, 0);
                        for (i, px) in self.rgb8.chunks_exact_mut(3).enumerate() {
                            px[0] = out8[0][i];
                            px[1] = out8[1][i];
                            px[2] = out8[2][i];
                        }
                        if let Err(e) =
                            crate::imaging::rgb_to_yuv420p(&self.rgb8, w, h, &mut frame.data)
                        {
                            tracing::error!(error = %e, "YUV420P conversion of a simulated frame");
                        }
                    }
                }
                self.out8 = out8;
                self.refl = refl;
            }
        }
    }

    /// Surface reflectance (0..=1) seen at every output pixel, all three channels, no light, no
    /// sensor, no noise: the geometric truth of a render.
    pub fn sample_reflectance(
        &mut self,
        pose: Pose,
        previous: Option<Pose>,
        exposure_s: f64,
    ) -> LinearRgb {
        let n = (self.camera.width * self.camera.height) as usize;
        let mut planes = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
        let subposes = self.blur_poses(pose, previous, exposure_s);
        self.sample_rgb(&subposes, &mut planes);
        for p in planes.iter_mut() {
            self.blur_focus(p, 1);
        }
        LinearRgb {
            width: self.camera.width,
            height: self.camera.height,
            planes,
        }
    }

    /// Noise-free expected output in digital numbers (after gamma, before rounding) of all three
    /// channels: what an average of infinitely many frames at this pose would show.
    pub fn render_rgb_linear(
        &mut self,
        pose: Pose,
        previous: Option<Pose>,
        settings: &SensorSettings,
        lights: &LightLevels,
    ) -> LinearRgb {
        let mut img = self.sample_reflectance(pose, previous, settings.exposure_s);
        self.update_field(lights);
        let field = match &self.field {
            Some((_, f)) => f,
            None => unreachable!("update_field always sets the field"),
        };
        for c in 0..3 {
            for (i, v) in img.planes[c].iter_mut().enumerate() {
                *v = self
                    .sensor
                    .expected_dn(c, *v as f64, field.planes[c][i] as f64, settings)
                    as f32;
            }
        }
        img
    }

    fn update_field(&mut self, lights: &LightLevels) {
        if matches!(&self.field, Some((l, _)) if l == lights) {
            return;
        }
        let (w, h) = (self.camera.width, self.camera.height);
        let field = self.sensor.combine(w, h, &self.patterns, lights);
        if let PixelFormat::Bayer8(pattern) = self.camera.format {
            let rates = self
                .sensor
                .channel_sensitivity
                .map(|s| (s * self.sensor.electrons_per_s) as f32);
            for y in 0..h {
                for x in 0..w {
                    let c = channel_index(pattern.channel_at(x, y));
                    let i = (y * w + x) as usize;
                    self.site_rate[i] = field.planes[c][i] * rates[c];
                }
            }
        }
        self.field = Some((*lights, field));
    }

    /// Poses sampled across the exposure: the pose is mid-exposure, the motion during it is the
    /// frame-to-frame motion times `exposure * fps`. One pose when the blur is under 0.25 px (a box
    /// that short changes nothing the 8-bit output can show), otherwise one every half pixel.
    fn blur_poses(&self, pose: Pose, previous: Option<Pose>, exposure_s: f64) -> Vec<Pose> {
        if self.defocus_px >= 0.25 {
            return defocus_poses(pose, self.defocus_px);
        }
        let Some(prev) = previous else {
            return vec![pose];
        };
        let frac = (exposure_s * self.camera.fps).clamp(0.0, 1.0);
        let (dx, dy) = (pose.x - prev.x, pose.y - prev.y);
        let dth = wrap_angle(pose.theta - prev.theta);
        let half_diag =
            0.5 * ((self.camera.width as f64).powi(2) + (self.camera.height as f64).powi(2)).sqrt();
        let blur = frac * ((dx * dx + dy * dy).sqrt() + dth.abs() * half_diag);
        if blur < 0.25 {
            return vec![pose];
        }
        let k = ((blur / 0.5).ceil() as usize).clamp(2, 32);
        (0..k)
            .map(|i| {
                let f = ((i as f64 + 0.5) / k as f64 - 0.5) * frac;
                Pose::new(pose.x + dx * f, pose.y + dy * f, pose.theta + dth * f)
            })
            .collect()
    }

    /// Texel-coordinate affine map of each pose: `u = a[0] + a[1] px + a[2] py`, same for `v` in b.
    fn affines(&self, poses: &[Pose]) -> Vec<([f64; 3], [f64; 3])> {
        let c = frame_centre(self.camera.width, self.camera.height);
        let ((ax, bx), (ay, by)) = self.surface.texel_map();
        poses
            .iter()
            .map(|p| {
                let (s, co) = p.theta.sin_cos();
                // W = R (p - c) + t
                let wx0 = -co * c.x + s * c.y + p.x;
                let wy0 = -s * c.x - co * c.y + p.y;
                (
                    [wx0 * ax + bx, co * ax, -s * ax],
                    [wy0 * ay + by, s * ay, co * ay],
                )
            })
            .collect()
    }

    fn sample_bayer(
        &self,
        poses: &[Pose],
        pattern: crate::imaging::BayerPattern,
        out: &mut Vec<f32>,
    ) {
        let (w, h) = (self.camera.width as usize, self.camera.height as usize);
        out.resize(w * h, 0.0);
        let affines = self.affines(poses);
        let inv_k = 1.0 / affines.len() as f32;
        let surface = &*self.surface;
        for y in 0..h {
            let cs = [
                channel_index(pattern.channel_at(0, y as u32)),
                channel_index(pattern.channel_at(1, y as u32)),
            ];
            let row = &mut out[y * w..(y + 1) * w];
            row.fill(0.0);
            match &self.ideal {
                None => {
                    // Each pose is a straight line of texel coordinates per row and Bayer phase.
                    for (a, b) in &affines {
                        let (u0, v0) = (a[0] + a[2] * y as f64, b[0] + b[2] * y as f64);
                        for (phase, &channel) in cs.iter().enumerate() {
                            let p = phase as f64;
                            surface.accumulate_line(
                                channel,
                                (u0 + a[1] * p, v0 + b[1] * p),
                                (2.0 * a[1], 2.0 * b[1]),
                                inv_k,
                                row,
                                phase,
                                2,
                            );
                        }
                    }
                }
                Some(map) => {
                    let points = &map[y * w..(y + 1) * w];
                    for (a, b) in &affines {
                        for (phase, &channel) in cs.iter().enumerate() {
                            surface.accumulate_points(
                                channel,
                                (a, b),
                                points,
                                inv_k,
                                row,
                                phase,
                                2,
                            );
                        }
                    }
                }
            }
        }
    }

    fn sample_rgb(&self, poses: &[Pose], out: &mut [Vec<f32>; 3]) {
        let (w, h) = (self.camera.width as usize, self.camera.height as usize);
        let affines = self.affines(poses);
        let inv_k = 1.0 / affines.len() as f32;
        let surface = &*self.surface;
        for (c, plane) in out.iter_mut().enumerate() {
            plane.resize(w * h, 0.0);
            for y in 0..h {
                let row = &mut plane[y * w..(y + 1) * w];
                row.fill(0.0);
                match &self.ideal {
                    None => {
                        for (a, b) in &affines {
                            surface.accumulate_line(
                                c,
                                (a[0] + a[2] * y as f64, b[0] + b[2] * y as f64),
                                (a[1], b[1]),
                                inv_k,
                                row,
                                0,
                                1,
                            );
                        }
                    }
                    Some(map) => {
                        let points = &map[y * w..(y + 1) * w];
                        for (a, b) in &affines {
                            surface.accumulate_points(c, (a, b), points, inv_k, row, 0, 1);
                        }
                    }
                }
            }
        }
    }
}

/// The chain's constants in AVX2 lanes, for [`Chain::finish8`].
#[cfg(target_arch = "x86_64")]
struct Lanes {
    zero: std::arch::x86_64::__m256,
    read2: std::arch::x86_64::__m256,
    knee: std::arch::x86_64::__m256,
    /// The two gains of a Bayer row, alternating.
    gain: std::arch::x86_64::__m256,
    bright: std::arch::x86_64::__m256,
    half: std::arch::x86_64::__m256,
    top: std::arch::x86_64::__m256,
}

#[cfg(target_arch = "x86_64")]
impl Lanes {
    #[target_feature(enable = "avx2")]
    fn new(chain: &Chain, gains: [f32; 2]) -> Lanes {
        use std::arch::x86_64::*;
        Lanes {
            zero: _mm256_setzero_ps(),
            read2: _mm256_set1_ps(chain.read2),
            knee: _mm256_set1_ps(chain.knee),
            gain: _mm256_setr_ps(
                gains[0], gains[1], gains[0], gains[1], gains[0], gains[1], gains[0], gains[1],
            ),
            bright: _mm256_set1_ps(chain.brightness),
            half: _mm256_set1_ps(0.5),
            top: _mm256_set1_ps(255.0),
        }
    }
}

/// The per-frame constants of the sensor chain.
struct Chain {
    exposure: f32,
    knee: f32,
    room: f32,
    read2: f32,
    /// DN per electron per channel: conversion x gain x white balance.
    dn_gain: [f32; 3],
    brightness: f32,
}

impl Chain {
    fn new(sensor: &SensorModel, s: &SensorSettings) -> Self {
        let g = sensor.dn_per_e * gain_linear(s.gain_db);
        Chain {
            exposure: s.exposure_s as f32,
            knee: sensor.linear_limit_e() as f32,
            room: (sensor.full_well_e - sensor.linear_limit_e()) as f32,
            read2: (sensor.read_noise_e * sensor.read_noise_e) as f32,
            dn_gain: [0, 1, 2].map(|c| (g * wb(c, s)) as f32),
            brightness: s.brightness as f32,
        }
    }

    /// Digital number (before gamma) from mean electrons `e` and a standard-normal sample.
    #[inline]
    fn dn(&self, e: f32, dn_gain: f32, normal: f32) -> f32 {
        let e = e.max(0.0);
        let well = self.bend(e + (e + self.read2).sqrt() * normal);
        well * dn_gain + self.brightness
    }

    /// The soft knee: electrons in the well above the linear limit approach full well.
    #[inline]
    fn bend(&self, well: f32) -> f32 {
        if well > self.knee {
            self.knee + self.room * (1.0 - (-(well - self.knee) / self.room).exp())
        } else {
            well
        }
    }

    /// One row of sensor output, its noise drawn as it is used: `out[x] = quantise(dn(e[x],
    /// gains[x % 2], z[x]))` with `e` the row's mean electrons ([`Electrons`]) and `z` sample `x`
    /// of the noise row `noise` ([`NoiseSource::next_row`]; [`fill_noise_scalar`] defines it). Bit-identical to that per-pixel expression (the same operations in the same order);
    /// with AVX2 sixteen pixels a step, hashing, table reads and the chain in one pass, so the
    /// noise never goes through memory. `scratch` (a row long) holds the noise of a tail.
    fn row(
        &self,
        lut: &GammaLut,
        noise: NoiseRow<'_>,
        src: Electrons<'_>,
        gains: [f32; 2],
        scratch: &mut [f32],
        out: &mut [u8],
    ) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2 (checked just above).
                unsafe { self.row_avx2(lut, noise, src, gains, scratch, out) };
                return;
            }
        }
        self.row_scalar(lut, noise, src, gains, scratch, out, 0);
    }

    /// The DN gains of row `y`'s even and odd pixels (their Bayer channels').
    fn row_gains(&self, pattern: crate::imaging::BayerPattern, y: usize) -> [f32; 2] {
        [
            self.dn_gain[channel_index(pattern.channel_at(0, y as u32))],
            self.dn_gain[channel_index(pattern.channel_at(1, y as u32))],
        ]
    }

    /// Mean electrons `e = max(a b c, 0)`, as [`Chain::dn`] computes them.
    fn electrons(&self, (a, b, c): (&[f32], &[f32], f32), e: &mut [f32]) {
        for ((e, &a), &b) in e.iter_mut().zip(a).zip(b) {
            *e = (a * b * c).max(0.0);
        }
    }

    /// The reference definition of [`Chain::row`], from pixel `from` to the end of the row.
    #[allow(clippy::too_many_arguments)]
    fn row_scalar(
        &self,
        lut: &GammaLut,
        noise: NoiseRow<'_>,
        src: Electrons<'_>,
        gains: [f32; 2],
        scratch: &mut [f32],
        out: &mut [u8],
        from: usize,
    ) {
        let n = out.len().min(scratch.len());
        fill_noise_scalar(noise.table, noise.key, &mut scratch[..n], from);
        for x in from..n {
            // `Chain::dn` clamps at 0 again: a no-op on cached electrons (already clamped).
            let e = match src {
                Electrons::Cached(e) => e[x],
                Electrons::Sampled(a, b, c) => a[x] * b[x] * c,
            };
            out[x] = lut.quantise(self.dn(e, gains[x & 1], scratch[x]));
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn row_avx2(
        &self,
        lut: &GammaLut,
        noise: NoiseRow<'_>,
        src: Electrons<'_>,
        gains: [f32; 2],
        scratch: &mut [f32],
        out: &mut [u8],
    ) {
        use std::arch::x86_64::*;
        // As an array of 2^15 entries, every 15-bit index is in bounds without a check.
        let Ok(table15) = <&[f32; 1 << 15]>::try_from(noise.table) else {
            return self.row_scalar(lut, noise, src, gains, scratch, out, 0);
        };
        let k = Lanes::new(self, gains);
        let hash = NoiseLanes::new(noise.key);
        // One loop per source, over whole blocks of sixteen (no bounds checks inside).
        let mut x = 0;
        match src {
            Electrons::Cached(e) => {
                for (o16, e16) in out.chunks_exact_mut(16).zip(e.chunks_exact(16)) {
                    // SAFETY: the CPU has AVX2 (this function's feature).
                    let (z_lo, z_hi) = unsafe { hash.normals16(table15, x) };
                    // SAFETY: sixteen floats.
                    let (e_lo, e_hi) = unsafe {
                        (
                            _mm256_loadu_ps(e16.as_ptr()),
                            _mm256_loadu_ps(e16.as_ptr().add(8)),
                        )
                    };
                    // SAFETY: as above.
                    unsafe { self.finish16(lut, &k, (e_lo, e_hi), (z_lo, z_hi), o16) };
                    x += 16;
                }
            }
            Electrons::Sampled(a, b, c) => {
                let vc = _mm256_set1_ps(c);
                let blocks = a.chunks_exact(16).zip(b.chunks_exact(16));
                for (o16, (a16, b16)) in out.chunks_exact_mut(16).zip(blocks) {
                    // SAFETY: the CPU has AVX2 (this function's feature).
                    let (z_lo, z_hi) = unsafe { hash.normals16(table15, x) };
                    // SAFETY: sixteen floats each.
                    let (a0, a1, b0, b1) = unsafe {
                        (
                            _mm256_loadu_ps(a16.as_ptr()),
                            _mm256_loadu_ps(a16.as_ptr().add(8)),
                            _mm256_loadu_ps(b16.as_ptr()),
                            _mm256_loadu_ps(b16.as_ptr().add(8)),
                        )
                    };
                    // `f32::max(e, 0)` and `maxps(e, 0)` agree, NaN included (both give 0).
                    let e_lo = _mm256_max_ps(_mm256_mul_ps(_mm256_mul_ps(a0, b0), vc), k.zero);
                    let e_hi = _mm256_max_ps(_mm256_mul_ps(_mm256_mul_ps(a1, b1), vc), k.zero);
                    // SAFETY: as above.
                    unsafe { self.finish16(lut, &k, (e_lo, e_hi), (z_lo, z_hi), o16) };
                    x += 16;
                }
            }
        }
        self.row_scalar(lut, noise, src, gains, scratch, out, x);
    }

    /// The end of the chain for eight pixels of mean electrons `ve` and unit deviates `vn`: shot
    /// and read noise, the knee's exact curve lane by lane where any lane is over it (rare in
    /// normal exposures), gain and brightness, quantised; the eight output bytes as 16-bit lanes.
    /// The same arithmetic in the same order as [`Chain::row_scalar`]. The rare paths (knee, a
    /// gamma table) are out of line.
    ///
    /// # Safety
    /// The CPU must have AVX2. Not a `target_feature` function because those cannot be
    /// `inline(always)`, and the compiler left this one out of line (a resting frame 1.9 ms out
    /// of line, 1.5 ms inlined, `benches/sim.rs` before the table reads below were built in
    /// registers): inlined into the AVX2 row, its intrinsics are compiled for AVX2 there.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn finish8(
        &self,
        lut: &GammaLut,
        k: &Lanes,
        ve: std::arch::x86_64::__m256,
        vn: std::arch::x86_64::__m256,
    ) -> std::arch::x86_64::__m128i {
        use std::arch::x86_64::*;
        let mut well = _mm256_add_ps(
            ve,
            _mm256_mul_ps(_mm256_sqrt_ps(_mm256_add_ps(ve, k.read2)), vn),
        );
        if _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_GT_OQ>(well, k.knee)) != 0 {
            well = self.bend8(well);
        }
        let d = _mm256_add_ps(_mm256_mul_ps(well, k.gain), k.bright);
        if !lut.table.is_empty() {
            return lut.quantise8(d);
        }
        // quantise(): clamp to 0..=255, + 0.5, min 255, truncate.
        let q = _mm256_min_ps(
            _mm256_add_ps(_mm256_min_ps(_mm256_max_ps(d, k.zero), k.top), k.half),
            k.top,
        );
        let i = _mm256_cvttps_epi32(q);
        _mm_packus_epi32(_mm256_castsi256_si128(i), _mm256_extracti128_si256::<1>(i))
    }

    /// [`Chain::finish8`] for sixteen pixels, stored into `out` (sixteen bytes).
    ///
    /// # Safety
    /// As [`Chain::finish8`].
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn finish16(
        &self,
        lut: &GammaLut,
        k: &Lanes,
        (e_lo, e_hi): (std::arch::x86_64::__m256, std::arch::x86_64::__m256),
        (z_lo, z_hi): (std::arch::x86_64::__m256, std::arch::x86_64::__m256),
        out: &mut [u8],
    ) {
        use std::arch::x86_64::*;
        let q = _mm_packus_epi16(
            self.finish8(lut, k, e_lo, z_lo),
            self.finish8(lut, k, e_hi, z_hi),
        );
        let Ok(o16) = <&mut [u8; 16]>::try_from(out) else {
            return;
        };
        // SAFETY: sixteen bytes.
        unsafe { _mm_storeu_si128(o16.as_mut_ptr() as *mut __m128i, q) };
    }

    /// [`Chain::bend`] lane by lane.
    #[cfg(target_arch = "x86_64")]
    #[cold]
    #[inline(never)]
    fn bend8(&self, well: std::arch::x86_64::__m256) -> std::arch::x86_64::__m256 {
        let mut lanes: [f32; 8] = bytemuck_f32x8(well);
        for v in lanes.iter_mut() {
            *v = self.bend(*v);
        }
        f32x8_to_m256(lanes)
    }
}

/// An AVX2 register's eight floats as an array (a plain bit copy).
#[cfg(target_arch = "x86_64")]
#[inline]
fn bytemuck_f32x8(v: std::arch::x86_64::__m256) -> [f32; 8] {
    // SAFETY: `__m256` and `[f32; 8]` have the same size and every bit pattern is valid in both.
    unsafe { std::mem::transmute(v) }
}

/// Eight floats as an AVX2 register (a plain bit copy).
#[cfg(target_arch = "x86_64")]
#[inline]
fn f32x8_to_m256(v: [f32; 8]) -> std::arch::x86_64::__m256 {
    // SAFETY: as above.
    unsafe { std::mem::transmute(v) }
}

/// Where a row's mean electrons come from.
#[derive(Clone, Copy)]
enum Electrons<'a> {
    /// Kept from an earlier frame ([`Chain::electrons`]: the resting scanner).
    Cached(&'a [f32]),
    /// Reflectance `a` times electron rate `b c`, clamped at 0 as [`Chain::dn`] does.
    Sampled(&'a [f32], &'a [f32], f32),
}

/// One noise row's hash constants in AVX2 lanes ([`fill_noise_scalar`] defines the row).
#[cfg(target_arch = "x86_64")]
struct NoiseLanes {
    k0: std::arch::x86_64::__m256i,
    k1: std::arch::x86_64::__m256i,
    m1: std::arch::x86_64::__m256i,
    m2: std::arch::x86_64::__m256i,
    lanes: std::arch::x86_64::__m256i,
}

#[cfg(target_arch = "x86_64")]
impl NoiseLanes {
    #[target_feature(enable = "avx2")]
    fn new(key: [u32; 2]) -> Self {
        use std::arch::x86_64::*;
        NoiseLanes {
            k0: _mm256_set1_epi32(key[0] as i32),
            k1: _mm256_set1_epi32(key[1] as i32),
            m1: _mm256_set1_epi32(0x7feb_352d),
            m2: _mm256_set1_epi32(0x846c_a68bu32 as i32),
            lanes: _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7),
        }
    }

    /// Samples `x .. x + 16` of the row (`x` a multiple of 16): the pair indices' hashes, eight
    /// at once, the low halves for the first eight samples, the high halves for the next eight.
    ///
    /// # Safety
    /// As [`Chain::finish8`].
    #[inline(always)]
    unsafe fn normals16(
        &self,
        table15: &[f32; 1 << 15],
        x: usize,
    ) -> (std::arch::x86_64::__m256, std::arch::x86_64::__m256) {
        use std::arch::x86_64::*;
        let j = _mm256_add_epi32(_mm256_set1_epi32((x / 2) as i32), self.lanes);
        let h = lowbias32_avx2(_mm256_xor_si256(j, self.k0), self.m1, self.m2);
        let u = lowbias32_avx2(_mm256_xor_si256(h, self.k1), self.m1, self.m2);
        let bits: [u32; 8] = {
            // SAFETY: `__m256i` and `[u32; 8]` have the same size; every bit pattern is valid.
            unsafe { std::mem::transmute::<__m256i, [u32; 8]>(u) }
        };
        // Table reads one by one: on this machine's CPU (AMD EPYC) two `vgatherdps` per sixteen
        // samples cost more than the hashing and the sensor chain together (checked again for
        // the fused row in a throwaway copy of this loop: gathers about an eighth slower).
        let lo = |l: usize| table15[(bits[l] & 0x7fff) as usize];
        let hi = |l: usize| table15[((bits[l] >> 16) & 0x7fff) as usize];
        // Built in registers (inserts), not stored and loaded back: a vector load of sixteen
        // scalar stores cannot be forwarded and waits for them (a quarter of the row's time).
        let lo = _mm256_setr_ps(lo(0), lo(1), lo(2), lo(3), lo(4), lo(5), lo(6), lo(7));
        let hi = _mm256_setr_ps(hi(0), hi(1), hi(2), hi(3), hi(4), hi(5), hi(6), hi(7));
        let sign_lo = _mm256_slli_epi32::<16>(_mm256_and_si256(u, _mm256_set1_epi32(0x8000)));
        let sign_hi = _mm256_and_si256(u, _mm256_set1_epi32(0x8000_0000u32 as i32));
        (
            _mm256_or_ps(lo, _mm256_castsi256_ps(sign_lo)),
            _mm256_or_ps(hi, _mm256_castsi256_ps(sign_hi)),
        )
    }
}

/// Gamma and 8-bit quantisation through a table (powf per pixel would cost more than the sampling).
struct GammaLut {
    gamma: f64,
    table: Vec<f32>,
}

const GAMMA_STEPS: usize = 4096;

impl GammaLut {
    fn new(gamma: f64) -> Self {
        let gamma = if gamma.is_finite() && gamma > 0.0 {
            gamma
        } else {
            1.0
        };
        let table = if gamma == 1.0 {
            Vec::new()
        } else {
            (0..=GAMMA_STEPS + 1)
                .map(|i| apply_gamma(i as f64 * 256.0 / GAMMA_STEPS as f64, gamma) as f32)
                .collect()
        };
        GammaLut { gamma, table }
    }

    /// [`GammaLut::quantise`] lane by lane: the eight bytes as 16-bit lanes.
    #[cfg(target_arch = "x86_64")]
    #[cold]
    #[inline(never)]
    fn quantise8(&self, d: std::arch::x86_64::__m256) -> std::arch::x86_64::__m128i {
        let lanes = bytemuck_f32x8(d);
        let q: [u16; 8] = std::array::from_fn(|l| self.quantise(lanes[l]) as u16);
        // SAFETY: `[u16; 8]` and `__m128i` have the same size; every bit pattern is valid.
        unsafe { std::mem::transmute::<[u16; 8], std::arch::x86_64::__m128i>(q) }
    }

    #[inline]
    fn quantise(&self, d: f32) -> u8 {
        let d = d.clamp(0.0, 255.0);
        let out = if self.table.is_empty() {
            d
        } else {
            let pos = d * (GAMMA_STEPS as f32 / 256.0);
            let i = pos as usize;
            let f = pos - i as f32;
            self.table[i] * (1.0 - f) + self.table[i + 1] * f
        };
        (out + 0.5).min(255.0) as u8
    }
}

/// Standard-normal samples from the quantile table, indexed by 16 bits of a counter-based hash:
/// sample `x` of the `r`-th noise row of a frame is a pure function of (seed, frame index, `r`,
/// `x`), so a frame is reproducible from the seed alone, and eight hashes (sixteen samples) are
/// computed at once with AVX2 instead of drawn one after another from a ChaCha8 stream. The
/// distribution is the one the stream gave: 16 uniform bits through the 65536 normal quantiles,
/// the top bit as the sign and 15 bits indexing the positive half (the table is symmetric, and
/// half of it, 128 KiB, stays in the cache better).
///
/// Layout within a row: pixels `16 b .. 16 b + 16` take the hashes of pair indices
/// `8 b .. 8 b + 8`, the low 16 bits for the first eight pixels, the high 16 bits for the next
/// eight (so one hash vector fills sixteen pixels without shuffles).
struct NoiseSource<'a> {
    table: &'a [f32],
    frame_key: u64,
    row: u64,
}

/// One row of [`NoiseSource`]: sample `x` is [`fill_noise_scalar`]'s for `key`.
#[derive(Clone, Copy)]
struct NoiseRow<'a> {
    /// The half quantile table (2^15 entries).
    table: &'a [f32],
    key: [u32; 2],
}

/// 2^64 / golden ratio, odd: multiplying by it is a bijection of the 64-bit integers.
const GOLDEN: u64 = 0x9e37_79b9_7f4a_7c15;

impl<'a> NoiseSource<'a> {
    /// The noise of frame `frame` of a renderer seeded with `seed`.
    fn new(table: &'a [f32], seed: u64, frame: u64) -> Self {
        assert_eq!(
            table.len(),
            1 << 15,
            "the half quantile table has 15-bit indices"
        );
        NoiseSource {
            table,
            // Bijective in `frame` for a given seed: no two frames share a key.
            frame_key: mix64(mix64(seed) ^ frame.wrapping_mul(GOLDEN)),
            row: 0,
        }
    }

    /// The next noise row (rows are numbered from 0 in each frame).
    fn next_row(&mut self) -> NoiseRow<'a> {
        let k = mix64(self.frame_key.wrapping_add(self.row.wrapping_mul(GOLDEN)));
        self.row += 1;
        NoiseRow {
            table: self.table,
            key: [k as u32, (k >> 32) as u32],
        }
    }

    /// The next row of `out.len()` samples, by the definition.
    #[cfg(test)]
    fn fill(&mut self, out: &mut [f32]) {
        let row = self.next_row();
        fill_noise_scalar(row.table, row.key, out, 0);
    }
}

/// SplitMix64's finaliser: a bijection of the 64-bit integers with full avalanche.
#[inline]
fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Chris Wellons' `lowbias32` integer hash: a bijection of the 32-bit integers.
#[inline]
fn lowbias32(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^ (x >> 16)
}

/// The 32 random bits of pair index `j` in a row keyed `key`: two keyed rounds, so that rows whose
/// keys share bits do not share noise.
#[inline]
fn noise_bits(j: u32, key: [u32; 2]) -> u32 {
    lowbias32(lowbias32(j ^ key[0]) ^ key[1])
}

/// The reference definition of a noise row, from pixel `from` to the end.
fn fill_noise_scalar(table: &[f32], key: [u32; 2], out: &mut [f32], from: usize) {
    for (x, v) in out.iter_mut().enumerate().skip(from) {
        let (b, l) = (x / 16, x % 16);
        let u = noise_bits((8 * b + (l & 7)) as u32, key);
        let idx = if l < 8 { u & 0xffff } else { u >> 16 };
        *v = signed_quantile(table, idx);
    }
}

/// [`lowbias32`] on eight lanes (`m1`, `m2`: its two multipliers, broadcast).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
fn lowbias32_avx2(
    mut x: std::arch::x86_64::__m256i,
    m1: std::arch::x86_64::__m256i,
    m2: std::arch::x86_64::__m256i,
) -> std::arch::x86_64::__m256i {
    use std::arch::x86_64::*;
    x = _mm256_xor_si256(x, _mm256_srli_epi32::<16>(x));
    x = _mm256_mullo_epi32(x, m1);
    x = _mm256_xor_si256(x, _mm256_srli_epi32::<15>(x));
    x = _mm256_mullo_epi32(x, m2);
    _mm256_xor_si256(x, _mm256_srli_epi32::<16>(x))
}

/// The quantile of 16-bit index `idx` from the half table: bit 15 the sign, bits 0..15 the
/// magnitude's index.
#[inline]
fn signed_quantile(half: &[f32], idx: u32) -> f32 {
    f32::from_bits(half[(idx & 0x7fff) as usize].to_bits() | ((idx & 0x8000) << 16))
}

/// The positive half of [`normal_table`]: quantiles at (32768 + k + 0.5) / 65536.
fn half_normal_table() -> Vec<f32> {
    normal_table().split_off(1 << 15)
}

fn normal_table() -> Vec<f32> {
    (0..65536)
        .map(|i| inverse_normal_cdf((i as f64 + 0.5) / 65536.0) as f32)
        .collect()
}

/// Acklam's rational approximation of the standard-normal quantile (relative error < 1.2e-9).
pub(crate) fn inverse_normal_cdf(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969683028665376e+01,
        2.209460984245205e+02,
        -2.759285104469687e+02,
        1.383_577_518_672_69e2,
        -3.066479806614716e+01,
        2.506628277459239e+00,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e+01,
        1.615858368580409e+02,
        -1.556989798598866e+02,
        6.680131188771972e+01,
        -1.328068155288572e+01,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-03,
        -3.223964580411365e-01,
        -2.400758277161838e+00,
        -2.549732539343734e+00,
        4.374664141464968e+00,
        2.938163982698783e+00,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-03,
        3.224671290700398e-01,
        2.445134137142996e+00,
        3.754408661907416e+00,
    ];
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < 0.02425 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// Poses spread evenly over a disk of `radius` around `pose` (a golden-angle spiral): averaging
/// the renders at them is a defocus blur. 32 samples at most, as for motion blur.
fn defocus_poses(pose: Pose, radius: f64) -> Vec<Pose> {
    let k = ((radius * radius).ceil() as usize).clamp(8, 32);
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..k)
        .map(|i| {
            let r = radius * ((i as f64 + 0.5) / k as f64).sqrt();
            let (s, c) = (golden * i as f64).sin_cos();
            Pose::new(pose.x + r * c, pose.y + r * s, pose.theta)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::imaging::BayerPattern;
    use crate::sim::surface::reference_sample;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Full-range random texels at `scale` camera pixels per texel.
    fn random_surface(w: u32, h: u32, scale: f64, seed: u64) -> Arc<Surface> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = (w * h) as usize;
        let planes = [0, 1, 2].map(|_| (0..n).map(|_| rng.gen::<f32>()).collect::<Vec<_>>());
        Arc::new(Surface::from_linear_planes(w, h, planes, scale).unwrap())
    }

    fn bayer_camera(width: u32, height: u32) -> CameraModel {
        CameraModel {
            name: "test".into(),
            width,
            height,
            format: PixelFormat::Bayer8(BayerPattern::Grbg),
            px_per_mm: 18.0,
            fps: 30.0,
            lens: None,
        }
    }

    /// The resting-scanner shortcut (the sampling kept while pose and focus stay) gives the same
    /// bits as a renderer that samples afresh, and a move or a focus turn samples again.
    #[test]
    fn a_resting_scanner_renders_the_bits_of_a_fresh_sampling() {
        let colour = |format| CameraModel {
            format,
            ..bayer_camera(96, 64)
        };
        for (cam, surface) in [
            (bayer_camera(96, 64), random_surface(256, 192, 1.3, 11)),
            (colour(PixelFormat::Rgb8), random_surface(256, 192, 1.3, 12)),
            (
                colour(PixelFormat::Gray8),
                random_surface(256, 192, 1.3, 13),
            ),
            // The webcam: YUV420P through its barrel lens (the sampling on the lens map).
            (
                CameraModel::webcam_barrel(),
                random_surface(640, 480, 1.0, 14),
            ),
        ] {
            resting_scanner_renders_the_bits_of_a_fresh_sampling(cam, surface);
        }
    }

    fn resting_scanner_renders_the_bits_of_a_fresh_sampling(
        cam: CameraModel,
        surface: Arc<Surface>,
    ) {
        let settings = SensorSettings::default();
        let lights = LightLevels::default();
        let fresh = |index: u64, pose: Pose, prev: Option<Pose>, focus: FocusField| {
            let mut r = Renderer::new(surface.clone(), cam.clone(), SensorModel::default(), 5);
            r.set_frame_index(index);
            r.set_focus_field(focus);
            r.render(pose, prev, &settings, &lights).data
        };
        let mut kept = Renderer::new(surface.clone(), cam.clone(), SensorModel::default(), 5);
        let rest = Pose::new(120.0, 90.0, 0.1);
        let moved = Pose::new(121.5, 90.0, 0.1);
        let blurred = FocusField {
            defocus_px: 2.0,
            ..FocusField::SHARP
        };
        let steps = [
            (rest, None, FocusField::SHARP),
            (rest, Some(rest), FocusField::SHARP),
            (rest, Some(rest), FocusField::SHARP),
            (moved, Some(rest), FocusField::SHARP),
            (moved, Some(moved), FocusField::SHARP),
            (moved, Some(moved), blurred),
            (moved, Some(moved), blurred),
        ];
        let mut previous: Option<Vec<u8>> = None;
        for (i, &(pose, prev, focus)) in steps.iter().enumerate() {
            kept.set_focus_field(focus);
            let got = kept.render(pose, prev, &settings, &lights).data;
            same_bytes(
                &got,
                &fresh(i as u64, pose, prev, focus),
                &format!("{}: frame {i}", cam.format),
            );
            // Each frame has its own noise: the shortcut does not repeat a frame.
            if let Some(p) = &previous {
                assert_ne!(&got, p, "frame {i} repeats the one before");
            }
            previous = Some(got);
        }
        // Still at rest, a new shutter time or light level shows at once: the electrons kept
        // for the resting scanner follow them.
        let longer = SensorSettings {
            exposure_s: 0.002,
            ..settings
        };
        let brighter = LightLevels::square(0.7);
        for (i, (s, l)) in [(longer, lights), (longer, brighter), (settings, lights)]
            .iter()
            .enumerate()
        {
            let index = kept.frame_index();
            let got = kept.render(moved, Some(moved), s, l).data;
            let mut r = Renderer::new(surface.clone(), cam.clone(), SensorModel::default(), 5);
            r.set_frame_index(index);
            r.set_focus_field(blurred);
            let want = r.render(moved, Some(moved), s, l).data;
            same_bytes(&got, &want, &format!("{}: change {i}", cam.format));
        }
    }

    /// Fails naming the first differing byte (not printing two whole frames).
    fn same_bytes(got: &[u8], want: &[u8], what: &str) {
        assert_eq!(got.len(), want.len(), "{what}: lengths");
        if let Some(i) = got.iter().zip(want).position(|(a, b)| a != b) {
            panic!("{what}: byte {i} is {} instead of {}", got[i], want[i]);
        }
    }

    /// Reflectance the reference sampler gives at camera pixel `(x, y)` for `pose`, through the
    /// geometry module's pose (not the renderer's affine map), averaged over `poses`.
    fn reference_pixel(
        s: &Surface,
        c: usize,
        poses: &[Pose],
        px: f64,
        py: f64,
        w: u32,
        h: u32,
    ) -> f64 {
        let (sx, sy) = s.scale();
        poses
            .iter()
            .map(|p| {
                let (wx, wy) = p.pixel_to_world(px, py, w, h);
                reference_sample(s, c, wx / sx - 0.5, wy / sy - 0.5)
            })
            .sum::<f64>()
            / poses.len() as f64
    }

    #[test]
    fn bayer_sampling_matches_reference_at_random_subpixel_rotated_poses() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        // Odd phase lengths (51 and 50 samples) leave tails after the eight-sample blocks.
        let (w, h) = (101u32, 61u32);
        for (scale, seed) in [(1.0, 1u64), (1.7, 2)] {
            let surface = random_surface(190, 150, scale, seed);
            let (ww, wh) = surface.world_size();
            let r = Renderer::new(
                surface.clone(),
                bayer_camera(w, h),
                SensorModel::default(),
                1,
            );
            let mut out = Vec::new();
            let mut worst = 0.0f64;
            for case in 0..24 {
                // Sub-pixel positions anywhere, some views hanging over the surface's edges.
                let pose = Pose::new(
                    rng.gen_range(0.1 * ww..0.9 * ww),
                    rng.gen_range(0.1 * wh..0.9 * wh),
                    rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI),
                );
                let poses = if case % 4 == 3 {
                    // Motion blur: the sub-poses of a fast rotating move.
                    let prev = Pose::new(pose.x - 9.3, pose.y + 4.1, pose.theta - 0.02);
                    r.blur_poses(pose, Some(prev), 1.0 / 60.0)
                } else {
                    vec![pose]
                };
                r.sample_bayer(&poses, BayerPattern::Grbg, &mut out);
                for y in 0..h {
                    for x in 0..w {
                        let c = channel_index(BayerPattern::Grbg.channel_at(x, y));
                        let want = reference_pixel(&surface, c, &poses, x as f64, y as f64, w, h);
                        let got = out[(y * w + x) as usize] as f64;
                        worst = worst.max((got - want).abs());
                    }
                }
            }
            // An 8-bit step is 3.9e-3; the kernels are f32 throughout.
            assert!(worst < 2e-6, "scale {scale}: worst {worst:e}");
        }
    }

    #[test]
    fn lens_and_colour_sampling_match_reference() {
        let surface = random_surface(200, 160, 1.0, 3);
        let lens = crate::sim::LensDistortion {
            fx: 60.0,
            fy: 60.0,
            cx: 31.5,
            cy: 23.5,
            k1: -0.08,
            k2: 0.01,
            p1: 0.001,
            p2: -0.002,
        };
        let (w, h) = (64u32, 48u32);
        let mut rng = ChaCha8Rng::seed_from_u64(22);
        for lens in [None, Some(lens)] {
            for format in [PixelFormat::Bayer8(BayerPattern::Bggr), PixelFormat::Rgb8] {
                let cam = CameraModel {
                    format,
                    lens,
                    ..bayer_camera(w, h)
                };
                let mut r = Renderer::new(surface.clone(), cam, SensorModel::default(), 1);
                for _ in 0..6 {
                    let pose = Pose::new(
                        rng.gen_range(20.0..180.0),
                        rng.gen_range(20.0..140.0),
                        rng.gen_range(-3.2..3.2),
                    );
                    let ideal = |x: u32, y: u32| match lens {
                        Some(l) => l.undistort_pixel(x as f64, y as f64),
                        None => (x as f64, y as f64),
                    };
                    let mut worst = 0.0f64;
                    if let PixelFormat::Bayer8(p) = format {
                        let mut out = Vec::new();
                        r.sample_bayer(&[pose], p, &mut out);
                        for y in 0..h {
                            for x in 0..w {
                                let c = channel_index(p.channel_at(x, y));
                                let (px, py) = ideal(x, y);
                                let want = reference_pixel(&surface, c, &[pose], px, py, w, h);
                                worst = worst.max((out[(y * w + x) as usize] as f64 - want).abs());
                            }
                        }
                    } else {
                        let img = r.sample_reflectance(pose, None, 0.001);
                        for c in 0..3 {
                            for y in 0..h {
                                for x in 0..w {
                                    let (px, py) = ideal(x, y);
                                    let want = reference_pixel(&surface, c, &[pose], px, py, w, h);
                                    let got = img.planes[c][(y * w + x) as usize] as f64;
                                    worst = worst.max((got - want).abs());
                                }
                            }
                        }
                    }
                    assert!(
                        worst < 2e-6,
                        "{format:?} lens {}: {worst:e}",
                        lens.is_some()
                    );
                }
            }
        }
    }

    /// Every way a row is rendered (AVX2 fused, the scalar definition; sampled or cached
    /// electrons) gives the per-pixel chain's bits with the noise of the scalar definition, for
    /// widths with and without a tail of fewer than sixteen pixels.
    #[test]
    fn sensor_rows_are_bit_identical_to_the_per_pixel_chain() {
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        let sensor = SensorModel::default();
        let table = half_normal_table();
        let (mut seen_dark, mut seen_knee, mut seen_saturated) = (false, false, false);
        for (gamma, gain_db, exposure_s) in [(1.0, 0.0, 0.01), (2.2, 6.0, 0.02), (1.0, 12.0, 0.2)] {
            let settings = SensorSettings {
                gamma,
                gain_db,
                exposure_s,
                ..SensorSettings::default()
            };
            let chain = Chain::new(&sensor, &settings);
            let lut = GammaLut::new(gamma);
            for n in [0usize, 1, 15, 16, 17, 203, 1024] {
                // Reflectance with some negatives; rates up to well past the knee.
                let a: Vec<f32> = (0..n).map(|_| rng.gen_range(-0.1..1.2)).collect();
                let b: Vec<f32> = (0..n)
                    .map(|_| rng.gen_range(0.0..3.0 * sensor.electrons_per_s as f32))
                    .collect();
                let noise = NoiseRow {
                    table: &table,
                    key: [rng.gen(), rng.gen()],
                };
                let mut z = vec![0.0; n];
                fill_noise_scalar(noise.table, noise.key, &mut z, 0);
                let gains = [chain.dn_gain[0], chain.dn_gain[1]];
                let want: Vec<u8> = (0..n)
                    .map(|x| {
                        lut.quantise(chain.dn(a[x] * b[x] * chain.exposure, gains[x & 1], z[x]))
                    })
                    .collect();
                let mut e = vec![0.0; n];
                chain.electrons((&a, &b, chain.exposure), &mut e);
                let sampled = Electrons::Sampled(&a, &b, chain.exposure);
                for (src, what) in [(sampled, "sampled"), (Electrons::Cached(&e), "cached")] {
                    let mut scratch = vec![f32::NAN; n];
                    let mut got = vec![0u8; n];
                    chain.row(&lut, noise, src, gains, &mut scratch, &mut got);
                    assert_eq!(got, want, "{what}, gamma {gamma} gain {gain_db} width {n}");
                    let mut scalar = vec![0u8; n];
                    chain.row_scalar(&lut, noise, src, gains, &mut scratch, &mut scalar, 0);
                    assert_eq!(scalar, want, "{what}, scalar, width {n}");
                }
                seen_dark |= want.contains(&0);
                seen_saturated |= want.contains(&255);
                seen_knee |= (0..n).any(|x| {
                    let e = a[x] * b[x] * chain.exposure;
                    e > chain.knee && e < chain.knee + chain.room
                });
            }
        }
        // The cases cover dark clipping, the knee and saturation.
        assert!(seen_dark && seen_knee && seen_saturated);
    }

    /// The AVX2 noise samples are the scalar definition's bits (a CPU without AVX2 never runs
    /// them: nothing to compare there).
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn noise_rows_are_bit_identical_to_the_scalar_definition() {
        if !std::is_x86_feature_detected!("avx2") {
            eprintln!("no AVX2: the scalar definition is the only noise path");
            return;
        }
        let table = half_normal_table();
        let table15 = <&[f32; 1 << 15]>::try_from(&table[..]).expect("2^15 quantiles");
        let mut rng = ChaCha8Rng::seed_from_u64(24);
        let n = 1024;
        for _ in 0..8 {
            let key = [rng.gen::<u32>(), rng.gen::<u32>()];
            let mut want = vec![f32::NAN; n];
            fill_noise_scalar(&table, key, &mut want, 0);
            // SAFETY: the CPU has AVX2 (checked above).
            let lanes = unsafe { NoiseLanes::new(key) };
            for x in (0..n).step_by(16) {
                // SAFETY: as above.
                let (lo, hi) = unsafe { lanes.normals16(table15, x) };
                let got: Vec<u32> = bytemuck_f32x8(lo)
                    .into_iter()
                    .chain(bytemuck_f32x8(hi))
                    .map(f32::to_bits)
                    .collect();
                let want: Vec<u32> = want[x..x + 16].iter().map(|v| v.to_bits()).collect();
                assert_eq!(got, want, "samples {x}..{}", x + 16);
            }
        }
    }

    /// The hashed noise is what the ChaCha8 stream was statistically: standard normal, no
    /// correlation between neighbours (the two halves of one hash included), rows or frames, and
    /// the same numbers again from the same seed.
    #[test]
    fn noise_is_standard_normal_uncorrelated_and_reproducible() {
        let half = half_normal_table();
        let table = normal_table();
        // The half table and its signs are the full table's values (bit 15 set: negative).
        for k in [0usize, 1, 100, 20000, 32767] {
            assert_eq!(signed_quantile(&half, k as u32), table[32768 + k]);
            let mirrored = signed_quantile(&half, (32768 + k) as u32);
            assert!(
                (mirrored - table[32767 - k]).abs() <= 1e-6,
                "{k}: {mirrored}"
            );
        }
        let (w, rows) = (1024usize, 96usize);
        let frame = |seed: u64, index: u64| {
            let mut noise = NoiseSource::new(&half, seed, index);
            let mut out = vec![0.0f32; w * rows];
            for row in out.chunks_exact_mut(w) {
                noise.fill(row);
            }
            out
        };
        let a = frame(7, 0);
        let n = a.len() as f64;
        let mean = a.iter().map(|&v| v as f64).sum::<f64>() / n;
        let var = a.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n;
        // 98304 samples: the mean's standard error is 0.0032, the variance's 0.0045; measured
        // mean -0.0030, variance 1.0049.
        assert!(mean.abs() < 0.015, "mean {mean}");
        assert!((var - 1.0).abs() < 0.02, "variance {var}");
        let corr = |x: &[f32], y: &[f32]| {
            let m = x.len() as f64;
            x.iter()
                .zip(y)
                .map(|(&p, &q)| p as f64 * q as f64)
                .sum::<f64>()
                / m
        };
        // Neighbours, the two halves of one hash (x and x + 8), the next row, the next frame:
        // standard error 0.0032 each; measured 0.0007, -0.0026, 0.0023 and 0.0072.
        let b = frame(7, 1);
        let pairs: [(&str, f64); 4] = [
            ("neighbour", corr(&a[..a.len() - 1], &a[1..])),
            ("hash halves", corr(&a[..a.len() - 8], &a[8..])),
            ("next row", corr(&a[..a.len() - w], &a[w..])),
            ("next frame", corr(&a, &b)),
        ];
        for (what, r) in pairs {
            eprintln!("noise correlation, {what}: {r:.4}");
            assert!(r.abs() < 0.015, "{what}: correlation {r}");
        }
        // The 16-bit indices are uniform: each sixteenth of the table is hit equally often.
        let mut hist = [0u32; 16];
        for &v in &a {
            let i = table.partition_point(|&t| t < v);
            hist[i * 16 / table.len()] += 1;
        }
        let expect = n / 16.0;
        let chi2: f64 = hist
            .iter()
            .map(|&h| (h as f64 - expect).powi(2) / expect)
            .sum();
        // 15 degrees of freedom: the 99.9 % point is 37.7; measured 14.4.
        eprintln!("noise mean {mean:.4}, variance {var:.4}, chi2 {chi2:.1}");
        assert!(chi2 < 37.7, "chi2 {chi2}: {hist:?}");
        assert_eq!(
            frame(7, 0),
            a,
            "the same seed and frame give the same noise"
        );
        assert_ne!(frame(8, 0), a, "another seed gives other noise");
    }

    #[test]
    fn normal_quantiles_match_known_values() {
        assert!(inverse_normal_cdf(0.5).abs() < 1e-9);
        assert!((inverse_normal_cdf(0.975) - 1.959_963_985).abs() < 1e-6);
        assert!((inverse_normal_cdf(0.001) + 3.090_232_306).abs() < 1e-6);
        let t = normal_table();
        let mean = t.iter().map(|&v| v as f64).sum::<f64>() / t.len() as f64;
        let var = t.iter().map(|&v| (v as f64).powi(2)).sum::<f64>() / t.len() as f64;
        assert!(
            mean.abs() < 1e-6 && (var - 1.0).abs() < 2e-3,
            "{mean} {var}"
        );
    }

    #[test]
    fn gamma_lut_matches_closed_form() {
        let lut = GammaLut::new(2.2);
        for d in [0.0f32, 10.0, 100.3, 200.0, 254.9] {
            let want = (255.0 * (d as f64 / 255.0).powf(1.0 / 2.2) + 0.5).floor() as u8;
            let got = lut.quantise(d);
            assert!(
                (got as i32 - want as i32).abs() <= 1,
                "{d}: {got} vs {want}"
            );
        }
        assert_eq!(GammaLut::new(1.0).quantise(300.0), 255);
        assert_eq!(GammaLut::new(1.0).quantise(-3.0), 0);
    }
}
