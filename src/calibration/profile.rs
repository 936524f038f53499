//! The calibration profile on disk: a [`FlatFieldProfile`] (TOML `[flat_field]` + 16-bit gain map,
//! optional dark frame) whose metadata tables hold everything else the calibration found:
//!
//! ```toml
//! [calibration]    # created (RFC 3339), tool
//! [camera]         # backend, id, vendor, model, serial, quirk profile, width, height, pixel_format
//! [settings.gain]  # every readable feature: raw, absolute, unit, mode
//! [lights]         # controller, steps, level per segment, searched level
//! [white_balance]  # software gains R G B (already folded into the gain map), camera raw values
//! [exposure]       # Eq. 22: max speed, px/mm, delta, bound, exposure in force
//! [statistics]     # linearity per light level, gain, flat-field statistics
//! [directional]    # optional: per-light flat fields and positions (super::directional)
//! ```
//!
//! The gain map is what the engine applies: the flat field times the software white balance, so
//! any tool that reads a [`FlatFieldProfile`] (the engine's `--flat-field`) applies the whole
//! calibration. Profiles live in `dirs::data_dir()/brushcam/profiles/NAME/calibration.toml` or at
//! a given path; saving never overwrites a profile.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::device::camera::Feature;
use crate::device::light::{LightController, Segment, SegmentLevels};
use crate::device::preset::{ApplyReport, DevicePreset, PresetCamera, PresetFeature};
use crate::imaging::{FlatField, FlatFieldProfile};

use super::device::CalibrationCamera;
use super::workflow::{
    fold_white_balance, CalibrationData, DirectionalLight, ExposureBound, LinearityPoint,
};
use super::CalibrationError;

/// File name of a profile inside its folder.
pub const PROFILE_FILE: &str = "calibration.toml";
/// The file naming the active profile, inside the profiles folder.
pub const ACTIVE_FILE: &str = "active";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraInfo {
    pub backend: String,
    pub id: String,
    pub vendor: String,
    pub model: String,
    pub serial: String,
    pub quirk_profile: String,
    pub width: u32,
    pub height: u32,
    pub pixel_format: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FeatureValue {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub raw: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub absolute: Option<f64>,
    #[serde(default)]
    pub unit: String,
    #[serde(default)]
    pub settable: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LightInfo {
    pub controller: String,
    pub steps: u8,
    pub levels: BTreeMap<String, u8>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub searched_level: Option<u8>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WhiteBalanceInfo {
    /// Software gains R, G, B, already part of the gain map.
    pub software: [f64; 3],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_vr: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_ub: Option<u32>,
    /// Channel / green after the balance.
    pub residual: [f64; 3],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Statistics {
    pub linearity: Vec<LinearityPoint>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gain_raw: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gain_db: Option<f64>,
    pub snapshots: usize,
    pub snapshots_used: usize,
    pub rejected: Vec<String>,
    pub channel_mean: [f64; 3],
    pub nonuniformity: [f64; 3],
    pub gain_min: [f64; 3],
    pub gain_max: [f64; 3],
    pub residual_rms: [f64; 3],
    pub dark_frame: bool,
}

/// A calibration: the gain map and everything that was in force when it was taken.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationProfile {
    pub created: String,
    pub camera: CameraInfo,
    pub settings: BTreeMap<String, FeatureValue>,
    pub lights: LightInfo,
    pub white_balance: WhiteBalanceInfo,
    pub exposure: Option<ExposureBound>,
    pub statistics: Statistics,
    /// The gain map the engine applies (flat field x software white balance).
    pub flat: FlatFieldProfile,
    /// Each light alone: flat field and position (empty: not calibrated).
    pub directional: Vec<DirectionalLight>,
}

/// One line of `list`.
#[derive(Debug, Clone, PartialEq)]
pub struct ProfileSummary {
    pub path: PathBuf,
    pub created: String,
    pub camera: String,
    pub size: (u32, u32),
}

fn profile_error(path: &Path, message: impl Into<String>) -> CalibrationError {
    CalibrationError::Profile {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// `dirs::data_dir()/brushcam/profiles`.
pub fn default_dir() -> Result<PathBuf, CalibrationError> {
    dirs::data_dir()
        .map(|d| d.join("brushcam").join("profiles"))
        .ok_or_else(|| profile_error(Path::new("~"), "this system has no user data directory"))
}

impl CalibrationProfile {
    /// Gathers a finished calibration, reading every feature and the light levels back.
    pub fn from_calibration(
        data: &CalibrationData,
        cam: &mut dyn CalibrationCamera,
        light: &mut dyn LightController,
    ) -> Result<Self, CalibrationError> {
        let missing = |what: &str| CalibrationError::Step {
            step: "save profile",
            message: format!("nothing to save yet: {what} missing"),
        };
        let (ff, stats) = data
            .flat
            .as_ref()
            .ok_or_else(|| missing("the flat field"))?;
        let mode = data.mode.clone().ok_or_else(|| missing("the video mode"))?;
        let id = match &data.identity {
            Some(i) => i.clone(),
            None => cam.identity()?,
        };
        let mut settings = BTreeMap::new();
        for f in Feature::ALL {
            let info = cam.feature_info(f)?;
            if !info.present || !info.readable {
                continue;
            }
            settings.insert(
                f.name().to_string(),
                FeatureValue {
                    raw: cam.get_raw(f).ok(),
                    absolute: info.absolute.and_then(|_| cam.get_absolute(f).ok()),
                    unit: info
                        .absolute
                        .map(|a| a.unit.symbol().to_string())
                        .unwrap_or_default(),
                    settable: info.modes.manual,
                },
            );
        }
        let light_id = light.identify()?;
        let levels = light.get()?;
        let applied = fold_white_balance(ff, mode.format, data.wb_software)?;
        let mut flat =
            FlatFieldProfile::new(mode.format, applied).map_err(CalibrationError::Imaging)?;
        if data.dark.is_none() {
            flat.dark_frame = crate::imaging::profile::DEFAULT_DARK_FRAME.to_string();
        }
        Ok(CalibrationProfile {
            created: humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string(),
            camera: CameraInfo {
                backend: id.backend,
                id: id.id,
                vendor: id.vendor,
                model: id.model,
                serial: id.serial,
                quirk_profile: data.camera_profile.clone(),
                width: mode.width,
                height: mode.height,
                pixel_format: mode.format.name().to_string(),
            },
            settings,
            lights: LightInfo {
                controller: format!(
                    "{} fw {}.{}.{}",
                    light_id.model(),
                    light_id.firmware[0],
                    light_id.firmware[1],
                    light_id.firmware[2]
                ),
                steps: light_id.steps,
                levels: levels
                    .iter()
                    .map(|(s, l)| (s.name().to_string(), l))
                    .collect(),
                searched_level: data.light_level,
            },
            white_balance: WhiteBalanceInfo {
                software: data.wb_software,
                camera_vr: data.wb_camera[0],
                camera_ub: data.wb_camera[1],
                residual: data.wb_residual,
            },
            exposure: data.exposure,
            statistics: Statistics {
                linearity: data.linearity.clone(),
                gain_raw: data.gain.map(|g| g.0),
                gain_db: data.gain.and_then(|g| g.1),
                snapshots: stats.snapshots,
                snapshots_used: stats.used,
                rejected: data
                    .flat_rejections
                    .iter()
                    .cloned()
                    .chain(stats.rejected.iter().map(|(i, r)| format!("#{i}: {r}")))
                    .collect(),
                channel_mean: stats.channel_mean,
                nonuniformity: stats.nonuniformity,
                gain_min: stats.gain_min,
                gain_max: stats.gain_max,
                residual_rms: stats.residual_rms,
                dark_frame: data.dark.is_some(),
            },
            flat,
            directional: data.directional.clone(),
        })
    }

    /// The gain map (and dark frame) the engine applies.
    pub fn flat_field(&self) -> &FlatField {
        &self.flat.flat_field
    }

    fn toml_path(path: &Path) -> PathBuf {
        if path.extension().is_some_and(|e| e == "toml") {
            path.to_path_buf()
        } else {
            path.join(PROFILE_FILE)
        }
    }

    /// The files a profile saved to `path` consists of: its TOML file, its gain map and (with a
    /// dark frame) its dark frame. A profile saved as `NAME.toml` names its images after it
    /// (`NAME.gains.png`, `NAME.dark.png`), so several profiles can share a folder; one saved
    /// into a folder has [`PROFILE_FILE`], `gains.png` and `dark.png`.
    pub fn files(path: &Path, dark: bool) -> Vec<PathBuf> {
        let toml_path = Self::toml_path(path);
        let dir = toml_path.parent().unwrap_or(Path::new(".")).to_path_buf();
        let (gains, dark_name) = Self::image_names(&toml_path);
        let mut files = vec![toml_path, dir.join(gains)];
        if dark {
            files.push(dir.join(dark_name));
        }
        files
    }

    fn image_names(toml_path: &Path) -> (String, String) {
        match toml_path.file_stem().and_then(|s| s.to_str()) {
            Some(stem) if toml_path.file_name() != Some(std::ffi::OsStr::new(PROFILE_FILE)) => {
                (format!("{stem}.gains.png"), format!("{stem}.dark.png"))
            }
            _ => (
                crate::imaging::profile::DEFAULT_GAIN_MAP.to_string(),
                crate::imaging::profile::DEFAULT_DARK_FRAME.to_string(),
            ),
        }
    }

    /// Writes the profile to `path` (a `.toml` file, images beside it, or a folder that gets
    /// [`PROFILE_FILE`]); see [`CalibrationProfile::files`]. Refuses to overwrite any existing
    /// profile or image.
    pub fn save(&self, path: &Path) -> Result<PathBuf, CalibrationError> {
        let toml_path = Self::toml_path(path);
        let mut taken = Self::files(path, self.flat.flat_field.dark().is_some());
        taken.extend(super::directional::files(&toml_path, &self.directional));
        if let Some(p) = taken.iter().find(|p| p.exists()) {
            return Err(CalibrationError::Exists { path: p.clone() });
        }
        let mut flat = self.flat.clone();
        (flat.gain_map, flat.dark_frame) = Self::image_names(&toml_path);
        let table = |v: &dyn erased::Ser| -> Result<toml::Value, CalibrationError> {
            v.to_value()
                .map_err(|e| profile_error(&toml_path, format!("cannot encode: {e}")))
        };
        let mut cal = toml::Table::new();
        cal.insert("created".into(), toml::Value::String(self.created.clone()));
        cal.insert(
            "tool".into(),
            toml::Value::String(format!("brushcam {}", env!("CARGO_PKG_VERSION"))),
        );
        flat.metadata
            .insert("calibration".into(), toml::Value::Table(cal));
        flat.metadata.insert("camera".into(), table(&self.camera)?);
        flat.metadata
            .insert("settings".into(), table(&self.settings)?);
        flat.metadata.insert("lights".into(), table(&self.lights)?);
        flat.metadata
            .insert("white_balance".into(), table(&self.white_balance)?);
        if let Some(e) = &self.exposure {
            flat.metadata.insert("exposure".into(), table(e)?);
        }
        flat.metadata
            .insert("statistics".into(), table(&self.statistics)?);
        if !self.directional.is_empty() {
            // The images first: a profile never names files that are not there.
            let t = super::directional::save(&toml_path, &self.directional)?;
            flat.metadata.insert(super::directional::TABLE.into(), t);
        }
        let written = flat.save(&toml_path).map_err(CalibrationError::Imaging)?;
        tracing::info!(path = %written.display(), "calibration profile saved");
        Ok(written)
    }

    /// Saves into a new folder under `dir` named after the camera and the time.
    pub fn save_new(&self, dir: &Path) -> Result<PathBuf, CalibrationError> {
        let stamp: String = self
            .created
            .chars()
            .filter(|c| c.is_ascii_alphanumeric())
            .collect();
        let model: String = self
            .camera
            .model
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
            .collect();
        let base = format!("{}-{stamp}", model.to_ascii_lowercase());
        let mut k = 1;
        loop {
            let name = if k == 1 {
                base.clone()
            } else {
                format!("{base}-{k}")
            };
            let candidate = dir.join(name);
            if !candidate.exists() {
                return self.save(&candidate);
            }
            k += 1;
        }
    }

    /// Loads a profile from its TOML file or its folder.
    pub fn load(path: &Path) -> Result<Self, CalibrationError> {
        let toml_path = if path.is_dir() {
            path.join(PROFILE_FILE)
        } else {
            path.to_path_buf()
        };
        let flat = FlatFieldProfile::load(&toml_path).map_err(CalibrationError::Imaging)?;
        fn get<T: serde::de::DeserializeOwned>(
            flat: &FlatFieldProfile,
            path: &Path,
            name: &str,
        ) -> Result<Option<T>, CalibrationError> {
            match flat.metadata.get(name) {
                None => Ok(None),
                Some(v) => v
                    .clone()
                    .try_into()
                    .map(Some)
                    .map_err(|e| profile_error(path, format!("[{name}]: {e}"))),
            }
        }
        let need = |name: &str| profile_error(&toml_path, format!("no [{name}] table"));
        let created = flat
            .metadata
            .get("calibration")
            .and_then(|c| c.get("created"))
            .and_then(|c| c.as_str())
            .ok_or_else(|| need("calibration"))?
            .to_string();
        let camera: CameraInfo = get(&flat, &toml_path, "camera")?.ok_or_else(|| need("camera"))?;
        let directional = super::directional::load(
            flat.metadata.get(super::directional::TABLE),
            &toml_path,
            camera.width,
            camera.height,
        )?;
        Ok(CalibrationProfile {
            created,
            camera,
            settings: get(&flat, &toml_path, "settings")?.unwrap_or_default(),
            lights: get(&flat, &toml_path, "lights")?.ok_or_else(|| need("lights"))?,
            white_balance: get(&flat, &toml_path, "white_balance")?
                .ok_or_else(|| need("white_balance"))?,
            exposure: get(&flat, &toml_path, "exposure")?,
            statistics: get(&flat, &toml_path, "statistics")?.ok_or_else(|| need("statistics"))?,
            flat,
            directional,
        })
    }

    /// Profiles in `dir`: its `*/calibration.toml` and its `*.toml` files that are calibrations,
    /// sorted by path. Unreadable entries are skipped with a warning.
    pub fn list(dir: &Path) -> Result<Vec<ProfileSummary>, CalibrationError> {
        let entries = std::fs::read_dir(dir)
            .map_err(|e| profile_error(dir, format!("cannot list profiles: {e}")))?;
        let mut out = Vec::new();
        for entry in entries.flatten() {
            let p = entry.path();
            let candidate = if p.is_dir() {
                p.join(PROFILE_FILE)
            } else if p.extension().is_some_and(|e| e == "toml") {
                p.clone()
            } else {
                continue;
            };
            if !candidate.is_file() {
                continue;
            }
            match Self::load(&candidate) {
                Ok(prof) => out.push(ProfileSummary {
                    path: candidate,
                    created: prof.created,
                    camera: format!("{} {}", prof.camera.vendor, prof.camera.model),
                    size: (prof.camera.width, prof.camera.height),
                }),
                Err(e) => tracing::warn!("skipping {}: {e}", candidate.display()),
            }
        }
        out.sort_by(|a, b| a.path.cmp(&b.path));
        Ok(out)
    }

    /// The profile's camera settings (every settable feature's raw value, in manual mode) and
    /// light levels as a settings preset named `name`.
    pub fn preset(&self, name: impl Into<String>) -> DevicePreset {
        let features = self
            .settings
            .iter()
            .filter(|(n, v)| v.settable && v.raw.is_some() && Feature::from_name(n).is_some())
            .map(|(n, v)| {
                (
                    n.clone(),
                    PresetFeature {
                        raw: v.raw,
                        absolute: v.absolute,
                        mode: "manual".into(),
                    },
                )
            })
            .collect();
        let mut levels = SegmentLevels::OFF;
        for s in Segment::ALL {
            levels[s] = self.lights.levels.get(s.name()).copied().unwrap_or(0);
        }
        DevicePreset {
            name: name.into(),
            features,
            light: Some(levels),
        }
    }

    /// Puts the camera and lights back as they were calibrated: shutter, gain, white balance,
    /// gamma and every other settable feature the profile recorded, and every segment's level,
    /// each judged by the devices' read-back. Returns what was applied and what the camera or
    /// controller refused; nothing is fatal. The caller hands [`CalibrationProfile::flat_field`]
    /// to the engine.
    pub fn apply(
        &self,
        cam: &mut dyn PresetCamera,
        light: &mut dyn LightController,
    ) -> ApplyReport {
        self.preset("calibration profile").apply(cam, Some(light))
    }
}

/// Marks `profile` as the active one in `dir` (the engine and console apply it).
pub fn set_active(dir: &Path, profile: &Path) -> Result<(), CalibrationError> {
    std::fs::create_dir_all(dir).map_err(|e| profile_error(dir, e.to_string()))?;
    let marker = dir.join(ACTIVE_FILE);
    std::fs::write(&marker, format!("{}\n", profile.display()))
        .map_err(|e| profile_error(&marker, e.to_string()))
}

/// The active profile of `dir`, if one is marked and still exists.
pub fn active(dir: &Path) -> Option<PathBuf> {
    let text = std::fs::read_to_string(dir.join(ACTIVE_FILE)).ok()?;
    let p = PathBuf::from(text.trim());
    p.exists().then_some(p)
}

/// Serialisation to a TOML value through a trait object, so the save code can treat the tables
/// alike.
mod erased {
    pub trait Ser {
        fn to_value(&self) -> Result<toml::Value, toml::ser::Error>;
    }
    impl<T: serde::Serialize> Ser for T {
        fn to_value(&self) -> Result<toml::Value, toml::ser::Error> {
            toml::Value::try_from(self)
        }
    }
}
