//! GenICam feature names (SFNC, with the legacy names older GigE Vision cameras use) and PFNC
//! pixel-format codes, for the Aravis backend; plain data so it is tested in the default build.

use crate::imaging::frame::{BayerPattern, PixelFormat};

use super::super::feature::{Feature, FeatureMode, Unit};

/// Where a feature lives in a GenICam node map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GenicamMap {
    /// Float nodes for the absolute value, SFNC name first, then legacy names.
    pub float_nodes: &'static [&'static str],
    /// Integer nodes for the raw value (legacy cameras).
    pub int_nodes: &'static [&'static str],
    /// Absolute value in `unit` = `scale` * node value.
    pub scale: f64,
    pub unit: Unit,
    /// `BalanceRatioSelector` entry to select first.
    pub selector: Option<(&'static str, &'static str)>,
    /// Enumeration node of the automatic mode (`Off`, `Continuous`, `Once`).
    pub auto_node: Option<&'static str>,
}

pub fn genicam_map(feature: Feature) -> Option<GenicamMap> {
    let m = |float_nodes, int_nodes, scale, unit, selector, auto_node| GenicamMap {
        float_nodes,
        int_nodes,
        scale,
        unit,
        selector,
        auto_node,
    };
    Some(match feature {
        // SFNC exposure is in microseconds.
        Feature::Shutter => m(
            &["ExposureTime", "ExposureTimeAbs"],
            &["ExposureTimeRaw"],
            1e-6,
            Unit::Seconds,
            None,
            Some("ExposureAuto"),
        ),
        Feature::Gain => m(
            &["Gain", "GainAbs"],
            &["GainRaw"],
            1.0,
            Unit::Decibels,
            None,
            Some("GainAuto"),
        ),
        Feature::WhiteBalanceVR => m(
            &["BalanceRatio", "BalanceRatioAbs"],
            &["BalanceRatioRaw"],
            1.0,
            Unit::Ratio,
            Some(("BalanceRatioSelector", "Red")),
            Some("BalanceWhiteAuto"),
        ),
        Feature::WhiteBalanceUB => m(
            &["BalanceRatio", "BalanceRatioAbs"],
            &["BalanceRatioRaw"],
            1.0,
            Unit::Ratio,
            Some(("BalanceRatioSelector", "Blue")),
            Some("BalanceWhiteAuto"),
        ),
        Feature::Gamma => m(&["Gamma"], &[], 1.0, Unit::Ratio, None, None),
        Feature::Brightness => m(
            &["BlackLevel", "BlackLevelAbs"],
            &["BlackLevelRaw"],
            1.0,
            Unit::Ratio,
            None,
            Some("BlackLevelAuto"),
        ),
        Feature::FrameRate => m(
            &["AcquisitionFrameRate", "AcquisitionFrameRateAbs"],
            &[],
            1.0,
            Unit::FramesPerSecond,
            None,
            None,
        ),
        Feature::Temperature => m(&["DeviceTemperature"], &[], 1.0, Unit::Celsius, None, None),
        Feature::Sharpness => m(&[], &["Sharpness"], 1.0, Unit::Ratio, None, None),
        Feature::Hue => m(&["Hue"], &[], 1.0, Unit::Degrees, None, None),
        Feature::Saturation => m(&["Saturation"], &[], 1.0, Unit::Ratio, None, None),
        Feature::AutoExposure | Feature::Iris | Feature::Focus | Feature::Trigger => return None,
    })
}

/// GenICam's automatic-mode enumeration entry for a mode.
pub fn auto_entry(mode: FeatureMode) -> &'static str {
    match mode {
        FeatureMode::Manual => "Off",
        FeatureMode::Auto => "Continuous",
        FeatureMode::OnePush => "Once",
    }
}

pub fn mode_from_entry(entry: &str) -> Option<FeatureMode> {
    Some(match entry {
        "Off" => FeatureMode::Manual,
        "Continuous" => FeatureMode::Auto,
        "Once" => FeatureMode::OnePush,
        _ => return None,
    })
}

/// PFNC codes (as Aravis' `ARV_PIXEL_FORMAT_*`) of the formats brushcam takes as they are.
pub const PFNC_MONO8: u32 = 0x0108_0001;
pub const PFNC_BAYER_GR8: u32 = 0x0108_0008;
pub const PFNC_BAYER_RG8: u32 = 0x0108_0009;
pub const PFNC_BAYER_GB8: u32 = 0x0108_000a;
pub const PFNC_BAYER_BG8: u32 = 0x0108_000b;
pub const PFNC_RGB8: u32 = 0x0218_0014;

pub fn pixel_format_from_pfnc(code: u32) -> Option<PixelFormat> {
    Some(match code {
        PFNC_MONO8 => PixelFormat::Gray8,
        PFNC_BAYER_GR8 => PixelFormat::Bayer8(BayerPattern::Grbg),
        PFNC_BAYER_RG8 => PixelFormat::Bayer8(BayerPattern::Rggb),
        PFNC_BAYER_GB8 => PixelFormat::Bayer8(BayerPattern::Gbrg),
        PFNC_BAYER_BG8 => PixelFormat::Bayer8(BayerPattern::Bggr),
        PFNC_RGB8 => PixelFormat::Rgb8,
        _ => return None,
    })
}

/// The SFNC `PixelFormat` entry name of a frame format.
pub fn pfnc_name(format: PixelFormat) -> Option<&'static str> {
    Some(match format {
        PixelFormat::Gray8 => "Mono8",
        PixelFormat::Bayer8(BayerPattern::Grbg) => "BayerGR8",
        PixelFormat::Bayer8(BayerPattern::Rggb) => "BayerRG8",
        PixelFormat::Bayer8(BayerPattern::Gbrg) => "BayerGB8",
        PixelFormat::Bayer8(BayerPattern::Bggr) => "BayerBG8",
        PixelFormat::Rgb8 => "RGB8",
        PixelFormat::Yuv420p => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sfnc_names_first_legacy_after() {
        let s = genicam_map(Feature::Shutter).unwrap();
        assert_eq!(s.float_nodes, &["ExposureTime", "ExposureTimeAbs"]);
        assert_eq!(s.scale, 1e-6);
        assert_eq!(genicam_map(Feature::Gain).unwrap().int_nodes, &["GainRaw"]);
        assert_eq!(
            genicam_map(Feature::WhiteBalanceVR).unwrap().selector,
            Some(("BalanceRatioSelector", "Red"))
        );
        assert_eq!(
            genicam_map(Feature::Brightness).unwrap().float_nodes[0],
            "BlackLevel"
        );
        assert_eq!(
            mode_from_entry(auto_entry(FeatureMode::OnePush)),
            Some(FeatureMode::OnePush)
        );
    }

    #[test]
    fn pfnc_codes_round_trip() {
        // The PFNC 2.x table (and Aravis' arvenums.h), written out: code, SFNC name, the frame
        // format brushcam takes it as.
        let table = [
            (0x0108_0001, "Mono8", PixelFormat::Gray8),
            (
                0x0108_0008,
                "BayerGR8",
                PixelFormat::Bayer8(BayerPattern::Grbg),
            ),
            (
                0x0108_0009,
                "BayerRG8",
                PixelFormat::Bayer8(BayerPattern::Rggb),
            ),
            (
                0x0108_000a,
                "BayerGB8",
                PixelFormat::Bayer8(BayerPattern::Gbrg),
            ),
            (
                0x0108_000b,
                "BayerBG8",
                PixelFormat::Bayer8(BayerPattern::Bggr),
            ),
            (0x0218_0014, "RGB8", PixelFormat::Rgb8),
        ];
        for (code, name, format) in table {
            assert_eq!(
                pixel_format_from_pfnc(code),
                Some(format),
                "{name} {code:#x}"
            );
            assert_eq!(pfnc_name(format), Some(name), "{format:?}");
        }
        // The constants the backend uses are the table's codes.
        let consts = [
            PFNC_MONO8,
            PFNC_BAYER_GR8,
            PFNC_BAYER_RG8,
            PFNC_BAYER_GB8,
            PFNC_BAYER_BG8,
            PFNC_RGB8,
        ];
        assert_eq!(consts, table.map(|(code, _, _)| code));
        // Formats brushcam does not take as they are: Mono10, Mono16, BayerRG10, BayerRG12p,
        // YUV422_8, BGR8.
        for code in [
            0x0110_0003,
            0x0110_0007,
            0x0110_000d,
            0x010c_0059,
            0x0210_0032,
            0x0218_0015,
        ] {
            assert_eq!(pixel_format_from_pfnc(code), None, "{code:#x}");
        }
        assert_eq!(pfnc_name(PixelFormat::Yuv420p), None);
    }
}
