//! Camera quirk profiles: data files in `configs/cameras/` that correct what a camera claims about
//! its features, mark features whose set calls must be verified by reading the value back, and set
//! per-call timeouts (thesis sec. 5.2.1: cameras lie about their features).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::Deserialize;

use super::error::CameraError;
use super::feature::{Feature, FeatureInfo};
use super::traits::CameraIdentity;

/// Per-call timeouts of a camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timeouts {
    /// Any feature or control call without a feature-specific timeout.
    pub call: Duration,
    /// Waiting for one frame while streaming.
    pub frame: Duration,
    /// Opening (and reopening) the device.
    pub open: Duration,
}

impl Default for Timeouts {
    fn default() -> Self {
        Timeouts {
            call: Duration::from_millis(1000),
            frame: Duration::from_millis(1000),
            open: Duration::from_millis(5000),
        }
    }
}

/// Corrections for one feature.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FeatureQuirk {
    /// Why: the observed misbehaviour, shown in `camera features`.
    pub note: String,
    pub present: Option<bool>,
    pub readable: Option<bool>,
    pub manual: Option<bool>,
    pub auto: Option<bool>,
    pub one_push: Option<bool>,
    pub raw_min: Option<u32>,
    pub raw_max: Option<u32>,
    /// Judge a set call by reading the value back, not by what the call returned.
    pub verify_readback: bool,
    pub timeout: Option<Duration>,
}

impl FeatureQuirk {
    /// Applies the overrides to what the camera claims.
    pub fn apply(&self, mut info: FeatureInfo) -> FeatureInfo {
        if let Some(v) = self.present {
            info.present = v;
        }
        if let Some(v) = self.readable {
            info.readable = v;
        }
        if let Some(v) = self.manual {
            info.modes.manual = v;
        }
        if let Some(v) = self.auto {
            info.modes.auto = v;
        }
        if let Some(v) = self.one_push {
            info.modes.one_push = v;
        }
        if let Some(v) = self.raw_min {
            info.raw_min = v;
        }
        if let Some(v) = self.raw_max {
            info.raw_max = v;
        }
        info
    }

    /// Short text of what this quirk changes, for tables.
    pub fn summary(&self) -> String {
        let mut parts = Vec::new();
        let flag = |name: &str, v: Option<bool>, parts: &mut Vec<String>| {
            if let Some(v) = v {
                parts.push(format!("{}{name}", if v { "+" } else { "-" }));
            }
        };
        flag("present", self.present, &mut parts);
        flag("readable", self.readable, &mut parts);
        flag("manual", self.manual, &mut parts);
        flag("auto", self.auto, &mut parts);
        flag("one_push", self.one_push, &mut parts);
        if let Some(v) = self.raw_min {
            parts.push(format!("min={v}"));
        }
        if let Some(v) = self.raw_max {
            parts.push(format!("max={v}"));
        }
        if self.verify_readback {
            parts.push("verify".to_string());
        }
        if let Some(t) = self.timeout {
            parts.push(format!("timeout={}ms", t.as_millis()));
        }
        parts.join(" ")
    }
}

/// A camera's quirk profile.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CameraProfile {
    /// Where it was loaded from (empty for the built-in neutral profile).
    pub path: Option<PathBuf>,
    /// Case-insensitive substrings the camera's vendor and model must contain; `None` matches any.
    pub vendor: Option<String>,
    pub model: Option<String>,
    pub description: String,
    pub timeouts: Timeouts,
    pub features: BTreeMap<Feature, FeatureQuirk>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ProfileFile {
    #[serde(rename = "match")]
    matches: MatchTable,
    #[serde(default)]
    description: String,
    #[serde(default)]
    timeouts: TimeoutsTable,
    #[serde(default)]
    features: BTreeMap<String, FeatureTable>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MatchTable {
    vendor: Option<String>,
    model: Option<String>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct TimeoutsTable {
    call_ms: Option<u64>,
    frame_ms: Option<u64>,
    open_ms: Option<u64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FeatureTable {
    #[serde(default)]
    note: String,
    present: Option<bool>,
    readable: Option<bool>,
    manual: Option<bool>,
    auto: Option<bool>,
    one_push: Option<bool>,
    raw_min: Option<u32>,
    raw_max: Option<u32>,
    #[serde(default)]
    verify_readback: bool,
    timeout_ms: Option<u64>,
}

/// 1-based line of a byte offset.
pub(crate) fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

/// Converts a toml error to a file:line error.
pub(crate) fn toml_error(path: &Path, text: &str, e: &toml::de::Error) -> CameraError {
    let line = e.span().map(|s| line_of(text, s.start)).unwrap_or(1);
    CameraError::Config {
        path: path.display().to_string(),
        line,
        message: e.message().to_string(),
    }
}

impl CameraProfile {
    /// The built-in profile: believe the camera, default timeouts.
    pub fn neutral() -> Self {
        CameraProfile {
            description: "built-in neutral profile".to_string(),
            ..CameraProfile::default()
        }
    }

    pub fn load(path: &Path) -> Result<Self, CameraError> {
        let text = std::fs::read_to_string(path).map_err(|e| CameraError::Config {
            path: path.display().to_string(),
            line: 0,
            message: format!("cannot read: {e}"),
        })?;
        Self::parse(path, &text)
    }

    /// Parses profile text; `path` names it in errors.
    pub fn parse(path: &Path, text: &str) -> Result<Self, CameraError> {
        let file: ProfileFile = toml::from_str(text).map_err(|e| toml_error(path, text, &e))?;
        let ms = |v: Option<u64>, d: Duration| v.map(Duration::from_millis).unwrap_or(d);
        let def = Timeouts::default();
        let timeouts = Timeouts {
            call: ms(file.timeouts.call_ms, def.call),
            frame: ms(file.timeouts.frame_ms, def.frame),
            open: ms(file.timeouts.open_ms, def.open),
        };
        let mut features = BTreeMap::new();
        for (name, t) in file.features {
            let Some(list) = Feature::expand_name(&name) else {
                let header = format!("[features.{name}]");
                let line = text
                    .find(&header)
                    .or_else(|| text.find(&name))
                    .map(|o| line_of(text, o))
                    .unwrap_or(1);
                return Err(CameraError::Config {
                    path: path.display().to_string(),
                    line,
                    message: format!("unknown feature `{name}`"),
                });
            };
            let quirk = FeatureQuirk {
                note: t.note,
                present: t.present,
                readable: t.readable,
                manual: t.manual,
                auto: t.auto,
                one_push: t.one_push,
                raw_min: t.raw_min,
                raw_max: t.raw_max,
                verify_readback: t.verify_readback,
                timeout: t.timeout_ms.map(Duration::from_millis),
            };
            for f in list {
                features.insert(f, quirk.clone());
            }
        }
        Ok(CameraProfile {
            path: Some(path.to_path_buf()),
            vendor: file.matches.vendor,
            model: file.matches.model,
            description: file.description,
            timeouts,
            features,
        })
    }

    /// How specifically this profile matches a camera: `None` if it does not, else the length of
    /// the matched vendor and model strings (longer is more specific).
    pub fn match_score(&self, id: &CameraIdentity) -> Option<usize> {
        let contains = |hay: &str, needle: &Option<String>| -> Option<usize> {
            match needle {
                None => Some(0),
                Some(n) if hay.to_lowercase().contains(&n.to_lowercase()) => Some(n.len()),
                Some(_) => None,
            }
        };
        Some(contains(&id.vendor, &self.vendor)? + contains(&id.model, &self.model)?)
    }

    /// The camera's claim corrected by this profile.
    pub fn apply(&self, feature: Feature, claimed: FeatureInfo) -> FeatureInfo {
        match self.features.get(&feature) {
            Some(q) => q.apply(claimed),
            None => claimed,
        }
    }

    pub fn quirk(&self, feature: Feature) -> Option<&FeatureQuirk> {
        self.features.get(&feature)
    }

    pub fn verify_readback(&self, feature: Feature) -> bool {
        self.quirk(feature).is_some_and(|q| q.verify_readback)
    }

    /// Timeout of a call on `feature`.
    pub fn feature_timeout(&self, feature: Feature) -> Duration {
        self.quirk(feature)
            .and_then(|q| q.timeout)
            .unwrap_or(self.timeouts.call)
    }

    pub fn name(&self) -> String {
        match &self.path {
            Some(p) => p.display().to_string(),
            None => "neutral".to_string(),
        }
    }
}

/// All profiles of a folder, for choosing by vendor and model.
#[derive(Debug, Clone, Default)]
pub struct ProfileLibrary {
    pub profiles: Vec<CameraProfile>,
}

impl ProfileLibrary {
    /// Loads every `*.toml` in `dir` (sorted by name, so ties resolve the same way every time).
    pub fn load_dir(dir: &Path) -> Result<Self, CameraError> {
        let rd = std::fs::read_dir(dir).map_err(|e| CameraError::Config {
            path: dir.display().to_string(),
            line: 0,
            message: format!("cannot read profile folder: {e}"),
        })?;
        let mut paths: Vec<PathBuf> = rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .collect();
        paths.sort();
        let profiles = paths
            .iter()
            .map(|p| CameraProfile::load(p))
            .collect::<Result<_, _>>()?;
        Ok(ProfileLibrary { profiles })
    }

    /// The most specific matching profile, or the neutral one.
    pub fn find(&self, id: &CameraIdentity) -> CameraProfile {
        let mut best: Option<(usize, &CameraProfile)> = None;
        for p in &self.profiles {
            if let Some(s) = p.match_score(id) {
                let better = match best {
                    None => true,
                    Some((b, _)) => s > b,
                };
                if better {
                    best = Some((s, p));
                }
            }
        }
        best.map(|(_, p)| p.clone())
            .unwrap_or_else(CameraProfile::neutral)
    }
}
