//! Flat-field (illumination) correction as industrial cameras do it, `corrected = clamp((raw -
//! dark) * gain)`, with a per-pixel gain map and an optional dark frame, and its fused application
//! inside the demosaicing pass. The on-disk profile is in [`super::profile`].
//!
//! Gains are fixed point **Q4.12** in a `u16`: gain = value / 4096, so 1.0 is 4096, the step is
//! 1/4096 (a 0.06 LSB error at full scale, well under the 8-bit quantisation) and the largest gain is
//! 65535/4096 = 15.9998, far beyond what vignetting or an uneven LED ring needs. The product is
//! rounded to nearest: `(v * g + 2048) >> 12`, then clamped to 255.
//!
//! A map has one gain per pixel (`channels == 1`): for a Bayer frame that is one gain per Bayer
//! site, applied to the raw data before demosaicing; for gray8 one per pixel; for RGB output (rgb8
//! frames, or YUV420P after conversion) the same gain for the pixel's three channels. A map with
//! `channels == 3` holds a gain per RGB channel and corrects RGB output only.

use super::bayer::Demosaicer;
use super::{BayerPattern, DemosaicMethod, ImagingError, PixelFormat};

/// Fractional bits of the Q4.12 gains.
pub const GAIN_FRAC_BITS: u32 = 12;
/// Q4.12 value of a gain of 1.0.
pub const GAIN_ONE: u16 = 1 << GAIN_FRAC_BITS;
/// Largest gain the Q4.12 format holds.
pub const GAIN_MAX: f64 = u16::MAX as f64 / GAIN_ONE as f64;

/// Applies one Q4.12 gain to a dark-subtracted value.
#[inline(always)]
fn scale(v: u8, gain: u16) -> u8 {
    // `(v * g + 2048) >> 12` as 16-bit lanes: with `v << 4` (fits 12 bits) the product's high half
    // is `v * g >> 12` and bit 15 of its low half is the rounding bit; the vectoriser maps this to
    // pmulhuw/pmullw, where a 32-bit product would not vectorise well.
    let v16 = (v as u16) << (16 - GAIN_FRAC_BITS);
    let hi = ((v16 as u32 * gain as u32) >> 16) as u16;
    let lo = v16.wrapping_mul(gain);
    (hi + (lo >> 15)).min(255) as u8
}

/// Corrects `src` into `dst` with gains (and dark values) of the same length.
#[inline(always)]
fn correct_slice(src: &[u8], dst: &mut [u8], gains: &[u16], dark: Option<&[u8]>) {
    match dark {
        Some(dark) => {
            for (((o, &s), &g), &d) in dst.iter_mut().zip(src).zip(gains).zip(dark) {
                *o = scale(s.saturating_sub(d), g);
            }
        }
        None => {
            for ((o, &s), &g) in dst.iter_mut().zip(src).zip(gains) {
                *o = scale(s, g);
            }
        }
    }
}

/// [`correct_slice`] on a whole frame, in the AVX2 build where the CPU has it (16 lanes of the
/// 16-bit multiply instead of 8).
fn correct_frame(src: &[u8], dst: &mut [u8], gains: &[u16], dark: Option<&[u8]>) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has just been checked to support AVX2.
        unsafe { correct_frame_avx2(src, dst, gains, dark) };
        return;
    }
    correct_slice(src, dst, gains, dark)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn correct_frame_avx2(src: &[u8], dst: &mut [u8], gains: &[u16], dark: Option<&[u8]>) {
    correct_slice(src, dst, gains, dark)
}

/// A per-pixel gain map with an optional dark frame, for frames of one size.
#[derive(Debug, Clone, PartialEq)]
pub struct FlatField {
    width: u32,
    height: u32,
    channels: usize,
    /// Q4.12 gains, `channels` per pixel, row by row.
    gains: Vec<u16>,
    /// Dark values subtracted before the gain, laid out like `gains`.
    dark: Option<Vec<u8>>,
}

impl FlatField {
    /// A map that changes nothing (all gains 1.0, no dark frame).
    pub fn identity(width: u32, height: u32, channels: usize) -> Result<Self, ImagingError> {
        let len = map_len(width, height, channels)?;
        Ok(FlatField {
            width,
            height,
            channels,
            gains: vec![GAIN_ONE; len],
            dark: None,
        })
    }

    /// Builds a map from floating-point gains (`channels` per pixel, row by row), each finite,
    /// positive and at most [`GAIN_MAX`], and an optional dark frame of the same layout.
    pub fn from_gains(
        width: u32,
        height: u32,
        channels: usize,
        gains: &[f32],
        dark: Option<Vec<u8>>,
    ) -> Result<Self, ImagingError> {
        let len = map_len(width, height, channels)?;
        check_map_len("gain map", width, height, channels, len, gains.len())?;
        let fixed = gains
            .iter()
            .enumerate()
            .map(|(i, &g)| gain_to_fixed(g as f64, width, channels, i))
            .collect::<Result<Vec<u16>, _>>()?;
        Self::from_fixed(width, height, channels, fixed, dark)
    }

    /// Builds a map from Q4.12 gains (none may be 0) and an optional dark frame.
    pub fn from_fixed(
        width: u32,
        height: u32,
        channels: usize,
        gains: Vec<u16>,
        dark: Option<Vec<u8>>,
    ) -> Result<Self, ImagingError> {
        let len = map_len(width, height, channels)?;
        check_map_len("gain map", width, height, channels, len, gains.len())?;
        if let Some(i) = gains.iter().position(|&g| g == 0) {
            return Err(invalid_gain(width, channels, i, 0.0, "zero"));
        }
        if let Some(dark) = &dark {
            check_map_len("dark frame", width, height, channels, len, dark.len())?;
        }
        Ok(FlatField {
            width,
            height,
            channels,
            gains,
            dark,
        })
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    /// Gains per pixel: 1 (per raw pixel / Bayer site) or 3 (per RGB channel).
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// The Q4.12 gains, `channels` per pixel, row by row.
    pub fn gains(&self) -> &[u16] {
        &self.gains
    }

    pub fn dark(&self) -> Option<&[u8]> {
        self.dark.as_deref()
    }

    /// Gain `i` as a number.
    pub fn gain(&self, i: usize) -> Option<f64> {
        self.gains.get(i).map(|&g| g as f64 / GAIN_ONE as f64)
    }

    /// Whether this map can correct frames of `format` (a per-channel map needs RGB output).
    pub fn supports(&self, format: PixelFormat) -> bool {
        match format {
            PixelFormat::Bayer8(_) | PixelFormat::Gray8 => self.channels == 1,
            PixelFormat::Rgb8 | PixelFormat::Yuv420p => true,
        }
    }

    pub(crate) fn check_frame(
        &self,
        format: PixelFormat,
        width: u32,
        height: u32,
    ) -> Result<(), ImagingError> {
        if (width, height) != (self.width, self.height) {
            return Err(ImagingError::SizeMismatch {
                what: format!(
                    "{format} frame (flat field is {}x{})",
                    self.width, self.height
                ),
                expected_w: self.width,
                expected_h: self.height,
                actual_w: width,
                actual_h: height,
            });
        }
        if !self.supports(format) {
            return Err(ImagingError::FlatFieldFormat {
                channels: self.channels,
                format,
            });
        }
        Ok(())
    }

    /// Corrects raw row `y` (one value a pixel: a Bayer or gray8 row) into `dst`.
    #[inline(always)]
    pub(crate) fn correct_row(&self, y: usize, src: &[u8], dst: &mut [u8]) {
        let w = self.width as usize;
        let gains = &self.gains[y * w..][..w];
        let dark = self.dark.as_deref().map(|d| &d[y * w..][..w]);
        correct_slice(src, dst, gains, dark);
    }

    /// Corrects a one-value-a-pixel frame (raw Bayer or gray8) of the map's size into `out`.
    pub fn apply_raw(&self, raw: &[u8], out: &mut [u8]) -> Result<(), ImagingError> {
        if self.channels != 1 {
            return Err(ImagingError::FlatFieldFormat {
                channels: self.channels,
                format: PixelFormat::Gray8,
            });
        }
        let len = self.gains.len();
        check_map_len("raw frame", self.width, self.height, 1, len, raw.len())?;
        check_map_len(
            "corrected frame",
            self.width,
            self.height,
            1,
            len,
            out.len(),
        )?;
        correct_frame(raw, out, &self.gains, self.dark.as_deref());
        Ok(())
    }

    /// Corrects packed RGB8 in place: per pixel (`channels == 1`) or per channel (`channels == 3`).
    pub fn apply_rgb_in_place(&self, rgb: &mut [u8]) -> Result<(), ImagingError> {
        let pixels = self.width as usize * self.height as usize;
        check_map_len(
            "RGB frame",
            self.width,
            self.height,
            3,
            3 * pixels,
            rgb.len(),
        )?;
        if self.channels == 3 {
            for (row, y) in rgb.chunks_exact_mut(3 * self.width as usize).zip(0..) {
                let n = row.len();
                let gains = &self.gains[y * n..][..n];
                let dark = self.dark.as_deref().map(|d| &d[y * n..][..n]);
                match dark {
                    Some(dark) => {
                        for ((v, &g), &d) in row.iter_mut().zip(gains).zip(dark) {
                            *v = scale(v.saturating_sub(d), g);
                        }
                    }
                    None => {
                        for (v, &g) in row.iter_mut().zip(gains) {
                            *v = scale(*v, g);
                        }
                    }
                }
            }
        } else {
            let dark = self.dark.as_deref();
            for (i, px) in rgb.chunks_exact_mut(3).enumerate() {
                let g = self.gains[i];
                let d = dark.map_or(0, |d| d[i]);
                for v in px {
                    *v = scale(v.saturating_sub(d), g);
                }
            }
        }
        Ok(())
    }
}

fn map_len(width: u32, height: u32, channels: usize) -> Result<usize, ImagingError> {
    if width == 0 || height == 0 {
        return Err(ImagingError::EmptyFrame { width, height });
    }
    if channels != 1 && channels != 3 {
        return Err(ImagingError::FlatFieldChannels { channels });
    }
    Ok(width as usize * height as usize * channels)
}

fn check_map_len(
    what: &str,
    width: u32,
    height: u32,
    channels: usize,
    expected: usize,
    actual: usize,
) -> Result<(), ImagingError> {
    if expected != actual {
        return Err(ImagingError::BufferLength {
            what: format!("{what} of {width}x{height} with {channels} value(s) a pixel"),
            expected,
            actual,
        });
    }
    Ok(())
}

fn invalid_gain(
    width: u32,
    channels: usize,
    i: usize,
    value: f64,
    reason: &'static str,
) -> ImagingError {
    let pixel = i / channels;
    ImagingError::InvalidGain {
        x: (pixel % width as usize) as u32,
        y: (pixel / width as usize) as u32,
        channel: i % channels,
        value,
        reason,
    }
}

fn gain_to_fixed(g: f64, width: u32, channels: usize, i: usize) -> Result<u16, ImagingError> {
    if !g.is_finite() {
        return Err(invalid_gain(width, channels, i, g, "not finite"));
    }
    if g <= 0.0 {
        return Err(invalid_gain(width, channels, i, g, "not positive"));
    }
    let q = (g * GAIN_ONE as f64).round();
    if q > u16::MAX as f64 {
        return Err(invalid_gain(
            width,
            channels,
            i,
            g,
            "above the Q4.12 maximum 15.9998",
        ));
    }
    if q < 1.0 {
        return Err(invalid_gain(
            width,
            channels,
            i,
            g,
            "below the Q4.12 step 1/4096",
        ));
    }
    Ok(q as u16)
}

impl Demosaicer {
    /// Demosaics with the flat field applied to each raw row as it enters the kernel, so there is
    /// no corrected-raw frame buffer; the result equals [`FlatField::apply_raw`] then demosaicing.
    /// Either output may be left out.
    #[allow(clippy::too_many_arguments)]
    pub fn demosaic_flat(
        &mut self,
        raw: &[u8],
        width: u32,
        height: u32,
        pattern: BayerPattern,
        flat: &FlatField,
        rgb: Option<&mut [u8]>,
        gray: Option<&mut [u8]>,
    ) -> Result<(), ImagingError> {
        flat.check_frame(PixelFormat::Bayer8(pattern), width, height)?;
        // Inlined into the pass, so that the AVX2 build of the pass vectorises the correction
        // 16 lanes wide too (called apart, it was the baseline build: 17 % of the pass).
        #[inline(always)]
        fn correct(flat: &FlatField) -> impl FnMut(usize, &[u8], &mut [u8]) + '_ {
            #[inline(always)]
            move |y, src, dst| flat.correct_row(y, src, dst)
        }
        self.run(raw, width, height, pattern, rgb, gray, correct(flat))
    }
}

/// Flat-field correction fused into bilinear demosaicing (allocates a small row ring per call).
pub fn demosaic_bilinear_flat(
    raw: &[u8],
    width: u32,
    height: u32,
    pattern: BayerPattern,
    flat: &FlatField,
    out: &mut [u8],
) -> Result<(), ImagingError> {
    Demosaicer::new(DemosaicMethod::Bilinear).demosaic_flat(
        raw,
        width,
        height,
        pattern,
        flat,
        Some(out),
        None,
    )
}

/// Flat-field correction fused into MHC demosaicing (allocates a small row ring per call).
pub fn demosaic_mhc_flat(
    raw: &[u8],
    width: u32,
    height: u32,
    pattern: BayerPattern,
    flat: &FlatField,
    out: &mut [u8],
) -> Result<(), ImagingError> {
    Demosaicer::new(DemosaicMethod::Mhc).demosaic_flat(
        raw,
        width,
        height,
        pattern,
        flat,
        Some(out),
        None,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imaging::testutil::*;
    use crate::imaging::{demosaic, BayerPattern};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_flat(w: u32, h: u32, channels: usize, dark: bool, seed: u64) -> FlatField {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = (w * h) as usize * channels;
        let gains: Vec<f32> = (0..n).map(|_| rng.gen_range(0.5..3.0)).collect();
        let dark = dark.then(|| (0..n).map(|_| rng.gen_range(0..20u8)).collect());
        FlatField::from_gains(w, h, channels, &gains, dark).unwrap()
    }

    #[test]
    fn apply_raw_matches_the_floating_point_formula() {
        let (w, h) = (31, 17);
        let raw = random_bytes((w * h) as usize, 3);
        for dark in [false, true] {
            let ff = random_flat(w, h, 1, dark, 4);
            let mut out = vec![0; raw.len()];
            ff.apply_raw(&raw, &mut out).unwrap();
            for i in 0..raw.len() {
                let d = ff.dark().map_or(0, |d| d[i]) as f64;
                let expect = ((raw[i] as f64 - d).max(0.0) * ff.gain(i).unwrap())
                    .round()
                    .min(255.0);
                assert_eq!(out[i] as f64, expect, "pixel {i}");
            }
        }
    }

    #[test]
    fn gains_quantise_to_q4_12() {
        let ff = FlatField::from_gains(2, 1, 1, &[1.0, 1.5], None).unwrap();
        assert_eq!(ff.gains(), &[4096, 6144]);
        let mut out = [0u8; 2];
        ff.apply_raw(&[200, 200], &mut out).unwrap();
        assert_eq!(out, [200, 255], "1.5 * 200 clamps to 255");
        ff.apply_raw(&[101, 3], &mut out).unwrap();
        assert_eq!(out, [101, 5], "3 * 1.5 = 4.5 rounds up");
    }

    #[test]
    fn invalid_gains_are_rejected_with_their_pixel() {
        for (bad, reason) in [
            (f32::NAN, "not finite"),
            (f32::INFINITY, "not finite"),
            (0.0, "not positive"),
            (-1.0, "not positive"),
            (17.0, "maximum"),
            (1e-5, "step"),
        ] {
            let mut gains = vec![1.0f32; 12];
            gains[7] = bad;
            let err = FlatField::from_gains(4, 3, 1, &gains, None).unwrap_err();
            let msg = err.to_string();
            assert!(
                msg.contains("(3, 1)") && msg.contains(reason),
                "{bad}: {msg}"
            );
        }
        assert!(FlatField::from_gains(4, 3, 1, &[1.0; 11], None).is_err());
        assert!(FlatField::from_gains(4, 3, 2, &[1.0; 24], None).is_err());
        assert!(FlatField::from_fixed(2, 2, 1, vec![4096, 0, 1, 1], None).is_err());
        assert!(FlatField::from_fixed(2, 2, 1, vec![1; 4], Some(vec![0; 3])).is_err());
    }

    #[test]
    fn fused_demosaic_equals_correct_then_demosaic_exactly() {
        for (w, h) in [(64u32, 48u32), (37, 23)] {
            let raw = random_bytes((w * h) as usize, 8);
            for dark in [false, true] {
                let ff = random_flat(w, h, 1, dark, 9);
                let mut corrected = vec![0; raw.len()];
                ff.apply_raw(&raw, &mut corrected).unwrap();
                for method in [DemosaicMethod::Bilinear, DemosaicMethod::Mhc] {
                    let mut d = Demosaicer::new(method);
                    for p in BayerPattern::ALL {
                        let n = (w * h) as usize;
                        let mut expect = vec![0; 3 * n];
                        demosaic(&corrected, w, h, p, method, &mut expect).unwrap();
                        let (mut rgb, mut gray) = (vec![0; 3 * n], vec![0; n]);
                        d.demosaic_flat(&raw, w, h, p, &ff, Some(&mut rgb), Some(&mut gray))
                            .unwrap();
                        assert_eq!(rgb, expect, "{method} {p:?} dark={dark}");
                        let expect_gray: Vec<u8> = expect
                            .chunks_exact(3)
                            .map(|c| crate::imaging::bayer::gray_of(c[0], c[1], c[2]))
                            .collect();
                        assert_eq!(gray, expect_gray);
                        let mut free = vec![0; 3 * n];
                        match method {
                            DemosaicMethod::Bilinear => {
                                demosaic_bilinear_flat(&raw, w, h, p, &ff, &mut free)
                            }
                            DemosaicMethod::Mhc => demosaic_mhc_flat(&raw, w, h, p, &ff, &mut free),
                        }
                        .unwrap();
                        assert_eq!(free, expect);
                    }
                }
            }
        }
    }

    #[test]
    fn a_flat_field_undoes_a_known_illumination_on_flat_blocks() {
        // A vignetted mosaic of flat colour blocks, corrected by the inverse illumination, gives the
        // block colours back within the 8-bit rounding of the darkened data.
        let (w, h) = (72usize, 48usize);
        let truth = colour_blocks(w, h, 12);
        let raw = mosaic(&truth, w, h, BayerPattern::Gbrg);
        let light = |x: usize, y: usize| {
            let (dx, dy) = (x as f64 / w as f64 - 0.5, y as f64 / h as f64 - 0.5);
            1.0 - 0.8 * (dx * dx + dy * dy)
        };
        let mut dim = raw.clone();
        let mut gains = vec![0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                dim[y * w + x] = (raw[y * w + x] as f64 * light(x, y)).round() as u8;
                gains[y * w + x] = (1.0 / light(x, y)) as f32;
            }
        }
        let ff = FlatField::from_gains(w as u32, h as u32, 1, &gains, None).unwrap();
        let mut fixed = vec![0; w * h];
        ff.apply_raw(&dim, &mut fixed).unwrap();
        for (i, (&a, &b)) in fixed.iter().zip(&raw).enumerate() {
            assert!((a as i32 - b as i32).abs() <= 1, "pixel {i}: {a} vs {b}");
        }
    }

    #[test]
    fn rgb_correction_per_pixel_and_per_channel() {
        let (w, h) = (5u32, 3u32);
        let n = (w * h) as usize;
        let rgb = random_bytes(3 * n, 10);
        let one = random_flat(w, h, 1, true, 11);
        let mut got = rgb.clone();
        one.apply_rgb_in_place(&mut got).unwrap();
        for i in 0..3 * n {
            let p = i / 3;
            let d = one.dark().unwrap()[p];
            assert_eq!(got[i], scale(rgb[i].saturating_sub(d), one.gains()[p]));
        }
        let three = random_flat(w, h, 3, true, 12);
        let mut got = rgb.clone();
        three.apply_rgb_in_place(&mut got).unwrap();
        for i in 0..3 * n {
            let d = three.dark().unwrap()[i];
            assert_eq!(got[i], scale(rgb[i].saturating_sub(d), three.gains()[i]));
        }
        assert!(three.apply_raw(&rgb[..n], &mut vec![0; n]).is_err());
        let err = three
            .check_frame(PixelFormat::Bayer8(BayerPattern::Rggb), w, h)
            .unwrap_err();
        assert!(
            matches!(err, ImagingError::FlatFieldFormat { channels: 3, .. }),
            "{err}"
        );
        let err = one.check_frame(PixelFormat::Gray8, w + 1, h).unwrap_err();
        assert!(matches!(err, ImagingError::SizeMismatch { .. }), "{err}");
    }
}
