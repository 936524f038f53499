//! Video4Linux2 mapping, free of the `v4l` crate so it is unit-tested in the default build: IIDC
//! features to V4L2 control IDs, FourCC codes to pixel formats, and the conversion of captured
//! buffers (with driver row padding) into brushcam frames.
//!
//! Controls are keyed on their numeric IDs from `<linux/v4l2-controls.h>`, which are kernel ABI;
//! their names changed across kernel versions ("Exposure (Absolute)" became "Exposure Time,
//! Absolute").

use crate::imaging::frame::{BayerPattern, PixelFormat};

use super::super::feature::{Feature, Unit};

const CID_BASE: u32 = 0x0098_0900;
const CID_CAMERA_CLASS_BASE: u32 = 0x009a_0900;

pub const CID_BRIGHTNESS: u32 = CID_BASE;
pub const CID_SATURATION: u32 = CID_BASE + 2;
pub const CID_HUE: u32 = CID_BASE + 3;
pub const CID_AUTO_WHITE_BALANCE: u32 = CID_BASE + 12;
pub const CID_RED_BALANCE: u32 = CID_BASE + 14;
pub const CID_BLUE_BALANCE: u32 = CID_BASE + 15;
pub const CID_GAMMA: u32 = CID_BASE + 16;
/// The old driver-unit exposure control, used only when the absolute one is missing.
pub const CID_EXPOSURE: u32 = CID_BASE + 17;
pub const CID_AUTOGAIN: u32 = CID_BASE + 18;
pub const CID_GAIN: u32 = CID_BASE + 19;
pub const CID_WHITE_BALANCE_TEMPERATURE: u32 = CID_BASE + 26;
pub const CID_SHARPNESS: u32 = CID_BASE + 27;
/// Menu: 0 auto, 1 manual, 2 shutter priority, 3 aperture priority.
pub const CID_EXPOSURE_AUTO: u32 = CID_CAMERA_CLASS_BASE + 1;
/// Exposure time in units of 100 us.
pub const CID_EXPOSURE_ABSOLUTE: u32 = CID_CAMERA_CLASS_BASE + 2;
pub const CID_FOCUS_ABSOLUTE: u32 = CID_CAMERA_CLASS_BASE + 10;
pub const CID_FOCUS_AUTO: u32 = CID_CAMERA_CLASS_BASE + 12;
pub const CID_IRIS_ABSOLUTE: u32 = CID_CAMERA_CLASS_BASE + 17;

/// `V4L2_EXPOSURE_MANUAL`: exposure time is settable only in this mode.
pub const EXPOSURE_MODE_MANUAL: i64 = 1;
/// `V4L2_EXPOSURE_APERTURE_PRIORITY`: the usual "auto" of UVC webcams.
pub const EXPOSURE_MODE_APERTURE_PRIORITY: i64 = 3;

/// How one feature maps to V4L2 controls.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlMap {
    /// Value controls to try, in order of preference.
    pub ids: &'static [u32],
    /// The control that switches the feature's automatic mode, if any.
    pub auto_id: Option<u32>,
    /// Absolute value = `scale * raw` in `unit`, for the first control in `ids`.
    pub absolute: Option<(f64, Unit)>,
}

/// The V4L2 controls of a feature; `None` for features V4L2 has no control for (trigger, and
/// frame rate, which goes through `VIDIOC_S_PARM` instead).
pub fn control_map(feature: Feature) -> Option<ControlMap> {
    let m = |ids: &'static [u32], auto_id, absolute| ControlMap {
        ids,
        auto_id,
        absolute,
    };
    Some(match feature {
        Feature::Brightness => m(&[CID_BRIGHTNESS], None, None),
        Feature::Hue => m(&[CID_HUE], None, None),
        Feature::Saturation => m(&[CID_SATURATION], None, None),
        Feature::Sharpness => m(&[CID_SHARPNESS], None, None),
        Feature::Gamma => m(&[CID_GAMMA], None, None),
        Feature::Gain => m(&[CID_GAIN], Some(CID_AUTOGAIN), None),
        Feature::Shutter => m(
            &[CID_EXPOSURE_ABSOLUTE, CID_EXPOSURE],
            Some(CID_EXPOSURE_AUTO),
            Some((1e-4, Unit::Seconds)),
        ),
        Feature::WhiteBalanceUB => m(&[CID_BLUE_BALANCE], Some(CID_AUTO_WHITE_BALANCE), None),
        Feature::WhiteBalanceVR => m(&[CID_RED_BALANCE], Some(CID_AUTO_WHITE_BALANCE), None),
        // IIDC's temperature feature has no V4L2 twin; the white-balance colour temperature
        // (Kelvin) is what webcams offer in its place.
        Feature::Temperature => m(
            &[CID_WHITE_BALANCE_TEMPERATURE],
            Some(CID_AUTO_WHITE_BALANCE),
            Some((1.0, Unit::Kelvin)),
        ),
        Feature::Focus => m(&[CID_FOCUS_ABSOLUTE], Some(CID_FOCUS_AUTO), None),
        Feature::Iris => m(&[CID_IRIS_ABSOLUTE], None, None),
        Feature::AutoExposure | Feature::Trigger | Feature::FrameRate => return None,
    })
}

/// Value to write to a feature's auto control to switch automatic mode on or off.
pub fn auto_value(auto_id: u32, on: bool) -> i64 {
    if auto_id == CID_EXPOSURE_AUTO {
        if on {
            EXPOSURE_MODE_APERTURE_PRIORITY
        } else {
            EXPOSURE_MODE_MANUAL
        }
    } else {
        on as i64
    }
}

/// Whether a value read from an auto control means automatic mode.
pub fn auto_is_on(auto_id: u32, value: i64) -> bool {
    if auto_id == CID_EXPOSURE_AUTO {
        value != EXPOSURE_MODE_MANUAL
    } else {
        value != 0
    }
}

/// A V4L2 pixel format this crate can capture.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum V4l2Format {
    /// Packed 4:2:2 Y0 U Y1 V; converted to planar 4:2:0.
    Yuyv,
    /// Planar 4:2:0, Y then U then V (`YU12`, also called I420 / YUV420).
    Yu12,
    /// Planar 4:2:0 with V before U.
    Yv12,
    Grey,
    Bayer(BayerPattern),
}

impl V4l2Format {
    /// From a FourCC. Beware the Bayer codes: `BA81` is BGGR (its name says nothing of the
    /// order), while `GBRG`, `GRBG` and `RGGB` say theirs.
    pub fn from_fourcc(code: &[u8; 4]) -> Option<Self> {
        Some(match code {
            b"YUYV" => V4l2Format::Yuyv,
            b"YU12" => V4l2Format::Yu12,
            b"YV12" => V4l2Format::Yv12,
            b"GREY" => V4l2Format::Grey,
            b"BA81" => V4l2Format::Bayer(BayerPattern::Bggr),
            b"GBRG" => V4l2Format::Bayer(BayerPattern::Gbrg),
            b"GRBG" => V4l2Format::Bayer(BayerPattern::Grbg),
            b"RGGB" => V4l2Format::Bayer(BayerPattern::Rggb),
            _ => return None,
        })
    }

    pub fn fourcc(self) -> [u8; 4] {
        match self {
            V4l2Format::Yuyv => *b"YUYV",
            V4l2Format::Yu12 => *b"YU12",
            V4l2Format::Yv12 => *b"YV12",
            V4l2Format::Grey => *b"GREY",
            V4l2Format::Bayer(BayerPattern::Bggr) => *b"BA81",
            V4l2Format::Bayer(BayerPattern::Gbrg) => *b"GBRG",
            V4l2Format::Bayer(BayerPattern::Grbg) => *b"GRBG",
            V4l2Format::Bayer(BayerPattern::Rggb) => *b"RGGB",
        }
    }

    /// The frame format captures are converted to.
    pub fn pixel_format(self) -> PixelFormat {
        match self {
            V4l2Format::Yuyv | V4l2Format::Yu12 | V4l2Format::Yv12 => PixelFormat::Yuv420p,
            V4l2Format::Grey => PixelFormat::Gray8,
            V4l2Format::Bayer(p) => PixelFormat::Bayer8(p),
        }
    }

    /// The V4L2 format to ask for to get frames in `format`, preferring a format that needs no
    /// conversion.
    pub fn for_pixel_format(format: PixelFormat) -> Option<Self> {
        Some(match format {
            PixelFormat::Yuv420p => V4l2Format::Yu12,
            PixelFormat::Gray8 => V4l2Format::Grey,
            PixelFormat::Bayer8(p) => V4l2Format::Bayer(p),
            PixelFormat::Rgb8 => return None,
        })
    }

    /// Minimum bytes per row of the first plane.
    pub fn min_stride(self, width: u32) -> usize {
        match self {
            // Whole Y U Y V groups, so an odd width still has its last chroma pair.
            V4l2Format::Yuyv => 4 * (width as usize).div_ceil(2),
            _ => width as usize,
        }
    }
}

/// Why a captured buffer could not be converted.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{format:?} {width}x{height} stride {stride}: buffer of {actual} bytes, need {needed}")]
pub struct ConvertError {
    pub format: V4l2Format,
    pub width: u32,
    pub height: u32,
    pub stride: usize,
    pub needed: usize,
    pub actual: usize,
}

/// Converts one captured buffer into `out` (resized, reused across frames: no allocation once
/// it has grown to the frame size). `stride` is the driver's `bytesperline` for the first plane;
/// 4:2:0 chroma planes have half of it.
pub fn convert_into(
    format: V4l2Format,
    width: u32,
    height: u32,
    stride: usize,
    src: &[u8],
    out: &mut Vec<u8>,
) -> Result<PixelFormat, ConvertError> {
    let (w, h) = (width as usize, height as usize);
    let stride = stride.max(format.min_stride(width));
    let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
    let cstride = stride.div_ceil(2);
    let needed = match format {
        V4l2Format::Yuyv | V4l2Format::Grey | V4l2Format::Bayer(_) => {
            stride * (h - 1) + format.min_stride(width)
        }
        V4l2Format::Yu12 | V4l2Format::Yv12 => stride * h + 2 * cstride * ch,
    };
    if src.len() < needed || w == 0 || h == 0 {
        return Err(ConvertError {
            format,
            width,
            height,
            stride,
            needed,
            actual: src.len(),
        });
    }
    let pf = format.pixel_format();
    out.resize(pf.buffer_len(width, height), 0);
    match format {
        V4l2Format::Grey | V4l2Format::Bayer(_) => {
            for (y, row) in out.chunks_exact_mut(w).enumerate() {
                row.copy_from_slice(&src[y * stride..y * stride + w]);
            }
        }
        V4l2Format::Yu12 | V4l2Format::Yv12 => {
            let (yplane, chroma) = out.split_at_mut(w * h);
            let (uplane, vplane) = chroma.split_at_mut(cw * ch);
            for (y, row) in yplane.chunks_exact_mut(w).enumerate() {
                row.copy_from_slice(&src[y * stride..y * stride + w]);
            }
            let first = stride * h;
            let second = first + cstride * ch;
            let (u_off, v_off) = if format == V4l2Format::Yu12 {
                (first, second)
            } else {
                (second, first)
            };
            for y in 0..ch {
                uplane[y * cw..(y + 1) * cw]
                    .copy_from_slice(&src[u_off + y * cstride..u_off + y * cstride + cw]);
                vplane[y * cw..(y + 1) * cw]
                    .copy_from_slice(&src[v_off + y * cstride..v_off + y * cstride + cw]);
            }
        }
        V4l2Format::Yuyv => {
            let (yplane, chroma) = out.split_at_mut(w * h);
            let (uplane, vplane) = chroma.split_at_mut(cw * ch);
            for y in 0..h {
                let row = &src[y * stride..y * stride + format.min_stride(width)];
                for x in 0..w {
                    yplane[y * w + x] = row[2 * x];
                }
            }
            // 4:2:2 to 4:2:0: average the chroma of each pair of rows (rounding half up).
            for cy in 0..ch {
                let r0 = &src[2 * cy * stride..];
                let r1 = if 2 * cy + 1 < h {
                    &src[(2 * cy + 1) * stride..]
                } else {
                    r0
                };
                for cx in 0..cw {
                    let i = 4 * cx;
                    // For an odd width the last pair still holds U and V at i+1, i+3.
                    let u = (r0[i + 1] as u16 + r1[i + 1] as u16).div_ceil(2);
                    let v = (r0[i + 3] as u16 + r1[i + 3] as u16).div_ceil(2);
                    uplane[cy * cw + cx] = u as u8;
                    vplane[cy * cw + cx] = v as u8;
                }
            }
        }
    }
    Ok(pf)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bayer_fourccs_name_the_right_patterns() {
        assert_eq!(
            V4l2Format::from_fourcc(b"BA81"),
            Some(V4l2Format::Bayer(BayerPattern::Bggr))
        );
        assert_eq!(
            V4l2Format::from_fourcc(b"RGGB"),
            Some(V4l2Format::Bayer(BayerPattern::Rggb))
        );
        for code in [
            b"YUYV", b"YU12", b"YV12", b"GREY", b"BA81", b"GBRG", b"GRBG", b"RGGB",
        ] {
            let f = V4l2Format::from_fourcc(code).unwrap();
            assert_eq!(&f.fourcc(), code);
        }
        assert_eq!(V4l2Format::from_fourcc(b"MJPG"), None);
        assert_eq!(
            V4l2Format::for_pixel_format(PixelFormat::Bayer8(BayerPattern::Bggr))
                .unwrap()
                .fourcc(),
            *b"BA81"
        );
    }

    #[test]
    fn control_ids_match_the_kernel_header() {
        // Values from <linux/v4l2-controls.h>.
        assert_eq!(CID_BRIGHTNESS, 0x0098_0900);
        assert_eq!(CID_RED_BALANCE, 0x0098_090e);
        assert_eq!(CID_BLUE_BALANCE, 0x0098_090f);
        assert_eq!(CID_GAMMA, 0x0098_0910);
        assert_eq!(CID_GAIN, 0x0098_0913);
        assert_eq!(CID_WHITE_BALANCE_TEMPERATURE, 0x0098_091a);
        assert_eq!(CID_EXPOSURE_AUTO, 0x009a_0901);
        assert_eq!(CID_EXPOSURE_ABSOLUTE, 0x009a_0902);
        let shutter = control_map(Feature::Shutter).unwrap();
        assert_eq!(shutter.ids[0], CID_EXPOSURE_ABSOLUTE);
        assert_eq!(shutter.auto_id, Some(CID_EXPOSURE_AUTO));
        assert_eq!(shutter.absolute, Some((1e-4, Unit::Seconds)));
        assert_eq!(
            control_map(Feature::WhiteBalanceVR).unwrap().ids,
            &[CID_RED_BALANCE]
        );
        assert_eq!(
            control_map(Feature::WhiteBalanceUB).unwrap().ids,
            &[CID_BLUE_BALANCE]
        );
        assert!(control_map(Feature::Trigger).is_none());
        // Exposure is settable only in manual mode: off = manual.
        assert_eq!(auto_value(CID_EXPOSURE_AUTO, false), 1);
        assert!(!auto_is_on(CID_EXPOSURE_AUTO, 1));
        assert!(auto_is_on(CID_EXPOSURE_AUTO, 3));
        assert_eq!(auto_value(CID_AUTOGAIN, true), 1);
    }

    #[test]
    fn yuyv_to_i420_by_hand() {
        // 4x2 YUYV: rows [Y U Y V Y U Y V]; chroma averaged over the two rows.
        let src = [
            10, 100, 11, 200, 12, 50, 13, 60, //
            20, 110, 21, 210, 22, 51, 23, 61,
        ];
        let mut out = Vec::new();
        let pf = convert_into(V4l2Format::Yuyv, 4, 2, 8, &src, &mut out).unwrap();
        assert_eq!(pf, PixelFormat::Yuv420p);
        assert_eq!(out, vec![10, 11, 12, 13, 20, 21, 22, 23, 105, 51, 205, 61]);
    }

    #[test]
    fn padded_rows_are_stripped() {
        // GREY 3x2 with stride 5 (2 bytes of padding per row).
        let src = [1, 2, 3, 0xee, 0xee, 4, 5, 6];
        let mut out = vec![9; 100];
        let pf = convert_into(V4l2Format::Grey, 3, 2, 5, &src, &mut out).unwrap();
        assert_eq!(pf, PixelFormat::Gray8);
        assert_eq!(out, vec![1, 2, 3, 4, 5, 6]);
        let bayer = convert_into(
            V4l2Format::Bayer(BayerPattern::Bggr),
            3,
            2,
            5,
            &src,
            &mut out,
        );
        assert_eq!(bayer.unwrap(), PixelFormat::Bayer8(BayerPattern::Bggr));
    }

    #[test]
    fn yv12_swaps_planes_and_yu12_passes_through() {
        let (w, h) = (4u32, 2u32);
        let mut src: Vec<u8> = (0..8).collect();
        src.extend([100, 101]); // first chroma plane
        src.extend([200, 201]); // second chroma plane
        let mut out = Vec::new();
        convert_into(V4l2Format::Yu12, w, h, 4, &src, &mut out).unwrap();
        assert_eq!(out, src);
        convert_into(V4l2Format::Yv12, w, h, 4, &src, &mut out).unwrap();
        assert_eq!(&out[8..], &[200, 201, 100, 101]);
    }

    #[test]
    fn short_buffer_is_an_error_not_a_panic() {
        let mut out = Vec::new();
        let err = convert_into(V4l2Format::Yuyv, 320, 240, 640, &[0; 1000], &mut out).unwrap_err();
        assert_eq!(err.needed, 640 * 240);
        assert!(err.to_string().contains("need 153600"), "{err}");
    }
}
