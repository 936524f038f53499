//! Lens correction: OpenCV's radial-tangential ("plumb bob") lens model with three radial and two
//! tangential terms, read from a `[lens]` table (`model = "opencv_radial"`, or `model = "none"`
//! for a lens that needs no correction) of a camera profile or `sequence.toml`, and the remap LUT that turns each camera frame into the frame an ideal pinhole
//! camera with the same intrinsics would have taken, so that the trackers measure and the mosaic
//! pastes undistorted pixels.
//!
//! The model is OpenCV's exactly: an ideal pixel `(u, v)` has normalised coordinates
//! `x = (u - cx) / fx`, `y = (v - cy) / fy`; with `r^2 = x^2 + y^2`
//!
//! ```text
//! x' = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)
//! y' = y (1 + k1 r^2 + k2 r^4 + k3 r^6) + p1 (r^2 + 2 y^2) + 2 p2 x y
//! ```
//!
//! OpenCV's further terms (the rational `k4`..`k6`, thin-prism `s1`..`s4`, tilt `taux`, `tauy`)
//! are not modelled: a table giving any of them a non-zero value is refused, naming the term,
//! rather than corrected with part of its model.
//!
//! and the camera records it at `(fx x' + cx, fy y' + cy)`. The corrected frame keeps the camera
//! matrix (OpenCV's `initUndistortRectifyMap` with `newCameraMatrix = K`), so its pixels keep the
//! camera's scale on the surface and poses stay in camera pixels.
//!
//! The remap is written here rather than taken from a crate: `imageproc`'s warps evaluate a
//! projective map per pixel in floating point, while the per-frame path wants the map built once
//! and applied with fixed-point bilinear weights into reused buffers.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::ImagingError;

/// The `model` value of a `[lens]` table this module understands.
pub const MODEL_NAME: &str = "opencv_radial";

/// Fractional bits of the remap's source positions: 1/128 px steps (OpenCV's `remap` uses 5 bits);
/// the largest position error is 1/256 px.
pub const FRACTION_BITS: u32 = 7;
const ONE: u32 = 1 << FRACTION_BITS;
const WEIGHT_SHIFT: u32 = 2 * FRACTION_BITS;
const ROUND: u32 = 1 << (WEIGHT_SHIFT - 1);

/// Errors of the lens model and the remap map.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum UndistortError {
    /// A `[lens]` table that is not a table of numbers with the required keys.
    #[error("{origin}: [lens] {message}")]
    Table { origin: String, message: String },
    /// A `[lens]` table naming a model other than `opencv_radial`.
    #[error("{origin}: [lens] model {model:?} is not supported (expected \"opencv_radial\")")]
    UnsupportedModel { origin: String, model: String },
    /// A lens parameter that is not finite, or a focal length that is not positive.
    #[error("{origin}: [lens] {name} = {value} is invalid ({reason})")]
    InvalidParameter {
        origin: String,
        name: &'static str,
        value: f64,
        reason: &'static str,
    },
    /// Bilinear remapping needs at least 2x2 pixels.
    #[error("an undistortion map needs a frame of at least 2x2 pixels, not {width}x{height}")]
    FrameTooSmall { width: u32, height: u32 },
}

/// OpenCV's radial-tangential lens model, in pixels (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LensModel {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub k1: f64,
    pub k2: f64,
    pub p1: f64,
    pub p2: f64,
    /// Third radial term (OpenCV's fifth distortion coefficient); zero when a table omits it.
    #[serde(default)]
    pub k3: f64,
}

/// The `model` of a `[lens]` table for a lens that needs no correction.
pub const NO_CORRECTION: &str = "none";

/// OpenCV distortion terms this model lacks: a non-zero value of any is refused.
const UNMODELLED_TERMS: [&str; 9] = ["k4", "k5", "k6", "s1", "s2", "s3", "s4", "taux", "tauy"];

impl LensModel {
    /// Checks that every parameter is finite and the focal lengths are positive; `origin` names
    /// the source in the error.
    pub fn validate(&self, origin: &str) -> Result<(), UndistortError> {
        let params = [
            ("fx", self.fx),
            ("fy", self.fy),
            ("cx", self.cx),
            ("cy", self.cy),
            ("k1", self.k1),
            ("k2", self.k2),
            ("p1", self.p1),
            ("p2", self.p2),
            ("k3", self.k3),
        ];
        for (name, value) in params {
            if !value.is_finite() {
                return Err(UndistortError::InvalidParameter {
                    origin: origin.to_string(),
                    name,
                    value,
                    reason: "not a finite number",
                });
            }
            if (name == "fx" || name == "fy") && value <= 0.0 {
                return Err(UndistortError::InvalidParameter {
                    origin: origin.to_string(),
                    name,
                    value,
                    reason: "a focal length must be positive",
                });
            }
        }
        Ok(())
    }

    /// True when the model moves no pixel (all distortion terms zero).
    pub fn is_ideal(&self) -> bool {
        self.k1 == 0.0 && self.k2 == 0.0 && self.k3 == 0.0 && self.p1 == 0.0 && self.p2 == 0.0
    }

    /// Distorted normalised coordinates of ideal normalised coordinates `(x, y)`.
    pub fn distort_normalised(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        let xy = x * y;
        (
            x * radial + 2.0 * self.p1 * xy + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * xy,
        )
    }

    /// The camera pixel at which the ideal pixel `(u, v)` is recorded.
    pub fn distort_pixel(&self, u: f64, v: f64) -> (f64, f64) {
        let (xd, yd) = self.distort_normalised((u - self.cx) / self.fx, (v - self.cy) / self.fy);
        (self.fx * xd + self.cx, self.fy * yd + self.cy)
    }

    /// The ideal pixel recorded at camera pixel `(u, v)`: Newton's method on the model with its
    /// analytic Jacobian (quadratic convergence, so a handful of steps reach 1e-12 of a normalised
    /// unit). `None` where it does not converge: beyond the radius where the model folds over.
    pub fn undistort_pixel(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        let (xd, yd) = ((u - self.cx) / self.fx, (v - self.cy) / self.fy);
        let (mut x, mut y) = (xd, yd);
        for _ in 0..50 {
            let (fx, fy) = self.distort_normalised(x, y);
            let (ex, ey) = (fx - xd, fy - yd);
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
            // d(radial)/dx = 2x (k1 + 2 k2 r^2 + 3 k3 r^4), likewise for y.
            let dr = 2.0 * (self.k1 + r2 * (2.0 * self.k2 + 3.0 * self.k3 * r2));
            let j11 = radial + x * x * dr + 2.0 * self.p1 * y + 6.0 * self.p2 * x;
            let j12 = x * y * dr + 2.0 * self.p1 * x + 2.0 * self.p2 * y;
            let j21 = x * y * dr + 2.0 * self.p1 * x + 2.0 * self.p2 * y;
            let j22 = radial + y * y * dr + 6.0 * self.p1 * y + 2.0 * self.p2 * x;
            let det = j11 * j22 - j12 * j21;
            if !det.is_finite() || det.abs() < 1e-12 {
                return None;
            }
            let sx = (j22 * ex - j12 * ey) / det;
            let sy = (j11 * ey - j21 * ex) / det;
            x -= sx;
            y -= sy;
            if sx.abs() < 1e-13 && sy.abs() < 1e-13 {
                let (fx, fy) = self.distort_normalised(x, y);
                // A fold of the model can stall Newton on a point that is no solution.
                if (fx - xd).abs() < 1e-9 && (fy - yd).abs() < 1e-9 {
                    return Some((self.fx * x + self.cx, self.fy * y + self.cy));
                }
                return None;
            }
        }
        None
    }

    /// Reads a `[lens]` table: `model = "none"` (no correction: `None`), or
    /// `model = "opencv_radial"` with `fx`, `fy`, `cx`, `cy` required and `k1`, `k2`, `k3`, `p1`,
    /// `p2` zero when absent. A model this module cannot apply, or a non-zero value of a term it
    /// does not model, is an error naming it: correcting with part of the model would bend the
    /// mosaic silently. Other unknown keys are logged (tables from newer tools still load).
    pub fn from_toml_table(
        table: &toml::Table,
        origin: &str,
    ) -> Result<Option<Self>, UndistortError> {
        let table_error = |message: String| UndistortError::Table {
            origin: origin.to_string(),
            message,
        };
        let model = match table.get("model") {
            Some(toml::Value::String(s)) => s.as_str(),
            Some(other) => return Err(table_error(format!("model must be a string, not {other}"))),
            None => {
                return Err(table_error(
                    "needs model = \"opencv_radial\" (or \"none\" for no correction)".into(),
                ))
            }
        };
        if model == NO_CORRECTION {
            if let Some(key) = table.keys().find(|k| k.as_str() != "model") {
                return Err(table_error(format!(
                    "model = \"none\" takes no parameters, but {key} is given"
                )));
            }
            return Ok(None);
        }
        if model != MODEL_NAME {
            return Err(UndistortError::UnsupportedModel {
                origin: origin.to_string(),
                model: model.to_string(),
            });
        }
        let number = |name: &str, required: bool| -> Result<f64, UndistortError> {
            match table.get(name) {
                Some(toml::Value::Float(f)) => Ok(*f),
                Some(toml::Value::Integer(i)) => Ok(*i as f64),
                Some(other) => Err(table_error(format!("{name} must be a number, not {other}"))),
                None if required => Err(table_error(format!("missing {name}"))),
                None => Ok(0.0),
            }
        };
        let known = [
            "model", "fx", "fy", "cx", "cy", "k1", "k2", "k3", "p1", "p2",
        ];
        for key in table.keys().filter(|k| !known.contains(&k.as_str())) {
            if UNMODELLED_TERMS.contains(&key.as_str()) {
                if number(key, false).ok() != Some(0.0) {
                    return Err(table_error(format!(
                        "{key} = {} is a distortion term the opencv_radial model here does not apply (it has k1, k2, k3, p1, p2); refusing to correct with part of the lens",
                        table[key]
                    )));
                }
                tracing::debug!(origin, key, "[lens] term is zero");
            } else {
                tracing::warn!(origin, key, "ignoring unknown key in [lens]");
            }
        }
        let lens = LensModel {
            fx: number("fx", true)?,
            fy: number("fy", true)?,
            cx: number("cx", true)?,
            cy: number("cy", true)?,
            k1: number("k1", false)?,
            k2: number("k2", false)?,
            p1: number("p1", false)?,
            p2: number("p2", false)?,
            k3: number("k3", false)?,
        };
        lens.validate(origin)?;
        Ok(Some(lens))
    }

    /// The `[lens]` table among a profile's tables (a calibration profile keeps every table it
    /// does not know as metadata): `None` without one, `Some(None)` for `model = "none"`.
    pub fn from_profile_tables(
        tables: &toml::Table,
        origin: &str,
    ) -> Result<Option<Option<Self>>, UndistortError> {
        match tables.get("lens") {
            None => Ok(None),
            Some(toml::Value::Table(t)) => Self::from_toml_table(t, origin).map(Some),
            Some(other) => Err(UndistortError::Table {
                origin: origin.to_string(),
                message: format!("must be a table, not {other}"),
            }),
        }
    }

    /// The `[lens]` table of this model (with `model = "opencv_radial"`).
    pub fn to_toml_table(&self) -> toml::Table {
        let mut t = BTreeMap::new();
        t.insert("model".to_string(), toml::Value::String(MODEL_NAME.into()));
        for (k, v) in [
            ("fx", self.fx),
            ("fy", self.fy),
            ("cx", self.cx),
            ("cy", self.cy),
            ("k1", self.k1),
            ("k2", self.k2),
            ("p1", self.p1),
            ("p2", self.p2),
            ("k3", self.k3),
        ] {
            t.insert(k.to_string(), toml::Value::Float(v));
        }
        t.into_iter().collect()
    }
}

/// The remap LUT of one lens and frame size: for each pixel of the corrected frame, the camera
/// pixel it comes from, as the index of the top-left pixel of its 2x2 neighbourhood and the
/// fixed-point fractions towards the right and lower neighbours.
#[derive(Debug, Clone, PartialEq)]
pub struct UndistortMap {
    width: u32,
    height: u32,
    lens: LensModel,
    /// `y0 * width + x0` of each output pixel's source neighbourhood, with `x0 <= width - 2` and
    /// `y0 <= height - 2`: the bounds every remap kernel relies on.
    index: Vec<u32>,
    /// Fractions `fx | fy << 8` in 1/128 px, each 0..=128 (6 bytes a pixel with `index`: the
    /// map is streamed once a frame).
    frac: Vec<u16>,
    /// Output pixels whose source lies outside the camera frame (sampled at the nearest edge).
    outside: usize,
    /// Largest distance between an output pixel and its source, pixels.
    max_shift: f64,
    /// Use the portable kernels even where AVX2 is available (for comparing the two).
    baseline_only: bool,
}

impl UndistortMap {
    /// Builds the map of `lens` for frames of `width` x `height` (once per camera mode; the
    /// per-frame work is [`remap_gray`](Self::remap_gray) and [`remap_rgb`](Self::remap_rgb)).
    pub fn new(lens: &LensModel, width: u32, height: u32) -> Result<Self, UndistortError> {
        // RGB byte offsets must fit the AVX2 gathers' signed 32-bit lanes.
        if width < 2 || height < 2 || 3 * width as u64 * height as u64 >= i32::MAX as u64 {
            return Err(UndistortError::FrameTooSmall { width, height });
        }
        lens.validate("undistortion map")?;
        let n = width as usize * height as usize;
        let mut index = Vec::with_capacity(n);
        let mut frac = Vec::with_capacity(n);
        let (mut outside, mut max_shift) = (0usize, 0f64);
        let (wmax, hmax) = ((width - 1) as f64, (height - 1) as f64);
        for v in 0..height {
            for u in 0..width {
                let (sx, sy) = lens.distort_pixel(u as f64, v as f64);
                max_shift = max_shift.max((sx - u as f64).hypot(sy - v as f64));
                if !(0.0..=wmax).contains(&sx) || !(0.0..=hmax).contains(&sy) {
                    outside += 1;
                }
                let (x0, fx) = split(sx, width);
                let (y0, fy) = split(sy, height);
                index.push(y0 * width + x0);
                frac.push(fx as u16 | (fy as u16) << 8);
            }
        }
        if outside > 0 {
            tracing::warn!(
                outside,
                width,
                height,
                "lens correction: {outside} pixels of the corrected frame lie outside the camera frame; they repeat its edge"
            );
        }
        tracing::debug!(width, height, max_shift, "built the undistortion map");
        Ok(UndistortMap {
            width,
            height,
            lens: *lens,
            index,
            frac,
            outside,
            max_shift,
            baseline_only: false,
        })
    }

    /// Builder: portable kernels only (the AVX2 ones give bit-identical results).
    pub fn baseline_only(mut self, yes: bool) -> Self {
        self.baseline_only = yes;
        self
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    pub fn lens(&self) -> &LensModel {
        &self.lens
    }

    /// Pixels of the corrected frame whose source lies outside the camera frame.
    pub fn outside(&self) -> usize {
        self.outside
    }

    /// Largest distance any pixel moves, pixels.
    pub fn max_shift(&self) -> f64 {
        self.max_shift
    }

    /// The source position the map samples for output pixel `(x, y)`, as quantised in the LUT.
    pub fn source(&self, x: u32, y: u32) -> (f64, f64) {
        let i = y as usize * self.width as usize + x as usize;
        let (idx, f) = (self.index[i], self.frac[i]);
        (
            (idx % self.width) as f64 + (f & 0xff) as f64 / ONE as f64,
            (idx / self.width) as f64 + (f >> 8) as f64 / ONE as f64,
        )
    }

    fn check(
        &self,
        what: &str,
        channels: usize,
        src: &[u8],
        dst: &[u8],
    ) -> Result<(), ImagingError> {
        let expected = channels * self.index.len();
        for (name, len) in [("source", src.len()), ("output", dst.len())] {
            if len != expected {
                return Err(ImagingError::BufferLength {
                    what: format!(
                        "{what} {name} of the {}x{} undistortion map",
                        self.width, self.height
                    ),
                    expected,
                    actual: len,
                });
            }
        }
        Ok(())
    }

    fn use_avx2(&self) -> bool {
        #[cfg(target_arch = "x86_64")]
        if !self.baseline_only && std::arch::is_x86_feature_detected!("avx2") {
            return true;
        }
        false
    }

    /// Corrects a gray8 frame of the map's size into `dst`.
    pub fn remap_gray(&self, src: &[u8], dst: &mut [u8]) -> Result<(), ImagingError> {
        self.check("gray", 1, src, dst)?;
        let w = self.width as usize;
        let mut done = 0;
        #[cfg(target_arch = "x86_64")]
        if self.use_avx2() {
            // SAFETY: AVX2 is present; `new` keeps every index within the bounds the kernel's
            // gathers need (see `avx2::remap_gray`) and `check` matched the buffer lengths.
            done = unsafe { avx2::remap_gray(src, w, &self.index, &self.frac, dst) };
        }
        remap_gray_scalar(
            src,
            w,
            &self.index[done..],
            &self.frac[done..],
            &mut dst[done..],
        );
        Ok(())
    }

    /// Corrects a packed RGB8 frame of the map's size into `dst`.
    pub fn remap_rgb(&self, src: &[u8], dst: &mut [u8]) -> Result<(), ImagingError> {
        self.check("rgb", 3, src, dst)?;
        let w = self.width as usize;
        let mut done = 0;
        #[cfg(target_arch = "x86_64")]
        if self.use_avx2() {
            // SAFETY: as in `remap_gray`.
            done = unsafe { avx2::remap_rgb(src, w, &self.index, &self.frac, dst) };
        }
        remap_rgb_scalar(
            src,
            w,
            &self.index[done..],
            &self.frac[done..],
            &mut dst[3 * done..],
        );
        Ok(())
    }
}

/// The portable gray kernel (and the tail of the AVX2 one).
fn remap_gray_scalar(src: &[u8], w: usize, index: &[u32], frac: &[u16], dst: &mut [u8]) {
    for ((out, &idx), &f) in dst.iter_mut().zip(index).zip(frac) {
        let i = idx as usize;
        // One slice covers the 2x2 block, so one bounds check a pixel.
        let b = &src[i..i + w + 2];
        *out = lerp2(
            b[0],
            b[1],
            b[w],
            b[w + 1],
            (f & 0xff) as u32,
            (f >> 8) as u32,
        );
    }
}

/// The portable RGB kernel (and the tail of the AVX2 one).
fn remap_rgb_scalar(src: &[u8], w: usize, index: &[u32], frac: &[u16], dst: &mut [u8]) {
    let stride = 3 * w;
    for ((out, &idx), &f) in dst.chunks_exact_mut(3).zip(index).zip(frac) {
        let i = 3 * idx as usize;
        let b = &src[i..i + stride + 6];
        let (fx, fy) = ((f & 0xff) as u32, (f >> 8) as u32);
        for c in 0..3 {
            out[c] = lerp2(b[c], b[c + 3], b[stride + c], b[stride + c + 3], fx, fy);
        }
    }
}

/// AVX2 kernels, 8 output pixels a step: the 2x2 neighbourhoods are fetched with 32-bit gathers
/// and interpolated with `madd` on 16-bit pairs, exactly as [`lerp2`] does (bit-identical).
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::{ONE, ROUND, WEIGHT_SHIFT};

    /// Weights `(1 - f) | f << 16` for x and y from packed fractions, as 16-bit pairs.
    #[inline(always)]
    unsafe fn weights(frac: *const u16) -> (__m256i, __m256i) {
        let f = _mm256_cvtepu16_epi32(_mm_loadu_si128(frac as *const __m128i));
        let one = _mm256_set1_epi32(ONE as i32);
        let fx = _mm256_and_si256(f, _mm256_set1_epi32(0xff));
        let fy = _mm256_srli_epi32::<8>(f);
        (
            _mm256_or_si256(_mm256_sub_epi32(one, fx), _mm256_slli_epi32::<16>(fx)),
            _mm256_or_si256(_mm256_sub_epi32(one, fy), _mm256_slli_epi32::<16>(fy)),
        )
    }

    /// `(top * (1 - fy) + bottom * fy + round) >> 14` from the horizontal sums, 16-bit pairs.
    #[inline(always)]
    unsafe fn vertical(top: __m256i, bottom: __m256i, wy: __m256i) -> __m256i {
        // Both sums are at most 255 * 128 < 2^15: they fit the signed 16-bit lanes of `madd`.
        let tb = _mm256_or_si256(top, _mm256_slli_epi32::<16>(bottom));
        let v = _mm256_madd_epi16(tb, wy);
        _mm256_srli_epi32::<{ WEIGHT_SHIFT as i32 }>(_mm256_add_epi32(
            v,
            _mm256_set1_epi32(ROUND as i32),
        ))
    }

    /// Returns how many output pixels it wrote (a multiple of 8); the caller does the rest.
    ///
    /// # Safety
    /// AVX2 must be available; `index.len() == frac.len() == dst.len()`, `src.len() = w * h`, and
    /// every index `y0 * w + x0` has `x0 <= w - 2`, `y0 <= h - 2`, `w >= 2`. The gathers read
    /// `src[i..i + 4]` (ends at most at `(h - 1) w + 1 < w h`) and `src[i + w - 2..i + w + 2]`
    /// (ends at most at `w h - 1`).
    #[target_feature(enable = "avx2")]
    pub unsafe fn remap_gray(
        src: &[u8],
        w: usize,
        index: &[u32],
        frac: &[u16],
        dst: &mut [u8],
    ) -> usize {
        let n = dst.len() / 8 * 8;
        let base = src.as_ptr() as *const i32;
        let lo = _mm256_set1_epi32(0xff);
        let third = _mm256_set1_epi32(0x00ff_0000);
        let below = _mm256_set1_epi32(w as i32 - 2);
        let pick = _mm256_setr_epi8(
            0, 4, 8, 12, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, 0, 4, 8, 12, -1, -1, -1,
            -1, -1, -1, -1, -1, -1, -1, -1, -1,
        );
        let mut k = 0;
        while k < n {
            let idx = _mm256_loadu_si256(index.as_ptr().add(k) as *const __m256i);
            let (wx, wy) = weights(frac.as_ptr().add(k));
            // Bytes [p00, p01, _, _] and [_, _, p10, p11], as 16-bit pairs [p00, p01], [p10, p11].
            let t = _mm256_i32gather_epi32::<1>(base, idx);
            let b = _mm256_i32gather_epi32::<1>(base, _mm256_add_epi32(idx, below));
            let tp = _mm256_or_si256(
                _mm256_and_si256(t, lo),
                _mm256_and_si256(_mm256_slli_epi32::<8>(t), third),
            );
            let bp = _mm256_or_si256(
                _mm256_and_si256(_mm256_srli_epi32::<16>(b), lo),
                _mm256_and_si256(_mm256_srli_epi32::<8>(b), third),
            );
            let v = vertical(_mm256_madd_epi16(tp, wx), _mm256_madd_epi16(bp, wx), wy);
            let packed = _mm256_shuffle_epi8(v, pick);
            let l = _mm_cvtsi128_si32(_mm256_castsi256_si128(packed)) as u32;
            let h = _mm_cvtsi128_si32(_mm256_extracti128_si256::<1>(packed)) as u32;
            dst[k..k + 4].copy_from_slice(&l.to_le_bytes());
            dst[k + 4..k + 8].copy_from_slice(&h.to_le_bytes());
            k += 8;
        }
        n
    }

    /// Bytes 0 and 3 of each lane as a 16-bit pair.
    #[inline(always)]
    unsafe fn pair(v: __m256i, lo: __m256i, third: __m256i) -> __m256i {
        _mm256_or_si256(
            _mm256_and_si256(v, lo),
            _mm256_and_si256(_mm256_srli_epi32::<8>(v), third),
        )
    }

    /// Returns how many output pixels it wrote (a multiple of 8); the caller does the rest.
    ///
    /// # Safety
    /// As [`remap_gray`] with `src.len() = 3 w h` and `dst.len() = 3 * index.len()`. Channel `c`
    /// gathers `src[3 i + c..3 i + c + 4]` (ends at most at `3 (h - 1) w - 1`) and
    /// `src[3 (i + w) + c..3 (i + w) + c + 4]` (ends at most at `3 w h - 1`).
    #[target_feature(enable = "avx2")]
    pub unsafe fn remap_rgb(
        src: &[u8],
        w: usize,
        index: &[u32],
        frac: &[u16],
        dst: &mut [u8],
    ) -> usize {
        let n = index.len() / 8 * 8;
        let base = src.as_ptr() as *const i32;
        let lo = _mm256_set1_epi32(0xff);
        let third = _mm256_set1_epi32(0x00ff_0000);
        let stride = _mm256_set1_epi32(3 * w as i32);
        let pick = _mm256_setr_epi8(
            0, 1, 2, 4, 5, 6, 8, 9, 10, 12, 13, 14, -1, -1, -1, -1, 0, 1, 2, 4, 5, 6, 8, 9, 10, 12,
            13, 14, -1, -1, -1, -1,
        );
        let mut k = 0;
        while k < n {
            let idx = _mm256_loadu_si256(index.as_ptr().add(k) as *const __m256i);
            let idx3 = _mm256_add_epi32(idx, _mm256_slli_epi32::<1>(idx));
            let (wx, wy) = weights(frac.as_ptr().add(k));
            let mut px = _mm256_setzero_si256();
            for c in 0..3 {
                let top = _mm256_add_epi32(idx3, _mm256_set1_epi32(c));
                // Bytes [p00, _, _, p01] of channel c in each lane; likewise one row down.
                let t = _mm256_i32gather_epi32::<1>(base, top);
                let b = _mm256_i32gather_epi32::<1>(base, _mm256_add_epi32(top, stride));
                let v = vertical(
                    _mm256_madd_epi16(pair(t, lo, third), wx),
                    _mm256_madd_epi16(pair(b, lo, third), wx),
                    wy,
                );
                px = match c {
                    0 => v,
                    1 => _mm256_or_si256(px, _mm256_slli_epi32::<8>(v)),
                    _ => _mm256_or_si256(px, _mm256_slli_epi32::<16>(v)),
                };
            }
            let packed = _mm256_shuffle_epi8(px, pick);
            let mut bytes = [0u8; 32];
            _mm256_storeu_si256(bytes.as_mut_ptr() as *mut __m256i, packed);
            dst[3 * k..3 * k + 12].copy_from_slice(&bytes[..12]);
            dst[3 * k + 12..3 * k + 24].copy_from_slice(&bytes[16..28]);
            k += 8;
        }
        n
    }
}

/// Integer part (clamped so that its right/lower neighbour exists) and 7-bit fraction of a source
/// coordinate; positions outside the frame take the nearest edge.
fn split(s: f64, size: u32) -> (u32, u8) {
    let max = (size - 1) as f64;
    let s = s.clamp(0.0, max);
    let i = (s.floor() as u32).min(size - 2);
    let f = ((s - i as f64) * ONE as f64).round() as u32;
    (i, f.min(ONE) as u8)
}

/// Bilinear interpolation with fixed-point fractions `fx`, `fy` in 0..=128; weights sum to 2^14.
#[inline(always)]
fn lerp2(p00: u8, p01: u8, p10: u8, p11: u8, fx: u32, fy: u32) -> u8 {
    let (gx, gy) = (ONE - fx, ONE - fy);
    let top = p00 as u32 * gx + p01 as u32 * fx;
    let bottom = p10 as u32 * gx + p11 as u32 * fx;
    ((top * gy + bottom * fy + ROUND) >> WEIGHT_SHIFT) as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    fn barrel() -> LensModel {
        LensModel {
            fx: 300.0,
            fy: 300.0,
            cx: 159.5,
            cy: 119.5,
            k1: -0.06,
            k2: 0.0,
            p1: 0.0,
            p2: 0.0,
            k3: 0.0,
        }
    }

    fn general() -> LensModel {
        LensModel {
            fx: 310.0,
            fy: 305.0,
            cx: 161.2,
            cy: 118.7,
            k1: -0.08,
            k2: 0.015,
            p1: 0.0012,
            p2: -0.0008,
            k3: 0.0,
        }
    }

    #[test]
    fn closed_form_values() {
        // Pure radial: a point at normalised (0.3, -0.4) has r^2 = 0.25, factor 1 - 0.06 * 0.25.
        let l = barrel();
        let (u, v) = l.distort_pixel(159.5 + 0.3 * 300.0, 119.5 - 0.4 * 300.0);
        assert!((u - (159.5 + 90.0 * 0.985)).abs() < 1e-12, "{u}");
        assert!((v - (119.5 - 120.0 * 0.985)).abs() < 1e-12, "{v}");
        // The principal point never moves.
        assert_eq!(l.distort_pixel(159.5, 119.5), (159.5, 119.5));
        // Tangential only, at x = 0.5, y = 0.25: r^2 = 0.3125,
        // x' = 0.5 + 2 p1 0.125 + p2 (0.3125 + 0.5), y' = 0.25 + p1 (0.3125 + 0.125) + 2 p2 0.125.
        let t = LensModel {
            fx: 1.0,
            fy: 1.0,
            cx: 0.0,
            cy: 0.0,
            k1: 0.0,
            k2: 0.0,
            p1: 0.01,
            p2: 0.02,
            k3: 0.0,
        };
        let (x, y) = t.distort_normalised(0.5, 0.25);
        assert!((x - (0.5 + 0.0025 + 0.02 * 0.8125)).abs() < 1e-15, "{x}");
        assert!((y - (0.25 + 0.01 * 0.4375 + 0.005)).abs() < 1e-15, "{y}");
        // k2 alone: factor 1 + k2 r^4 at r = 1.
        let k2 = LensModel { k2: 0.1, ..t };
        let k2 = LensModel {
            p1: 0.0,
            p2: 0.0,
            k3: 0.0,
            ..k2
        };
        assert!((k2.distort_normalised(0.6, 0.8).0 - 0.6 * 1.1).abs() < 1e-15);
    }

    /// Values printed by OpenCV 5.1.0 (`pip install opencv-python-headless numpy`) for the lens
    /// of [`general`], with this script:
    ///
    /// ```text
    /// import cv2, numpy as np
    /// K = np.array([[310.0, 0, 161.2], [0, 305.0, 118.7], [0, 0, 1]])
    /// D = np.array([-0.08, 0.015, 0.0012, -0.0008])
    /// pts = np.array([[[0.0, 0.0]], [[319.0, 239.0]], [[40.5, 200.25]], [[250.0, 30.0]], [[161.2, 118.7]]])
    /// und = cv2.undistortPoints(pts, K, D, P=K, criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14))
    /// for p, u in zip(pts[:, 0], und[:, 0]):
    ///     print("undistortPoints (%.2f, %.2f) -> (%.10f, %.10f)" % (p[0], p[1], u[0], u[1]))
    /// for u, v in [(0.0, 0.0), (319.0, 239.0), (100.0, 60.0)]:
    ///     x, y = (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]
    ///     img, _ = cv2.projectPoints(np.array([[x, y, 1.0]]), np.zeros(3), np.zeros(3), K, D)
    ///     print("projectPoints (%.1f, %.1f) -> (%.10f, %.10f)" % (u, v, img[0, 0, 0], img[0, 0, 1]))
    /// mx, my = cv2.initUndistortRectifyMap(K, D, None, K, (320, 240), cv2.CV_32FC1)
    /// for (u, v) in [(0, 0), (319, 239), (100, 60), (300, 10)]:
    ///     print("initUndistortRectifyMap (%d, %d) -> (%.6f, %.6f)" % (u, v, mx[v, u], my[v, u]))
    /// ```
    #[test]
    fn opencv_reference_values() {
        let lens = general();
        // undistortPoints: camera pixel -> ideal pixel.
        for (d, i) in [
            ((0.0, 0.0), (-5.4128362300, -4.2418613376)),
            ((319.0, 239.0), (324.3888376940, 242.8542132468)),
            ((40.5, 200.25), (38.5529505580, 201.5190564373)),
            ((250.0, 30.0), (251.3472679726, 28.6336346213)),
            ((161.2, 118.7), (161.2000000000, 118.7000000000)),
        ] {
            let (u, v) = lens.undistort_pixel(d.0, d.1).expect("converges");
            assert!(
                (u - i.0).abs() < 1e-6 && (v - i.1).abs() < 1e-6,
                "{d:?}: {u} {v}"
            );
        }
        // projectPoints: ideal pixel -> camera pixel.
        for (i, d) in [
            ((0.0, 0.0), (4.9218255998, 3.8556374972)),
            ((319.0, 239.0), (314.0900595629, 235.4870479772)),
            ((100.0, 60.0), (100.3569497708, 60.3882715370)),
        ] {
            let (u, v) = lens.distort_pixel(i.0, i.1);
            assert!(
                (u - d.0).abs() < 1e-9 && (v - d.1).abs() < 1e-9,
                "{i:?}: {u} {v}"
            );
        }
        // initUndistortRectifyMap (float32 maps, newCameraMatrix = K) against the remap LUT.
        let map = UndistortMap::new(&lens, 320, 240).unwrap();
        for ((x, y), (mx, my)) in [
            ((0, 0), (4.921825, 3.855638)),
            ((319, 239), (314.090057, 235.487045)),
            ((100, 60), (100.356949, 60.388271)),
            ((300, 10), (296.287476, 12.963684)),
        ] {
            let (u, v) = lens.distort_pixel(x as f64, y as f64);
            assert!(
                (u - mx).abs() < 1e-5 && (v - my).abs() < 1e-5,
                "{x},{y}: {u} {v}"
            );
            let (su, sv) = map.source(x, y);
            let step = 0.5 / ONE as f64 + 1e-5;
            assert!(
                (su - mx).abs() <= step && (sv - my).abs() <= step,
                "{x},{y}: {su} {sv}"
            );
        }
    }

    #[test]
    fn undistort_inverts_distort_everywhere_in_the_frame() {
        for lens in [barrel(), general()] {
            let mut worst = 0f64;
            for v in (0..240).step_by(7) {
                for u in (0..320).step_by(7) {
                    let (du, dv) = lens.distort_pixel(u as f64, v as f64);
                    let (iu, iv) = lens.undistort_pixel(du, dv).expect("converges");
                    worst = worst.max((iu - u as f64).hypot(iv - v as f64));
                }
            }
            assert!(worst < 1e-9, "{lens:?}: {worst}");
        }
    }

    /// A lens with k3: the forward model against OpenCV's formula written out here, with exact
    /// values at hand-computed points, Newton's inverse, and the remap LUT.
    #[test]
    fn k3_is_the_sixth_order_radial_term() {
        let lens = LensModel {
            k3: -0.012,
            ..general()
        };
        // Closed form: x (1 + k1 r^2 + k2 r^4 + k3 r^6) + tangential terms.
        let closed = |u: f64, v: f64| {
            let (x, y) = ((u - lens.cx) / lens.fx, (v - lens.cy) / lens.fy);
            let r2 = x * x + y * y;
            let radial = 1.0 + lens.k1 * r2 + lens.k2 * r2.powi(2) + lens.k3 * r2.powi(3);
            let xd = x * radial + 2.0 * lens.p1 * x * y + lens.p2 * (r2 + 2.0 * x * x);
            let yd = y * radial + lens.p1 * (r2 + 2.0 * y * y) + 2.0 * lens.p2 * x * y;
            (lens.fx * xd + lens.cx, lens.fy * yd + lens.cy)
        };
        let mut worst = 0f64;
        for v in (0..240).step_by(5) {
            for u in (0..320).step_by(5) {
                let (a, b) = lens.distort_pixel(u as f64, v as f64);
                let (c, d) = closed(u as f64, v as f64);
                worst = worst.max((a - c).abs()).max((b - d).abs());
                let (iu, iv) = lens.undistort_pixel(a, b).expect("converges");
                assert!((iu - u as f64).hypot(iv - v as f64) < 1e-9, "{u},{v}");
            }
        }
        assert!(worst < 1e-10, "{worst}");
        // Unit intrinsics, only k3 = 0.1: x = 0.5 goes to 0.5 (1 + 0.1 / 64) = 0.50078125.
        let unit = LensModel {
            fx: 1.0,
            fy: 1.0,
            cx: 0.0,
            cy: 0.0,
            k1: 0.0,
            k2: 0.0,
            p1: 0.0,
            p2: 0.0,
            k3: 0.1,
        };
        assert_eq!(unit.distort_pixel(0.5, 0.0), (0.50078125, 0.0));
        assert_eq!(unit.distort_pixel(0.0, -0.5), (0.0, -0.50078125));
        // The LUT samples where the model says.
        let map = UndistortMap::new(&lens, 320, 240).unwrap();
        let without = UndistortMap::new(&general(), 320, 240).unwrap();
        let (su, sv) = map.source(319, 239);
        let (du, dv) = lens.distort_pixel(319.0, 239.0);
        assert!(
            (su - du).abs() <= 0.5 / ONE as f64 + 1e-9
                && (sv - dv).abs() <= 0.5 / ONE as f64 + 1e-9
        );
        assert_ne!(
            map.source(319, 239),
            without.source(319, 239),
            "k3 moves the corner"
        );
    }

    #[test]
    fn the_fold_of_a_strong_barrel_is_reported() {
        // x (1 + k1 x^2) peaks at x = 1/sqrt(-3 k1); a distorted radius beyond the peak has no
        // ideal point.
        let l = LensModel {
            fx: 1.0,
            fy: 1.0,
            cx: 0.0,
            cy: 0.0,
            k1: -0.5,
            k2: 0.0,
            p1: 0.0,
            p2: 0.0,
            k3: 0.0,
        };
        let peak = 1.0 / (1.5f64).sqrt();
        let top = peak * (1.0 - 0.5 * peak * peak);
        assert!(l.undistort_pixel(top * 0.9, 0.0).is_some());
        assert!(l.undistort_pixel(top * 1.1, 0.0).is_none());
    }

    #[test]
    fn table_round_trip_and_errors() {
        let lens = general();
        let t = lens.to_toml_table();
        assert_eq!(
            LensModel::from_toml_table(&t, "x.toml").unwrap(),
            Some(lens)
        );

        let text = "model = \"opencv_radial\"\nfx = 300\nfy = 300.0\ncx = 159.5\ncy = 119.5\nk1 = -0.06\nrational = 1\n";
        let t: toml::Table = text.parse().unwrap();
        let l = LensModel::from_toml_table(&t, "x.toml").unwrap();
        assert_eq!(
            l,
            Some(barrel()),
            "an unknown key that is no distortion term is logged"
        );

        let bad = |text: &str| {
            let t: toml::Table = text.parse().unwrap();
            LensModel::from_toml_table(&t, "cam.toml")
                .unwrap_err()
                .to_string()
        };
        let e = bad("model = \"fisheye\"\nfx = 1\nfy = 1\ncx = 0\ncy = 0\n");
        assert!(e.contains("cam.toml") && e.contains("fisheye"), "{e}");
        let e = bad("model = \"opencv_radial\"\nfx = 1\nfy = 1\ncx = 0\n");
        assert!(e.contains("missing cy"), "{e}");
        let e = bad("model = \"opencv_radial\"\nfx = -1\nfy = 1\ncx = 0\ncy = 0\n");
        assert!(e.contains("fx = -1"), "{e}");
        let e = bad("model = \"opencv_radial\"\nfx = 1\nfy = 1\ncx = 0\ncy = 0\nk1 = \"big\"\n");
        assert!(e.contains("k1 must be a number"), "{e}");
        let e = bad("fx = 1\n");
        assert!(e.contains("model"), "{e}");
        // model = "none" means no correction, and takes no parameters.
        let t: toml::Table = "model = \"none\"\n".parse().unwrap();
        assert_eq!(LensModel::from_toml_table(&t, "x.toml").unwrap(), None);
        let e = bad("model = \"none\"\nk1 = -0.1\n");
        assert!(e.contains("none") && e.contains("k1"), "{e}");
        // A term the model lacks is refused by name unless it is zero; k3 is read.
        for term in ["k4", "k5", "k6", "s1", "s2", "s3", "s4", "taux", "tauy"] {
            let e = bad(&format!(
                "model = \"opencv_radial\"\nfx = 1\nfy = 1\ncx = 0\ncy = 0\n{term} = 0.001\n"
            ));
            assert!(e.contains(term) && e.contains("refusing"), "{e}");
            let t: toml::Table = format!(
                "model = \"opencv_radial\"\nfx = 1\nfy = 1\ncx = 0\ncy = 0\n{term} = 0.0\n"
            )
            .parse()
            .unwrap();
            assert!(LensModel::from_toml_table(&t, "x.toml").unwrap().is_some());
        }
        let t: toml::Table =
            "model = \"opencv_radial\"\nfx = 1\nfy = 1\ncx = 0\ncy = 0\nk3 = 0.25\n"
                .parse()
                .unwrap();
        let l = LensModel::from_toml_table(&t, "x.toml").unwrap().unwrap();
        assert_eq!(l.k3, 0.25);
        assert!(!l.is_ideal());
        let back = LensModel::from_toml_table(&l.to_toml_table(), "x.toml").unwrap();
        assert_eq!(back, Some(l));

        let profile: toml::Table = format!(
            "[camera]\nmodel = \"FO323C\"\n[lens]\n{}",
            toml::to_string(&lens.to_toml_table()).unwrap()
        )
        .parse()
        .unwrap();
        assert_eq!(
            LensModel::from_profile_tables(&profile, "p.toml").unwrap(),
            Some(Some(lens))
        );
        let none: toml::Table = "[camera]\nmodel = \"x\"\n".parse().unwrap();
        assert_eq!(
            LensModel::from_profile_tables(&none, "p.toml").unwrap(),
            None
        );
        let off: toml::Table = "[lens]\nmodel = \"none\"\n".parse().unwrap();
        assert_eq!(
            LensModel::from_profile_tables(&off, "p.toml").unwrap(),
            Some(None),
            "model = none: a table that says no correction"
        );
        let wrong: toml::Table = "lens = 3\n".parse().unwrap();
        let e = LensModel::from_profile_tables(&wrong, "p.toml").unwrap_err();
        assert!(
            e.to_string().contains("p.toml: [lens] must be a table"),
            "{e}"
        );
    }

    #[test]
    fn map_sources_are_the_model_within_the_fixed_point_step() {
        let lens = general();
        let map = UndistortMap::new(&lens, 320, 240).unwrap();
        assert_eq!(map.outside(), 0, "a barrel lens keeps every source inside");
        let mut worst = 0f64;
        for y in 0..240 {
            for x in 0..320 {
                let (sx, sy) = map.source(x, y);
                let (ex, ey) = lens.distort_pixel(x as f64, y as f64);
                worst = worst.max((sx - ex).abs()).max((sy - ey).abs());
            }
        }
        assert!(worst <= 0.5 / ONE as f64 + 1e-12, "{worst}");
        assert!(
            map.max_shift() > 5.0 && map.max_shift() < 12.0,
            "{}",
            map.max_shift()
        );
    }

    /// Second implementation: floating-point bilinear sampling at the exact model position.
    fn reference_sample(
        src: &[u8],
        w: usize,
        h: usize,
        c: usize,
        ch: usize,
        x: f64,
        y: f64,
    ) -> f64 {
        let x = x.clamp(0.0, (w - 1) as f64);
        let y = y.clamp(0.0, (h - 1) as f64);
        let (x0, y0) = (
            (x.floor() as usize).min(w - 2),
            (y.floor() as usize).min(h - 2),
        );
        let (ax, ay) = (x - x0 as f64, y - y0 as f64);
        let p = |xx: usize, yy: usize| src[(yy * w + xx) * c + ch] as f64;
        (1.0 - ay) * ((1.0 - ax) * p(x0, y0) + ax * p(x0 + 1, y0))
            + ay * ((1.0 - ax) * p(x0, y0 + 1) + ax * p(x0 + 1, y0 + 1))
    }

    #[test]
    fn remap_matches_a_floating_point_reference() {
        use rand::{Rng, SeedableRng};
        let (w, h) = (64usize, 48usize);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(81);
        // Smooth content, so the 1/256 px position quantisation moves values by far less than 1.
        let phase: f64 = rng.gen();
        let gray: Vec<u8> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                (127.5 + 120.0 * (0.21 * x + 0.13 * y + phase).sin()) as u8
            })
            .collect();
        let rgb: Vec<u8> = gray
            .iter()
            .flat_map(|&g| [g, 255 - g, g / 2 + rng.gen_range(0..3)])
            .collect();
        // Strong pincushion too, so that edge clamping is exercised.
        for lens in [
            LensModel {
                fx: 60.0,
                fy: 62.0,
                cx: 31.5,
                cy: 23.5,
                k1: -0.06,
                k2: 0.0,
                p1: 0.001,
                p2: 0.0,
                k3: 0.0,
            },
            LensModel {
                fx: 60.0,
                fy: 62.0,
                cx: 30.0,
                cy: 25.0,
                k1: 0.2,
                k2: 0.05,
                p1: 0.0,
                p2: -0.002,
                k3: 0.0,
            },
        ] {
            let map = UndistortMap::new(&lens, w as u32, h as u32).unwrap();
            let mut out = vec![0; w * h];
            map.remap_gray(&gray, &mut out).unwrap();
            let mut out3 = vec![0; 3 * w * h];
            map.remap_rgb(&rgb, &mut out3).unwrap();
            let mut worst = 0f64;
            for y in 0..h {
                for x in 0..w {
                    let (sx, sy) = lens.distort_pixel(x as f64, y as f64);
                    let g = reference_sample(&gray, w, h, 1, 0, sx, sy);
                    worst = worst.max((out[y * w + x] as f64 - g).abs());
                    for ch in 0..3 {
                        let r = reference_sample(&rgb, w, h, 3, ch, sx, sy);
                        worst = worst.max((out3[(y * w + x) * 3 + ch] as f64 - r).abs());
                    }
                }
            }
            assert!(worst < 1.0, "{lens:?}: {worst}");
            if lens.k1 > 0.0 {
                assert!(map.outside() > 0);
            }
        }
    }

    #[test]
    fn vector_kernels_match_the_portable_ones() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(82);
        // Odd sizes (tails), edge clamping on both sides (pincushion), tangential terms.
        for (w, h, k1, p1) in [
            (37u32, 23u32, -0.07, 0.002),
            (64, 48, 0.25, -0.003),
            (2, 2, 0.1, 0.0),
            (320, 240, -0.06, 0.0),
        ] {
            let lens = LensModel {
                fx: w as f64,
                fy: w as f64 * 1.02,
                cx: w as f64 / 2.0 - 0.3,
                cy: h as f64 / 2.0 + 0.2,
                k1,
                k2: 0.01,
                p1,
                p2: 0.001,
                k3: 0.0,
            };
            let n = (w * h) as usize;
            let gray: Vec<u8> = (0..n).map(|_| rng.gen()).collect();
            let rgb: Vec<u8> = (0..3 * n).map(|_| rng.gen()).collect();
            let fast = UndistortMap::new(&lens, w, h).unwrap();
            let slow = fast.clone().baseline_only(true);
            let (mut a, mut b) = (vec![0; n], vec![1; n]);
            fast.remap_gray(&gray, &mut a).unwrap();
            slow.remap_gray(&gray, &mut b).unwrap();
            assert_eq!(a, b, "gray {w}x{h}");
            let (mut a, mut b) = (vec![0; 3 * n], vec![1; 3 * n]);
            fast.remap_rgb(&rgb, &mut a).unwrap();
            slow.remap_rgb(&rgb, &mut b).unwrap();
            assert_eq!(a, b, "rgb {w}x{h}");
        }
    }

    #[test]
    fn ideal_lens_is_the_identity_and_sizes_are_checked() {
        let lens = LensModel {
            k1: 0.0,
            ..barrel()
        };
        assert!(lens.is_ideal());
        let map = UndistortMap::new(&lens, 320, 240).unwrap();
        let src: Vec<u8> = (0..320 * 240).map(|i| (i * 7 % 251) as u8).collect();
        let mut dst = vec![0; src.len()];
        map.remap_gray(&src, &mut dst).unwrap();
        assert_eq!(dst, src);
        let e = map.remap_gray(&src[1..], &mut dst).unwrap_err().to_string();
        assert!(e.contains("320x240") && e.contains("76799"), "{e}");
        let e = map.remap_rgb(&src, &mut dst).unwrap_err();
        assert!(matches!(e, ImagingError::BufferLength { .. }));
        assert!(matches!(
            UndistortMap::new(&lens, 1, 240),
            Err(UndistortError::FrameTooSmall { .. })
        ));
        let nan = LensModel {
            k2: f64::NAN,
            ..barrel()
        };
        assert!(UndistortMap::new(&nan, 320, 240).is_err());
    }
}
