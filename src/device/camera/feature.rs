//! The IIDC (DCAM) feature model: which features exist, what a camera claims about each one
//! (present, readable, modes, raw and absolute ranges), and range checks on values.

use std::fmt;

/// Camera features, following the IIDC 1.31 feature set. White balance carries two values in IIDC
/// (U/B and V/R); they are listed as two features so each has its own value, range and table row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Feature {
    Brightness,
    AutoExposure,
    Sharpness,
    /// White balance U/B: the blue channel gain.
    WhiteBalanceUB,
    /// White balance V/R: the red channel gain.
    WhiteBalanceVR,
    Hue,
    Saturation,
    Gamma,
    /// Exposure time.
    Shutter,
    Gain,
    Iris,
    Focus,
    Temperature,
    Trigger,
    FrameRate,
}

impl Feature {
    pub const ALL: [Feature; 15] = [
        Feature::Brightness,
        Feature::AutoExposure,
        Feature::Sharpness,
        Feature::WhiteBalanceUB,
        Feature::WhiteBalanceVR,
        Feature::Hue,
        Feature::Saturation,
        Feature::Gamma,
        Feature::Shutter,
        Feature::Gain,
        Feature::Iris,
        Feature::Focus,
        Feature::Temperature,
        Feature::Trigger,
        Feature::FrameRate,
    ];

    /// Name used in profiles and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Feature::Brightness => "brightness",
            Feature::AutoExposure => "auto_exposure",
            Feature::Sharpness => "sharpness",
            Feature::WhiteBalanceUB => "white_balance_ub",
            Feature::WhiteBalanceVR => "white_balance_vr",
            Feature::Hue => "hue",
            Feature::Saturation => "saturation",
            Feature::Gamma => "gamma",
            Feature::Shutter => "shutter",
            Feature::Gain => "gain",
            Feature::Iris => "iris",
            Feature::Focus => "focus",
            Feature::Temperature => "temperature",
            Feature::Trigger => "trigger",
            Feature::FrameRate => "frame_rate",
        }
    }

    /// Parses a feature name; accepts a few aliases operators type (`exposure`, `wb_blue`).
    pub fn from_name(name: &str) -> Option<Feature> {
        let n = name.trim().to_ascii_lowercase().replace('-', "_");
        Some(match n.as_str() {
            "brightness" => Feature::Brightness,
            "auto_exposure" | "exposure" => Feature::AutoExposure,
            "sharpness" => Feature::Sharpness,
            "white_balance_ub" | "wb_blue" | "wb_ub" => Feature::WhiteBalanceUB,
            "white_balance_vr" | "wb_red" | "wb_vr" => Feature::WhiteBalanceVR,
            "hue" => Feature::Hue,
            "saturation" => Feature::Saturation,
            "gamma" => Feature::Gamma,
            "shutter" | "exposure_time" => Feature::Shutter,
            "gain" => Feature::Gain,
            "iris" => Feature::Iris,
            "focus" => Feature::Focus,
            "temperature" => Feature::Temperature,
            "trigger" => Feature::Trigger,
            "frame_rate" | "framerate" | "fps" => Feature::FrameRate,
            _ => return None,
        })
    }

    /// Features a profile name stands for: `white_balance` covers both of its values.
    pub fn expand_name(name: &str) -> Option<Vec<Feature>> {
        let n = name.trim().to_ascii_lowercase();
        if n == "white_balance" || n == "wb" {
            return Some(vec![Feature::WhiteBalanceUB, Feature::WhiteBalanceVR]);
        }
        Feature::from_name(&n).map(|f| vec![f])
    }
}

impl fmt::Display for Feature {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Control modes a feature offers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FeatureModes {
    /// The value can be set by the host.
    pub manual: bool,
    /// The camera adjusts the value itself.
    pub auto: bool,
    /// The camera adjusts once on request, then holds.
    pub one_push: bool,
}

/// The mode a feature is in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FeatureMode {
    Manual,
    Auto,
    OnePush,
}

impl FeatureMode {
    pub fn name(self) -> &'static str {
        match self {
            FeatureMode::Manual => "manual",
            FeatureMode::Auto => "auto",
            FeatureMode::OnePush => "one_push",
        }
    }
}

/// Unit of a feature's absolute value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unit {
    Seconds,
    Decibels,
    /// Dimensionless: gamma exponents, white-balance ratios.
    Ratio,
    Percent,
    Degrees,
    Celsius,
    Kelvin,
    FramesPerSecond,
    Metres,
    FNumber,
}

impl Unit {
    pub fn symbol(self) -> &'static str {
        match self {
            Unit::Seconds => "s",
            Unit::Decibels => "dB",
            Unit::Ratio => "",
            Unit::Percent => "%",
            Unit::Degrees => "deg",
            Unit::Celsius => "C",
            Unit::Kelvin => "K",
            Unit::FramesPerSecond => "fps",
            Unit::Metres => "m",
            Unit::FNumber => "F",
        }
    }
}

/// Range of a feature's absolute (physical) value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AbsoluteRange {
    pub min: f64,
    pub max: f64,
    pub unit: Unit,
}

/// What a camera claims about one feature (before or after a quirk profile corrects it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeatureInfo {
    pub present: bool,
    pub readable: bool,
    pub modes: FeatureModes,
    pub raw_min: u32,
    pub raw_max: u32,
    pub absolute: Option<AbsoluteRange>,
}

impl FeatureInfo {
    /// A feature the camera does not have.
    pub const ABSENT: FeatureInfo = FeatureInfo {
        present: false,
        readable: false,
        modes: FeatureModes {
            manual: false,
            auto: false,
            one_push: false,
        },
        raw_min: 0,
        raw_max: 0,
        absolute: None,
    };

    /// A readable, manually settable feature with a raw range.
    pub fn manual(raw_min: u32, raw_max: u32) -> Self {
        FeatureInfo {
            present: true,
            readable: true,
            modes: FeatureModes {
                manual: true,
                ..FeatureModes::default()
            },
            raw_min,
            raw_max,
            absolute: None,
        }
    }

    pub fn with_absolute(mut self, min: f64, max: f64, unit: Unit) -> Self {
        self.absolute = Some(AbsoluteRange { min, max, unit });
        self
    }

    pub fn with_auto(mut self) -> Self {
        self.modes.auto = true;
        self
    }

    /// Checks that the host may set this feature and that `raw` lies in its range.
    pub fn check_raw(
        &self,
        device: &str,
        feature: Feature,
        raw: u32,
    ) -> Result<(), super::CameraError> {
        self.check_settable(device, feature)?;
        if raw < self.raw_min || raw > self.raw_max {
            return Err(super::CameraError::OutOfRange {
                device: device.to_string(),
                feature,
                value: raw as f64,
                min: self.raw_min as f64,
                max: self.raw_max as f64,
            });
        }
        Ok(())
    }

    /// Checks that the host may set this feature by absolute value and that `value` is in range.
    pub fn check_absolute(
        &self,
        device: &str,
        feature: Feature,
        value: f64,
    ) -> Result<(), super::CameraError> {
        self.check_settable(device, feature)?;
        let Some(abs) = self.absolute else {
            return Err(super::CameraError::not_supported(
                device,
                format!("absolute control of {feature}"),
            ));
        };
        if !value.is_finite() || value < abs.min || value > abs.max {
            return Err(super::CameraError::OutOfRange {
                device: device.to_string(),
                feature,
                value,
                min: abs.min,
                max: abs.max,
            });
        }
        Ok(())
    }

    fn check_settable(&self, device: &str, feature: Feature) -> Result<(), super::CameraError> {
        if !self.present {
            return Err(super::CameraError::not_supported(
                device,
                format!("feature {feature} (not present)"),
            ));
        }
        if !self.modes.manual {
            return Err(super::CameraError::not_supported(
                device,
                format!("manual control of {feature}"),
            ));
        }
        Ok(())
    }

    /// Text of the modes offered, e.g. `manual,auto`.
    pub fn modes_text(&self) -> String {
        let mut v = Vec::new();
        if self.modes.manual {
            v.push("manual");
        }
        if self.modes.auto {
            v.push("auto");
        }
        if self.modes.one_push {
            v.push("one_push");
        }
        if v.is_empty() {
            "-".to_string()
        } else {
            v.join(",")
        }
    }
}

/// A linear map between raw register values and absolute values, for backends and the mock whose
/// absolute scale is `abs = offset + scale * raw`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearScale {
    pub offset: f64,
    pub scale: f64,
}

impl LinearScale {
    pub fn to_absolute(self, raw: u32) -> f64 {
        self.offset + self.scale * raw as f64
    }

    /// The nearest raw value (clamped to `[min, max]`).
    pub fn to_raw(self, abs: f64, min: u32, max: u32) -> u32 {
        let r = ((abs - self.offset) / self.scale).round();
        r.clamp(min as f64, max as f64) as u32
    }
}
