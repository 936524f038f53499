//! IIDC (DCAM) numbering as libdc1394 2.x defines it (`dc1394/control.h`, `types.h`, `video.h`):
//! feature, feature-mode, frame-rate and colour-coding enums, so the FFI layer and its tests agree
//! with the header without bindgen.

use crate::imaging::frame::{BayerPattern, PixelFormat};

use super::super::feature::{Feature, FeatureMode};

/// `DC1394_FEATURE_BRIGHTNESS`; the other features follow in header order.
pub const FEATURE_MIN: u32 = 416;
pub const FEATURE_NUM: usize = 22;
pub const FEATURE_MODE_MANUAL: u32 = 736;
pub const FEATURE_MODE_AUTO: u32 = 737;
pub const FEATURE_MODE_ONE_PUSH_AUTO: u32 = 738;
pub const FRAMERATE_MIN: u32 = 32;
pub const COLOR_CODING_MONO8: u32 = 352;
pub const COLOR_CODING_YUV411: u32 = 353;
pub const COLOR_CODING_YUV422: u32 = 354;
pub const COLOR_CODING_RGB8: u32 = 356;
pub const COLOR_CODING_RAW8: u32 = 361;
pub const VIDEO_MODE_MIN: u32 = 64;
pub const VIDEO_MODE_FORMAT7_0: u32 = 88;

/// The libdc1394 feature ID of a brushcam feature (both white-balance values share one).
pub fn feature_id(feature: Feature) -> u32 {
    let offset = match feature {
        Feature::Brightness => 0,
        // IIDC's EXPOSURE is the auto-exposure reference level, not the exposure time (SHUTTER).
        Feature::AutoExposure => 1,
        Feature::Sharpness => 2,
        Feature::WhiteBalanceUB | Feature::WhiteBalanceVR => 3,
        Feature::Hue => 4,
        Feature::Saturation => 5,
        Feature::Gamma => 6,
        Feature::Shutter => 7,
        Feature::Gain => 8,
        Feature::Iris => 9,
        Feature::Focus => 10,
        Feature::Temperature => 11,
        Feature::Trigger => 12,
        Feature::FrameRate => 15,
    };
    FEATURE_MIN + offset
}

pub fn feature_mode_id(mode: FeatureMode) -> u32 {
    match mode {
        FeatureMode::Manual => FEATURE_MODE_MANUAL,
        FeatureMode::Auto => FEATURE_MODE_AUTO,
        FeatureMode::OnePush => FEATURE_MODE_ONE_PUSH_AUTO,
    }
}

pub fn feature_mode_from_id(id: u32) -> Option<FeatureMode> {
    Some(match id {
        FEATURE_MODE_MANUAL => FeatureMode::Manual,
        FEATURE_MODE_AUTO => FeatureMode::Auto,
        FEATURE_MODE_ONE_PUSH_AUTO => FeatureMode::OnePush,
        _ => return None,
    })
}

/// Frames per second of a `dc1394framerate_t` (1.875 doubling up to 240).
pub fn framerate_fps(id: u32) -> Option<f64> {
    let i = id.checked_sub(FRAMERATE_MIN)?;
    (i < 8).then(|| 1.875 * f64::from(1u32 << i))
}

pub fn framerate_id(fps: f64) -> Option<u32> {
    (0..8)
        .find(|&i| (1.875 * f64::from(1u32 << i) - fps).abs() < 1e-6)
        .map(|i| FRAMERATE_MIN + i)
}

/// Size and colour coding of the fixed (format 0-2) video modes, in header order.
const FIXED_MODES: [(u32, u32, u32); 23] = [
    (160, 120, 355), // YUV444
    (320, 240, COLOR_CODING_YUV422),
    (640, 480, COLOR_CODING_YUV411),
    (640, 480, COLOR_CODING_YUV422),
    (640, 480, COLOR_CODING_RGB8),
    (640, 480, COLOR_CODING_MONO8),
    (640, 480, 357), // MONO16
    (800, 600, COLOR_CODING_YUV422),
    (800, 600, COLOR_CODING_RGB8),
    (800, 600, COLOR_CODING_MONO8),
    (1024, 768, COLOR_CODING_YUV422),
    (1024, 768, COLOR_CODING_RGB8),
    (1024, 768, COLOR_CODING_MONO8),
    (800, 600, 357),
    (1024, 768, 357),
    (1280, 960, COLOR_CODING_YUV422),
    (1280, 960, COLOR_CODING_RGB8),
    (1280, 960, COLOR_CODING_MONO8),
    (1600, 1200, COLOR_CODING_YUV422),
    (1600, 1200, COLOR_CODING_RGB8),
    (1600, 1200, COLOR_CODING_MONO8),
    (1280, 960, 357),
    (1600, 1200, 357),
];

/// Width, height and colour coding of a fixed video mode.
pub fn fixed_mode(id: u32) -> Option<(u32, u32, u32)> {
    let i = id.checked_sub(VIDEO_MODE_MIN)? as usize;
    FIXED_MODES.get(i).copied()
}

/// The frame format a colour coding is captured as. Raw-Bayer cameras like the FO323C send
/// their mosaic as MONO8 (or RAW8) with the pattern known from the camera, so `bayer` says it.
pub fn pixel_format(coding: u32, bayer: Option<BayerPattern>) -> Option<PixelFormat> {
    match (coding, bayer) {
        (COLOR_CODING_MONO8 | COLOR_CODING_RAW8, Some(p)) => Some(PixelFormat::Bayer8(p)),
        (COLOR_CODING_MONO8 | COLOR_CODING_RAW8, None) => Some(PixelFormat::Gray8),
        (COLOR_CODING_RGB8, _) => Some(PixelFormat::Rgb8),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_follow_the_header() {
        assert_eq!(feature_id(Feature::Brightness), 416);
        assert_eq!(feature_id(Feature::WhiteBalanceVR), 419);
        assert_eq!(feature_id(Feature::Gamma), 422);
        assert_eq!(feature_id(Feature::Shutter), 423);
        assert_eq!(feature_id(Feature::Gain), 424);
        assert_eq!(feature_id(Feature::Trigger), 428);
        assert_eq!(feature_id(Feature::FrameRate), 431);
        for m in [FeatureMode::Manual, FeatureMode::Auto, FeatureMode::OnePush] {
            assert_eq!(feature_mode_from_id(feature_mode_id(m)), Some(m));
        }
    }

    #[test]
    fn framerates_and_modes() {
        assert_eq!(framerate_fps(32), Some(1.875));
        assert_eq!(framerate_fps(36), Some(30.0));
        assert_eq!(framerate_fps(40), None);
        assert_eq!(framerate_id(30.0), Some(36));
        assert_eq!(fixed_mode(64 + 12), Some((1024, 768, COLOR_CODING_MONO8)));
        assert_eq!(fixed_mode(VIDEO_MODE_FORMAT7_0), None);
        assert_eq!(
            pixel_format(COLOR_CODING_MONO8, Some(BayerPattern::Rggb)),
            Some(PixelFormat::Bayer8(BayerPattern::Rggb))
        );
        assert_eq!(pixel_format(COLOR_CODING_YUV422, None), None);
    }
}
