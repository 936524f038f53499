//! BT.601 conversion between planar YUV420P (I420, the webcam's format) and packed RGB8.
//!
//! The default is **video range** (Y 16-235, U/V 16-240), which is what V4L2 webcams deliver for
//! YUV formats unless they state otherwise; [`YuvRange::Full`] (JPEG/JFIF, 0-255) is available for
//! sources that use it. Arithmetic is 16.16 fixed point with rounding to nearest.
//!
//! Layout: a full-size Y plane, then U and V planes of `ceil(w/2) x ceil(h/2)`; each chroma sample
//! covers a 2x2 block (fewer pixels on the last column/row of odd sizes). Encoding averages the RGB
//! of the block before converting (chroma is linear in RGB, so this is the block's mean chroma).

use super::{ImagingError, PixelFormat};

/// Quantisation range of the Y, U and V values.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum YuvRange {
    /// Y in 16..=235, chroma in 16..=240 (BT.601 "studio swing"), as webcams deliver.
    #[default]
    Video,
    /// Y, U and V in 0..=255 (JPEG/JFIF).
    Full,
}

/// Decoding coefficients in 16.16: `R = ky (Y - y0) + rv V'`, `G = ky (Y - y0) - gu U' - gv V'`,
/// `B = ky (Y - y0) + bu U'`, with `U' = U - 128`, `V' = V - 128`.
struct Decode {
    y0: i32,
    ky: i32,
    rv: i32,
    gu: i32,
    gv: i32,
    bu: i32,
}

impl YuvRange {
    fn decode(self) -> Decode {
        match self {
            // 255/219, 1.402*255/224, 0.344136*255/224, 0.714136*255/224, 1.772*255/224
            YuvRange::Video => Decode {
                y0: 16,
                ky: 76309,
                rv: 104597,
                gu: 25675,
                gv: 53279,
                bu: 132201,
            },
            YuvRange::Full => Decode {
                y0: 0,
                ky: 65536,
                rv: 91881,
                gu: 22554,
                gv: 46802,
                bu: 116130,
            },
        }
    }

    /// Encoding rows (16.16) for Y, U, V from R, G, B, and the offset of Y.
    fn encode(self) -> ([[i32; 3]; 3], i32) {
        match self {
            // The full-range matrix scaled by 219/255 (Y) and 224/255 (chroma).
            YuvRange::Video => (
                [
                    [16829, 33039, 6416],
                    [-9714, -19070, 28784],
                    [28784, -24103, -4681],
                ],
                16,
            ),
            YuvRange::Full => (
                [
                    [19595, 38470, 7471],
                    [-11058, -21710, 32768],
                    [32768, -27439, -5329],
                ],
                0,
            ),
        }
    }
}

fn check(
    what: &str,
    width: u32,
    height: u32,
    expected: usize,
    actual: usize,
) -> Result<(), ImagingError> {
    if width == 0 || height == 0 {
        return Err(ImagingError::EmptyFrame { width, height });
    }
    if expected != actual {
        return Err(ImagingError::BufferLength {
            what: format!("{what} of {width}x{height}"),
            expected,
            actual,
        });
    }
    Ok(())
}

/// Converts a video-range BT.601 I420 frame to packed RGB8 (`out.len() == 3 * w * h`).
pub fn yuv420p_to_rgb(
    data: &[u8],
    width: u32,
    height: u32,
    out: &mut [u8],
) -> Result<(), ImagingError> {
    yuv420p_to_rgb_with(data, width, height, YuvRange::Video, out)
}

/// Converts a BT.601 I420 frame of the given range to packed RGB8.
pub fn yuv420p_to_rgb_with(
    data: &[u8],
    width: u32,
    height: u32,
    range: YuvRange,
    out: &mut [u8],
) -> Result<(), ImagingError> {
    let (w, h) = (width as usize, height as usize);
    let len = PixelFormat::Yuv420p.buffer_len(width, height);
    check("YUV420P frame", width, height, len, data.len())?;
    check("RGB output", width, height, 3 * w * h, out.len())?;
    let cw = w.div_ceil(2);
    let ch = h.div_ceil(2);
    let (y_plane, chroma) = data.split_at(w * h);
    let (u_plane, v_plane) = chroma.split_at(cw * ch);
    let k = range.decode();
    // Pixels come in pairs sharing one chroma sample: the chroma terms are computed once a pair.
    let pixel = |px: &mut [u8], yv: u8, rv: i32, guv: i32, bu: i32| {
        let c = k.ky * (yv as i32 - k.y0) + 32768;
        px[0] = ((c + rv) >> 16).clamp(0, 255) as u8;
        px[1] = ((c - guv) >> 16).clamp(0, 255) as u8;
        px[2] = ((c + bu) >> 16).clamp(0, 255) as u8;
    };
    for (y, out_row) in out.chunks_exact_mut(3 * w).enumerate() {
        let y_row = &y_plane[y * w..][..w];
        let u_row = &u_plane[(y / 2) * cw..][..cw];
        let v_row = &v_plane[(y / 2) * cw..][..cw];
        let (pairs, tail) = out_row.split_at_mut(6 * (w / 2));
        for ((px, yy), (&u, &v)) in pairs
            .chunks_exact_mut(6)
            .zip(y_row.chunks_exact(2))
            .zip(u_row.iter().zip(v_row))
        {
            let (u, v) = (u as i32 - 128, v as i32 - 128);
            let (rv, guv, bu) = (k.rv * v, k.gu * u + k.gv * v, k.bu * u);
            pixel(&mut px[..3], yy[0], rv, guv, bu);
            pixel(&mut px[3..], yy[1], rv, guv, bu);
        }
        if !tail.is_empty() {
            let (u, v) = (u_row[cw - 1] as i32 - 128, v_row[cw - 1] as i32 - 128);
            pixel(tail, y_row[w - 1], k.rv * v, k.gu * u + k.gv * v, k.bu * u);
        }
    }
    Ok(())
}

/// Converts packed RGB8 to a video-range BT.601 I420 frame (`out.len()` as
/// [`PixelFormat::buffer_len`] gives for YUV420P).
pub fn rgb_to_yuv420p(
    rgb: &[u8],
    width: u32,
    height: u32,
    out: &mut [u8],
) -> Result<(), ImagingError> {
    rgb_to_yuv420p_with(rgb, width, height, YuvRange::Video, out)
}

/// Converts packed RGB8 to a BT.601 I420 frame of the given range.
pub fn rgb_to_yuv420p_with(
    rgb: &[u8],
    width: u32,
    height: u32,
    range: YuvRange,
    out: &mut [u8],
) -> Result<(), ImagingError> {
    let (w, h) = (width as usize, height as usize);
    check("RGB frame", width, height, 3 * w * h, rgb.len())?;
    let len = PixelFormat::Yuv420p.buffer_len(width, height);
    check("YUV420P output", width, height, len, out.len())?;
    let (m, y_off) = range.encode();
    let cw = w.div_ceil(2);
    let (y_plane, chroma) = out.split_at_mut(w * h);
    let (u_plane, v_plane) = chroma.split_at_mut(cw * h.div_ceil(2));

    for (y_out, px) in y_plane.iter_mut().zip(rgb.chunks_exact(3)) {
        let acc = m[0][0] * px[0] as i32 + m[0][1] * px[1] as i32 + m[0][2] * px[2] as i32;
        *y_out = (((y_off << 16) + acc + 32768) >> 16).clamp(0, 255) as u8;
    }
    // Each chroma sample is the mean over its 2x2 block. Edge blocks of odd sizes clamp the
    // coordinates, which repeats the available pixels equally often, so the sum of four is still
    // four times their mean.
    let ch = h.div_ceil(2);
    for cy in 0..ch {
        let rows = [2 * cy, (2 * cy + 1).min(h - 1)].map(|y| &rgb[3 * w * y..][..3 * w]);
        let u_row = &mut u_plane[cy * cw..][..cw];
        let v_row = &mut v_plane[cy * cw..][..cw];
        for (cx, (u_out, v_out)) in u_row.iter_mut().zip(v_row.iter_mut()).enumerate() {
            let xs = [2 * cx, (2 * cx + 1).min(w - 1)];
            let mut sum = [0i32; 3];
            for row in rows {
                for x in xs {
                    for (c, s) in sum.iter_mut().enumerate() {
                        *s += row[3 * x + c] as i32;
                    }
                }
            }
            let chroma = |m: [i32; 3]| {
                let acc = m[0] * sum[0] + m[1] * sum[1] + m[2] * sum[2];
                (128 + ((acc + (1 << 17)) >> 18)).clamp(0, 255) as u8
            };
            *u_out = chroma(m[1]);
            *v_out = chroma(m[2]);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imaging::testutil::random_bytes;

    fn decode(yuv: [u8; 3], range: YuvRange) -> [u8; 3] {
        // A 1x1 frame: one Y, one U, one V.
        let mut out = [0u8; 3];
        yuv420p_to_rgb_with(&yuv, 1, 1, range, &mut out).unwrap();
        out
    }

    fn encode(rgb: [u8; 3], range: YuvRange) -> [u8; 3] {
        let mut out = [0u8; 3];
        rgb_to_yuv420p_with(&rgb, 1, 1, range, &mut out).unwrap();
        out
    }

    /// The BT.601 equations in floating point, for the comparison.
    fn float_decode(yuv: [u8; 3], range: YuvRange) -> [f64; 3] {
        let (y, u, v) = (yuv[0] as f64, yuv[1] as f64 - 128.0, yuv[2] as f64 - 128.0);
        let (y, u, v) = match range {
            YuvRange::Video => (
                (y - 16.0) * 255.0 / 219.0,
                u * 255.0 / 224.0,
                v * 255.0 / 224.0,
            ),
            YuvRange::Full => (y, u, v),
        };
        [
            y + 1.402 * v,
            y - 0.344136 * u - 0.714136 * v,
            y + 1.772 * u,
        ]
    }

    #[test]
    fn video_range_black_white_and_gray() {
        assert_eq!(decode([16, 128, 128], YuvRange::Video), [0, 0, 0]);
        assert_eq!(decode([235, 128, 128], YuvRange::Video), [255, 255, 255]);
        assert_eq!(
            decode([0, 128, 128], YuvRange::Video),
            [0, 0, 0],
            "below black clamps"
        );
        assert_eq!(decode([126, 128, 128], YuvRange::Video), [128, 128, 128]);
        assert_eq!(decode([0, 128, 128], YuvRange::Full), [0, 0, 0]);
        assert_eq!(decode([255, 128, 128], YuvRange::Full), [255, 255, 255]);
        assert_eq!(encode([0, 0, 0], YuvRange::Video), [16, 128, 128]);
        assert_eq!(encode([255, 255, 255], YuvRange::Video), [235, 128, 128]);
        assert_eq!(encode([255, 255, 255], YuvRange::Full), [255, 128, 128]);
    }

    #[test]
    fn primaries_have_the_textbook_values() {
        // BT.601 studio-swing values of the 100 % primaries.
        let table = [
            ([255, 0, 0], [81, 90, 240]),
            ([0, 255, 0], [145, 54, 34]),
            ([0, 0, 255], [41, 240, 110]),
        ];
        for (rgb, yuv) in table {
            assert_eq!(encode(rgb, YuvRange::Video), yuv, "{rgb:?}");
            let back = decode(yuv, YuvRange::Video);
            for c in 0..3 {
                assert!(
                    (back[c] as i32 - rgb[c] as i32).abs() <= 2,
                    "{yuv:?} -> {back:?}"
                );
            }
        }
        assert_eq!(encode([255, 0, 0], YuvRange::Full), [76, 85, 255]);
    }

    #[test]
    fn fixed_point_matches_the_float_equations() {
        let samples = random_bytes(3 * 4000, 5);
        for range in [YuvRange::Video, YuvRange::Full] {
            for s in samples.chunks_exact(3) {
                let yuv = [s[0], s[1], s[2]];
                let got = decode(yuv, range);
                let want = float_decode(yuv, range);
                for c in 0..3 {
                    let w = want[c].round().clamp(0.0, 255.0);
                    assert!(
                        (got[c] as f64 - w).abs() <= 1.0,
                        "{range:?} {yuv:?}: {got:?} vs {want:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn round_trip_of_flat_blocks_and_odd_sizes() {
        for (w, h) in [(6usize, 4usize), (5, 3), (1, 1), (7, 2)] {
            // Each 2x2 block one colour, so chroma subsampling loses nothing.
            let colours = random_bytes(3 * w.div_ceil(2) * h.div_ceil(2), (w * h) as u64);
            let mut rgb = vec![0u8; 3 * w * h];
            for y in 0..h {
                for x in 0..w {
                    let b = (y / 2) * w.div_ceil(2) + x / 2;
                    rgb[3 * (y * w + x)..][..3].copy_from_slice(&colours[3 * b..][..3]);
                }
            }
            for range in [YuvRange::Video, YuvRange::Full] {
                let mut yuv = vec![0u8; PixelFormat::Yuv420p.buffer_len(w as u32, h as u32)];
                rgb_to_yuv420p_with(&rgb, w as u32, h as u32, range, &mut yuv).unwrap();
                let mut back = vec![0u8; rgb.len()];
                yuv420p_to_rgb_with(&yuv, w as u32, h as u32, range, &mut back).unwrap();
                // Out-of-gamut YUV cannot occur from RGB, so only quantisation remains (video
                // range has fewer levels: about +-2 after the 255/219 and 255/224 stretches).
                let tol = if range == YuvRange::Video { 3 } else { 2 };
                for (i, (&a, &b)) in back.iter().zip(&rgb).enumerate() {
                    assert!(
                        (a as i32 - b as i32).abs() <= tol,
                        "{w}x{h} {range:?} byte {i}: {a} vs {b}"
                    );
                }
            }
        }
    }

    #[test]
    fn wrong_lengths_are_errors() {
        let mut out = vec![0u8; 3 * 4 * 4];
        assert!(yuv420p_to_rgb(&[0; 23], 4, 4, &mut out).is_err());
        assert!(yuv420p_to_rgb(&[0; 24], 4, 4, &mut out[..47]).is_err());
        assert!(rgb_to_yuv420p(&out, 4, 4, &mut [0; 25]).is_err());
        assert!(rgb_to_yuv420p(&[], 0, 4, &mut []).is_err());
    }
}
