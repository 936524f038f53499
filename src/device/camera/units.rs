//! Typed feature values: the one parser for what an operator types as a camera feature's value
//! in the console, on `brushcam camera set` and in scripts, so that `5` means the same thing in
//! all three.
//!
//! A value is a number with an optional unit: `5ms`, `5 ms`, `0.005s`, `500us`, `6dB`, `30fps`,
//! or a raw register value `raw:5` (also `5 raw`). A bare number is in the feature's display
//! unit, the unit the console's feature table shows: milliseconds for the shutter, dB for the
//! gain, fps for the frame rate, always; for the other features their absolute scale where the
//! camera has one (gamma's ratio...), else the raw register value. Range errors quote the value
//! and the range in the unit that was typed.

use std::fmt;

use super::feature::{Feature, FeatureInfo, Unit};

/// The unit a value was typed in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TypedUnit {
    /// No unit: the feature's display unit.
    Bare,
    /// The raw register value.
    Raw,
    /// A time; the factor to seconds (1, 1e-3, 1e-6).
    Time(f64),
    /// Another absolute unit (dB, fps, %...).
    Absolute(Unit),
}

impl TypedUnit {
    fn from_suffix(s: &str) -> Option<TypedUnit> {
        Some(match s {
            "" => TypedUnit::Bare,
            "raw" => TypedUnit::Raw,
            "s" | "sec" => TypedUnit::Time(1.0),
            "ms" => TypedUnit::Time(1e-3),
            "us" | "µs" | "μs" => TypedUnit::Time(1e-6),
            "dB" | "db" | "DB" => TypedUnit::Absolute(Unit::Decibels),
            "fps" | "Hz" | "hz" => TypedUnit::Absolute(Unit::FramesPerSecond),
            "%" => TypedUnit::Absolute(Unit::Percent),
            "deg" => TypedUnit::Absolute(Unit::Degrees),
            "C" | "degC" => TypedUnit::Absolute(Unit::Celsius),
            "K" => TypedUnit::Absolute(Unit::Kelvin),
            "m" => TypedUnit::Absolute(Unit::Metres),
            "F" => TypedUnit::Absolute(Unit::FNumber),
            _ => return None,
        })
    }

    /// The unit's symbol, as typed back in messages.
    pub fn symbol(self) -> &'static str {
        match self {
            TypedUnit::Bare => "",
            TypedUnit::Raw => "raw",
            TypedUnit::Time(1.0) => "s",
            TypedUnit::Time(1e-3) => "ms",
            TypedUnit::Time(_) => "us",
            TypedUnit::Absolute(u) => u.symbol(),
        }
    }
}

/// Unit words a script may write apart from the number (`set camera shutter 5 ms`).
pub fn is_unit_word(word: &str) -> bool {
    !word.is_empty() && TypedUnit::from_suffix(word).is_some()
}

/// A value as typed: the number and its unit, and the text for messages.
#[derive(Debug, Clone, PartialEq)]
pub struct TypedValue {
    pub number: f64,
    pub unit: TypedUnit,
    /// What was typed, trimmed.
    pub text: String,
}

/// What to do with a typed value on one feature of one camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Setting {
    Raw(u32),
    /// In the feature's absolute unit (seconds for the shutter).
    Absolute(f64),
}

/// A typed value that cannot be set; each names the feature and quotes what was typed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ValueError {
    #[error(
        "`{text}` is not a value (a number with an optional unit: 5ms, 0.005s, 500us, 6dB, raw:5)"
    )]
    Syntax { text: String },
    #[error("{feature} {text}: raw values are whole numbers from 0 to 4294967295")]
    NotWhole { feature: Feature, text: String },
    #[error("{feature} {text}: {feature} is set in {expected}, not {typed}")]
    WrongUnit {
        feature: Feature,
        text: String,
        typed: &'static str,
        expected: String,
    },
    #[error("{feature} {text}: this camera has no absolute scale for {feature}; give a raw value (raw:N, range {range})")]
    NoAbsolute {
        feature: Feature,
        text: String,
        range: String,
    },
    #[error("{feature} {text} is out of range: {min} to {max}")]
    OutOfRange {
        feature: Feature,
        text: String,
        min: String,
        max: String,
    },
}

impl ValueError {
    /// Whether the value was well-formed but outside the feature's range.
    pub fn is_out_of_range(&self) -> bool {
        matches!(self, ValueError::OutOfRange { .. })
    }

    /// Whether the camera lacks what the value needs (an absolute scale).
    pub fn is_not_supported(&self) -> bool {
        matches!(self, ValueError::NoAbsolute { .. })
    }
}

/// Shortest text of a number to six significant digits (`5`, not `5.000000000000001`).
pub fn format_number(v: f64) -> String {
    num(v)
}

fn num(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let digits = (5 - v.abs().log10().floor() as i32).clamp(0, 12) as usize;
    let s = format!("{v:.digits$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

fn with_unit(v: f64, symbol: &str) -> String {
    match symbol {
        "" => num(v),
        "raw" => format!("raw {}", num(v)),
        s => format!("{} {s}", num(v)),
    }
}

impl TypedValue {
    /// Parses `5ms`, `5 ms`, `0.005s`, `500us`, `6dB`, `raw:5`, `5 raw`, `5`.
    pub fn parse(text: &str) -> Result<TypedValue, ValueError> {
        let text = text.trim();
        let syntax = || ValueError::Syntax { text: text.into() };
        if let Some(rest) = text.strip_prefix("raw:") {
            let number: f64 = rest.trim().parse().map_err(|_| syntax())?;
            if !number.is_finite() {
                return Err(syntax());
            }
            return Ok(TypedValue {
                number,
                unit: TypedUnit::Raw,
                text: text.into(),
            });
        }
        // The longest numeric prefix followed by a known unit: `5e-3s` is 5e-3 seconds.
        let cuts: Vec<usize> = text
            .char_indices()
            .map(|(i, _)| i)
            .chain([text.len()])
            .collect();
        for &cut in cuts.iter().rev() {
            let (n, u) = text.split_at(cut);
            let Ok(number) = n.trim().parse::<f64>() else {
                continue;
            };
            // `inf` and `NaN` parse as numbers but are nobody's exposure time.
            let digits = n.trim().chars().any(|c| c.is_ascii_digit());
            let Some(unit) = TypedUnit::from_suffix(u.trim()) else {
                continue;
            };
            if !number.is_finite() || !digits {
                return Err(syntax());
            }
            return Ok(TypedValue {
                number,
                unit,
                text: text.into(),
            });
        }
        Err(syntax())
    }

    /// The unit a bare number means for `feature` on a camera that describes it as `info`.
    pub fn display_unit(feature: Feature, info: &FeatureInfo) -> TypedUnit {
        match feature {
            Feature::Shutter => TypedUnit::Time(1e-3),
            Feature::Gain => TypedUnit::Absolute(Unit::Decibels),
            Feature::FrameRate => TypedUnit::Absolute(Unit::FramesPerSecond),
            _ => match info.absolute {
                Some(a) if a.unit == Unit::Seconds => TypedUnit::Time(1e-3),
                Some(a) => TypedUnit::Absolute(a.unit),
                None => TypedUnit::Raw,
            },
        }
    }

    /// What to set on `feature`, given what the camera (with its quirk profile) says about it;
    /// the value is checked against the range here, so the error is in the unit typed.
    pub fn resolve(&self, feature: Feature, info: &FeatureInfo) -> Result<Setting, ValueError> {
        let unit = match self.unit {
            TypedUnit::Bare => Self::display_unit(feature, info),
            u => u,
        };
        let text = self.text.clone();
        let raw_range = format!("{}..{}", info.raw_min, info.raw_max);
        match unit {
            TypedUnit::Bare | TypedUnit::Raw => {
                let n = self.number;
                if n < 0.0 || n.fract() != 0.0 || n > u32::MAX as f64 {
                    return Err(ValueError::NotWhole { feature, text });
                }
                let raw = n as u32;
                if raw < info.raw_min || raw > info.raw_max {
                    return Err(ValueError::OutOfRange {
                        feature,
                        text,
                        min: with_unit(info.raw_min as f64, "raw"),
                        max: with_unit(info.raw_max as f64, "raw"),
                    });
                }
                Ok(Setting::Raw(raw))
            }
            TypedUnit::Time(factor) => {
                let Some(abs) = info.absolute else {
                    return Err(ValueError::NoAbsolute {
                        feature,
                        text,
                        range: raw_range,
                    });
                };
                if abs.unit != Unit::Seconds {
                    return Err(wrong_unit(feature, text, unit, abs.unit));
                }
                let seconds = self.number * factor;
                // A hair of slack: `1000 ms` against a 1 s maximum is not out of range.
                let eps = 1e-9 * abs.max.abs().max(abs.min.abs()).max(1e-12);
                if seconds < abs.min - eps || seconds > abs.max + eps {
                    let symbol = unit.symbol();
                    return Err(ValueError::OutOfRange {
                        feature,
                        text,
                        min: with_unit(abs.min / factor, symbol),
                        max: with_unit(abs.max / factor, symbol),
                    });
                }
                Ok(Setting::Absolute(seconds.clamp(abs.min, abs.max)))
            }
            TypedUnit::Absolute(u) => {
                let Some(abs) = info.absolute else {
                    return Err(ValueError::NoAbsolute {
                        feature,
                        text,
                        range: raw_range,
                    });
                };
                if abs.unit != u {
                    return Err(wrong_unit(feature, text, unit, abs.unit));
                }
                let v = self.number;
                let eps = 1e-9 * abs.max.abs().max(abs.min.abs()).max(1e-12);
                if v < abs.min - eps || v > abs.max + eps {
                    return Err(ValueError::OutOfRange {
                        feature,
                        text,
                        min: with_unit(abs.min, u.symbol()),
                        max: with_unit(abs.max, u.symbol()),
                    });
                }
                Ok(Setting::Absolute(v.clamp(abs.min, abs.max)))
            }
        }
    }
}

fn wrong_unit(feature: Feature, text: String, typed: TypedUnit, has: Unit) -> ValueError {
    let expected = match has {
        Unit::Seconds => "time (s, ms, us)".to_string(),
        Unit::Ratio => "a plain ratio (no unit)".to_string(),
        u => u.symbol().to_string(),
    };
    ValueError::WrongUnit {
        feature,
        text,
        typed: match typed.symbol() {
            "" => "a plain number",
            s => s,
        },
        expected,
    }
}

impl fmt::Display for TypedValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.text)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shutter() -> FeatureInfo {
        // 10 us to 1 s, raw 1..4095 (the simulated FO323C's shape).
        FeatureInfo::manual(1, 4095).with_absolute(1e-5, 1.0, Unit::Seconds)
    }

    fn set(text: &str, feature: Feature, info: &FeatureInfo) -> Result<Setting, ValueError> {
        TypedValue::parse(text)?.resolve(feature, info)
    }

    #[test]
    fn every_spelling_of_five_milliseconds_is_five_milliseconds() {
        let info = shutter();
        for t in [
            "5", "5ms", "5 ms", "0.005s", "5000us", "5000 µs", "5e-3s", "5.0",
        ] {
            match set(t, Feature::Shutter, &info) {
                Ok(Setting::Absolute(s)) => assert!((s - 0.005).abs() < 1e-15, "{t}: {s}"),
                other => panic!("{t}: {other:?}"),
            }
        }
        assert_eq!(set("raw:5", Feature::Shutter, &info), Ok(Setting::Raw(5)));
        assert_eq!(set("5 raw", Feature::Shutter, &info), Ok(Setting::Raw(5)));
    }

    #[test]
    fn range_errors_speak_the_unit_typed() {
        let info = shutter();
        let e = |t: &str| set(t, Feature::Shutter, &info).unwrap_err().to_string();
        assert_eq!(
            e("5000"),
            "shutter 5000 is out of range: 0.01 ms to 1000 ms"
        );
        assert_eq!(
            e("5000ms"),
            "shutter 5000ms is out of range: 0.01 ms to 1000 ms"
        );
        assert_eq!(e("2s"), "shutter 2s is out of range: 0.00001 s to 1 s");
        assert_eq!(e("5us"), "shutter 5us is out of range: 10 us to 1000000 us");
        assert_eq!(
            e("raw:5000"),
            "shutter raw:5000 is out of range: raw 1 to raw 4095"
        );
        assert!(set("5000", Feature::Shutter, &info)
            .unwrap_err()
            .is_out_of_range());
        // The bounds themselves are in range.
        assert_eq!(
            set("1000ms", Feature::Shutter, &info),
            Ok(Setting::Absolute(1.0))
        );
    }

    #[test]
    fn a_unit_that_does_not_fit_the_feature_is_refused() {
        let info = shutter();
        let e = set("6dB", Feature::Shutter, &info).unwrap_err().to_string();
        assert_eq!(e, "shutter 6dB: shutter is set in time (s, ms, us), not dB");
        let gain = FeatureInfo::manual(0, 255).with_absolute(0.0, 24.0, Unit::Decibels);
        assert_eq!(set("6dB", Feature::Gain, &gain), Ok(Setting::Absolute(6.0)));
        assert_eq!(set("6", Feature::Gain, &gain), Ok(Setting::Absolute(6.0)));
        assert!(set("6ms", Feature::Gain, &gain).is_err());
        assert_eq!(
            set("30dB", Feature::Gain, &gain).unwrap_err().to_string(),
            "gain 30dB is out of range: 0 dB to 24 dB"
        );
    }

    #[test]
    fn without_an_absolute_scale_physical_units_ask_for_raw() {
        let raw_only = FeatureInfo::manual(1, 4095);
        let e = set("5", Feature::Shutter, &raw_only).unwrap_err();
        assert!(e.is_not_supported());
        assert!(e.to_string().contains("raw:N, range 1..4095"), "{e}");
        assert_eq!(
            set("raw:5", Feature::Shutter, &raw_only),
            Ok(Setting::Raw(5))
        );
        // A feature with no physical unit: a bare number is its raw value.
        let brightness = FeatureInfo::manual(0, 255);
        assert_eq!(
            set("40", Feature::Brightness, &brightness),
            Ok(Setting::Raw(40))
        );
        assert!(matches!(
            set("4.5", Feature::Brightness, &brightness),
            Err(ValueError::NotWhole { .. })
        ));
        // Gamma with an absolute ratio: a bare number is the ratio, as the console shows it.
        let gamma = FeatureInfo::manual(1, 40).with_absolute(0.1, 4.0, Unit::Ratio);
        assert_eq!(
            set("1.0", Feature::Gamma, &gamma),
            Ok(Setting::Absolute(1.0))
        );
    }

    #[test]
    fn garbage_is_a_syntax_error_quoting_it() {
        for t in [
            "",
            "ms",
            "five",
            "5 parsecs",
            "inf",
            "NaN ms",
            "raw:",
            "raw:x",
            "--5",
        ] {
            let e = TypedValue::parse(t).unwrap_err();
            assert!(matches!(e, ValueError::Syntax { .. }), "{t}: {e:?}");
        }
    }
}
