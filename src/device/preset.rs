//! Settings presets: a named set of camera feature values and light levels, taken from the
//! device-state store ([`DevicePreset::from_state`]), saved as TOML (crash-safe), loaded from a
//! preset file or a session's `settings.toml` (the same `[camera.features.NAME]` and
//! `[light.levels]` tables), and applied to the devices with a report of what the camera took
//! and what it refused or changed ([`ApplyReport`]). Calibration profiles and the wizard's Esc
//! restore apply their settings through the same code.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::device::camera::{CameraError, CameraHandle, Feature, FeatureInfo, FeatureMode};
use crate::device::light::{LightController, Segment, SegmentLevels};
use crate::device::state::DeviceState;

/// The largest preset file read (a `settings.toml` is a few kilobytes; a bigger file is not one).
pub const MAX_PRESET_BYTES: u64 = 1 << 20;

/// Errors of presets.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PresetError {
    #[error("preset {path}: {message}")]
    File { path: String, message: String },
    #[error(transparent)]
    Write(#[from] crate::fsio::FsError),
}

/// One feature's value in a preset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct PresetFeature {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub raw: Option<u32>,
    /// Informative: the raw value is what is applied (it is exact).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub absolute: Option<f64>,
    /// `manual`, `auto`, `one_push`, or `unknown`.
    #[serde(default = "manual")]
    pub mode: String,
}

fn manual() -> String {
    "manual".into()
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
struct CameraTable {
    #[serde(default)]
    features: BTreeMap<String, PresetFeature>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
struct LightTable {
    #[serde(default)]
    levels: BTreeMap<String, u8>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
struct PresetFile {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    preset: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    profile: Option<String>,
    #[serde(default)]
    camera: CameraTable,
    #[serde(default)]
    light: LightTable,
}

/// Camera feature values and light levels to put on the devices.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DevicePreset {
    /// What it is called (a file, a profile, "before the wizard").
    pub name: String,
    /// Feature name -> value, applied in [`Feature::ALL`] order.
    pub features: BTreeMap<String, PresetFeature>,
    /// Levels per segment (`None`: leave the lights alone).
    pub light: Option<SegmentLevels>,
}

/// What applying a preset did.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ApplyReport {
    /// One line per setting the devices took, as read back.
    pub applied: Vec<String>,
    /// One line per setting refused, clamped or absent, naming the feature and why.
    pub refused: Vec<String>,
}

impl ApplyReport {
    /// A one-line summary for the status bar.
    pub fn summary(&self) -> String {
        if self.refused.is_empty() {
            format!("{} settings applied", self.applied.len())
        } else {
            format!(
                "{} settings applied; refused: {}",
                self.applied.len(),
                self.refused.join("; ")
            )
        }
    }
}

/// What a preset needs of a camera (the console's [`CameraHandle`]; a test's double).
pub trait PresetCamera {
    fn feature_info(&mut self, feature: Feature) -> Result<FeatureInfo, CameraError>;
    fn get_raw(&mut self, feature: Feature) -> Result<u32, CameraError>;
    fn set_raw(&mut self, feature: Feature, raw: u32) -> Result<(), CameraError>;
    fn get_mode(&mut self, feature: Feature) -> Result<FeatureMode, CameraError>;
    fn set_feature_mode(&mut self, feature: Feature, mode: FeatureMode) -> Result<(), CameraError>;
}

impl PresetCamera for CameraHandle {
    fn feature_info(&mut self, feature: Feature) -> Result<FeatureInfo, CameraError> {
        CameraHandle::feature_info(self, feature)
    }
    fn get_raw(&mut self, feature: Feature) -> Result<u32, CameraError> {
        CameraHandle::get_raw(self, feature)
    }
    fn set_raw(&mut self, feature: Feature, raw: u32) -> Result<(), CameraError> {
        CameraHandle::set_raw(self, feature, raw)
    }
    fn get_mode(&mut self, feature: Feature) -> Result<FeatureMode, CameraError> {
        CameraHandle::get_mode(self, feature)
    }
    fn set_feature_mode(&mut self, feature: Feature, mode: FeatureMode) -> Result<(), CameraError> {
        CameraHandle::set_feature_mode(self, feature, mode)
    }
}

fn mode_from_name(name: &str) -> Option<FeatureMode> {
    match name {
        "manual" => Some(FeatureMode::Manual),
        "auto" => Some(FeatureMode::Auto),
        "one_push" => Some(FeatureMode::OnePush),
        _ => None,
    }
}

impl DevicePreset {
    /// The settings the devices reported, as a preset (features whose mode or value is unknown
    /// are left out: applying them could only guess).
    pub fn from_state(state: &DeviceState, name: impl Into<String>) -> Self {
        let features = state
            .features
            .iter()
            .filter(|f| f.info.modes.manual && f.raw.is_some())
            .map(|f| {
                (
                    f.feature.name().to_string(),
                    PresetFeature {
                        raw: f.raw,
                        absolute: f.absolute,
                        mode: f.mode.map_or("manual", |m| m.name()).to_string(),
                    },
                )
            })
            .collect();
        DevicePreset {
            name: name.into(),
            features,
            light: state.light.levels,
        }
    }

    /// Reads a preset file or a session's `settings.toml` (bounded in size before it is read).
    pub fn load(path: &Path) -> Result<Self, PresetError> {
        let err = |message: String| PresetError::File {
            path: path.display().to_string(),
            message,
        };
        let len = std::fs::metadata(path)
            .map_err(|e| err(e.to_string()))?
            .len();
        if len > MAX_PRESET_BYTES {
            return Err(err(format!(
                "{len} bytes; a preset is at most {MAX_PRESET_BYTES}"
            )));
        }
        let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
        let file: PresetFile = toml::from_str(&text).map_err(|e| err(e.to_string()))?;
        for name in file.camera.features.keys() {
            if Feature::from_name(name).is_none() {
                return Err(err(format!("[camera.features.{name}]: no such feature")));
            }
        }
        let light = if file.light.levels.is_empty() {
            None
        } else {
            let mut l = SegmentLevels::OFF;
            for (name, &level) in &file.light.levels {
                let s: Segment = name
                    .parse()
                    .map_err(|_| err(format!("[light.levels] {name}: no such segment")))?;
                l[s] = level;
            }
            Some(l)
        };
        if file.camera.features.is_empty() && light.is_none() {
            return Err(err(
                "no [camera.features.*] and no [light.levels]: nothing to apply".into(),
            ));
        }
        let name = file
            .preset
            .or(file.profile)
            .unwrap_or_else(|| path.display().to_string());
        Ok(DevicePreset {
            name,
            features: file.camera.features,
            light,
        })
    }

    /// Writes the preset to `path` (temporary beside it, fsynced, renamed).
    pub fn save(&self, path: &Path) -> Result<(), PresetError> {
        let file = PresetFile {
            preset: Some(self.name.clone()),
            profile: None,
            camera: CameraTable {
                features: self.features.clone(),
            },
            light: LightTable {
                levels: self
                    .light
                    .map(|l| l.iter().map(|(s, v)| (s.name().to_string(), v)).collect())
                    .unwrap_or_default(),
            },
        };
        let text = toml::to_string_pretty(&file).map_err(|e| PresetError::File {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        crate::fsio::write_atomic(path, text.as_bytes())?;
        Ok(())
    }

    /// Puts the preset on the devices: per feature the manual mode, the raw value, then the
    /// preset's mode if it is another; then the lights. Every setting is judged by what the
    /// camera reads back, so a clamp or an ignored value is reported as refused. Nothing is
    /// fatal: a refused feature does not stop the others.
    pub fn apply(
        &self,
        cam: &mut dyn PresetCamera,
        light: Option<&mut dyn LightController>,
    ) -> ApplyReport {
        let mut report = ApplyReport::default();
        for feature in Feature::ALL {
            let Some(want) = self.features.get(feature.name()) else {
                continue;
            };
            apply_feature(cam, feature, want, &mut report);
        }
        if let (Some(levels), Some(light)) = (self.light, light) {
            let text = levels_text(&levels);
            match light.set_all(levels).and_then(|()| light.get()) {
                Ok(back) if back == levels => report.applied.push(format!("lights {text}")),
                Ok(back) => report.refused.push(format!(
                    "lights {text}: the controller reports {}",
                    levels_text(&back)
                )),
                Err(e) => report.refused.push(format!("lights {text}: {e}")),
            }
        }
        report
    }
}

/// `N8 E8 S8 W8 R0`.
pub fn levels_text(l: &SegmentLevels) -> String {
    format!(
        "N{} E{} S{} W{} R{}",
        l[Segment::North],
        l[Segment::East],
        l[Segment::South],
        l[Segment::West],
        l[Segment::Ring]
    )
}

fn apply_feature(
    cam: &mut dyn PresetCamera,
    feature: Feature,
    want: &PresetFeature,
    report: &mut ApplyReport,
) {
    let info = match cam.feature_info(feature) {
        Ok(i) => i,
        Err(e) => {
            report.refused.push(format!("{feature}: {e}"));
            return;
        }
    };
    if !info.present {
        report
            .refused
            .push(format!("{feature}: the camera has none"));
        return;
    }
    if !info.modes.manual {
        report
            .refused
            .push(format!("{feature}: not settable on this camera"));
        return;
    }
    let mode = mode_from_name(&want.mode);
    if let Some(raw) = want.raw {
        if cam.get_mode(feature).ok() != Some(FeatureMode::Manual) {
            if let Err(e) = cam.set_feature_mode(feature, FeatureMode::Manual) {
                report
                    .refused
                    .push(format!("{feature}: cannot switch to manual: {e}"));
                return;
            }
        }
        let set = cam.set_raw(feature, raw);
        match (set, cam.get_raw(feature)) {
            (_, Ok(back)) if back == raw => report.applied.push(format!("{feature} raw {raw}")),
            (Ok(()), Ok(back)) => report
                .refused
                .push(format!("{feature} raw {raw}: the camera reads back {back}")),
            (Err(e), Ok(back)) => report
                .refused
                .push(format!("{feature} raw {raw}: {e} (reads back {back})")),
            (Err(e), Err(_)) | (Ok(()), Err(e)) => {
                report.refused.push(format!("{feature} raw {raw}: {e}"))
            }
        }
    }
    match mode {
        Some(FeatureMode::Manual) | None => {}
        Some(m) => match cam.set_feature_mode(feature, m) {
            Ok(()) => report.applied.push(format!("{feature} {}", m.name())),
            Err(e) => report.refused.push(format!("{feature} {}: {e}", m.name())),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_session_settings_file_loads_as_a_preset() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("settings.toml");
        std::fs::write(
            &p,
            "saved = \"x\"\ndevices = \"d\"\nprofile = \"/p/white.toml\"\n\
             [camera]\nidentity = \"i\"\nprofile = \"q\"\nmode = \"1024x768 bayer\"\n\
             [camera.features.gain]\nraw = 54\nabsolute = 2.5\nunit = \"dB\"\nmode = \"manual\"\n\
             [light]\ncontroller = \"c\"\n[light.levels]\nnorth = 14\neast = 14\nsouth = 14\nwest = 14\nring = 0\n\
             [engine]\nx = 1\n",
        )
        .unwrap();
        let preset = DevicePreset::load(&p).unwrap();
        assert_eq!(preset.name, "/p/white.toml");
        assert_eq!(preset.features["gain"].raw, Some(54));
        assert_eq!(preset.light, Some(SegmentLevels::new(14, 14, 14, 14, 0)));
    }

    #[test]
    fn bad_presets_are_refused_naming_the_problem() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.toml");
        std::fs::write(&p, "[camera.features.warp]\nraw = 1\n").unwrap();
        let e = DevicePreset::load(&p).unwrap_err().to_string();
        assert!(e.contains("warp") && e.contains("no such feature"), "{e}");
        std::fs::write(&p, "title = 1\n").unwrap();
        let e = DevicePreset::load(&p).unwrap_err().to_string();
        assert!(e.contains("nothing to apply"), "{e}");
        std::fs::write(&p, "[light.levels]\nup = 3\n").unwrap();
        let e = DevicePreset::load(&p).unwrap_err().to_string();
        assert!(e.contains("up"), "{e}");
    }

    #[test]
    fn saved_presets_load_back_equal() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.toml");
        let mut features = BTreeMap::new();
        features.insert(
            "shutter".to_string(),
            PresetFeature {
                raw: Some(300),
                absolute: Some(0.003),
                mode: "manual".into(),
            },
        );
        let preset = DevicePreset {
            name: "bright".into(),
            features,
            light: Some(SegmentLevels::new(1, 2, 3, 4, 5)),
        };
        preset.save(&p).unwrap();
        assert_eq!(DevicePreset::load(&p).unwrap(), preset);
    }
}
