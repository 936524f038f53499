//! Grayscale as the thesis computes it: the plain mean of R, G and B (not a luma weighting), so the
//! trackers see the same intensities as the reference implementation.
//!
//! Rounding: to nearest, `(r + g + b + 1) / 3` in integers; a sum divided by three is never
//! exactly half-way, so there is no tie rule to choose. The fused Bayer path is
//! [`Demosaicer::demosaic_gray`] (and [`Demosaicer::demosaic_flat`] with only a gray output).

use super::bayer::{gray_of, Demosaicer};
use super::{BayerPattern, DemosaicMethod, ImagingError};

fn check(what: &str, expected: usize, actual: usize) -> Result<(), ImagingError> {
    if expected != actual {
        return Err(ImagingError::BufferLength {
            what: what.to_string(),
            expected,
            actual,
        });
    }
    Ok(())
}

/// Packed RGB8 to gray8 (`gray.len() * 3 == rgb.len()`).
pub fn rgb_to_gray(rgb: &[u8], gray: &mut [u8]) -> Result<(), ImagingError> {
    check("RGB input for gray conversion", 3 * gray.len(), rgb.len())?;
    for (g, px) in gray.iter_mut().zip(rgb.chunks_exact(3)) {
        *g = gray_of(px[0], px[1], px[2]);
    }
    Ok(())
}

/// Gray8 to packed RGB8 with equal channels (`rgb.len() == 3 * gray.len()`).
pub fn gray_to_rgb(gray: &[u8], rgb: &mut [u8]) -> Result<(), ImagingError> {
    check("RGB output for gray expansion", 3 * gray.len(), rgb.len())?;
    for (px, &g) in rgb.chunks_exact_mut(3).zip(gray) {
        px.fill(g);
    }
    Ok(())
}

/// Raw Bayer straight to gray in one pass, without an RGB buffer (allocates a small row ring per
/// call; a frame loop should keep a [`Demosaicer`]).
pub fn bayer_to_gray(
    raw: &[u8],
    width: u32,
    height: u32,
    pattern: BayerPattern,
    method: DemosaicMethod,
    gray: &mut [u8],
) -> Result<(), ImagingError> {
    Demosaicer::new(method).demosaic_gray(raw, width, height, pattern, gray)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imaging::demosaic;
    use crate::imaging::testutil::random_bytes;

    #[test]
    fn mean_of_three_rounded_to_nearest() {
        let rgb = [
            255, 0, 0, 1, 1, 2, 1, 2, 2, 255, 255, 255, 0, 0, 1, 10, 20, 31,
        ];
        let mut gray = [0u8; 6];
        rgb_to_gray(&rgb, &mut gray).unwrap();
        // 85, 4/3 -> 1, 5/3 -> 2, 255, 1/3 -> 0, 61/3 = 20.33 -> 20
        assert_eq!(gray, [85, 1, 2, 255, 0, 20]);
        let rgb = random_bytes(3 * 5000, 3);
        let mut gray = vec![0u8; 5000];
        rgb_to_gray(&rgb, &mut gray).unwrap();
        for (g, px) in gray.iter().zip(rgb.chunks_exact(3)) {
            let mean = (px[0] as f64 + px[1] as f64 + px[2] as f64) / 3.0;
            assert_eq!(*g as f64, mean.round());
        }
    }

    #[test]
    fn gray_expands_and_rejects_bad_lengths() {
        let mut rgb = [0u8; 6];
        gray_to_rgb(&[7, 200], &mut rgb).unwrap();
        assert_eq!(rgb, [7, 7, 7, 200, 200, 200]);
        assert!(gray_to_rgb(&[1, 2, 3], &mut rgb).is_err());
        assert!(rgb_to_gray(&rgb[..5], &mut [0; 2]).is_err());
    }

    #[test]
    fn bayer_to_gray_equals_demosaic_then_gray() {
        let (w, h) = (33u32, 20u32);
        let raw = random_bytes((w * h) as usize, 4);
        for method in [DemosaicMethod::Bilinear, DemosaicMethod::Mhc] {
            for p in BayerPattern::ALL {
                let mut rgb = vec![0; 3 * raw.len()];
                demosaic(&raw, w, h, p, method, &mut rgb).unwrap();
                let mut expect = vec![0; raw.len()];
                rgb_to_gray(&rgb, &mut expect).unwrap();
                let mut got = vec![0; raw.len()];
                bayer_to_gray(&raw, w, h, p, method, &mut got).unwrap();
                assert_eq!(got, expect, "{method} {p:?}");
            }
        }
    }
}
