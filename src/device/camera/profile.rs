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
    call_ms: Option<toml::Spanned<u64>>,
    frame_ms: Option<toml::Spanned<u64>>,
    open_ms: Option<toml::Spanned<u64>>,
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
    timeout_ms: Option<toml::Spanned<u64>>,
}

/// Longest timeout a quirk profile may set for a call, a frame or an open (`*_ms` keys): the
/// slowest real stall seen (the FO323C's gamma, about 4 s) with a wide margin; a larger value
/// is a typo that would freeze the console on a silent camera.
pub const MAX_TIMEOUT_MS: u64 = 60_000;

/// A timeout key's value, checked against 1..=[`MAX_TIMEOUT_MS`]; errors name the file, line,
/// table, key, value and bound.
fn bounded_ms(
    path: &Path,
    text: &str,
    table: &str,
    key: &str,
    v: Option<toml::Spanned<u64>>,
) -> Result<Option<Duration>, CameraError> {
    let Some(v) = v else {
        return Ok(None);
    };
    let line = line_of(text, v.span().start);
    let ms = v.into_inner();
    if ms == 0 || ms > MAX_TIMEOUT_MS {
        return Err(CameraError::Config {
            path: path.display().to_string(),
            line,
            message: format!("[{table}] {key} = {ms}: expected 1 to {MAX_TIMEOUT_MS} (ms)"),
        });
    }
    Ok(Some(Duration::from_millis(ms)))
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
        let def = Timeouts::default();
        let t = file.timeouts;
        let ms = |key: &str, v| bounded_ms(path, text, "timeouts", key, v);
        let timeouts = Timeouts {
            call: ms("call_ms", t.call_ms)?.unwrap_or(def.call),
            frame: ms("frame_ms", t.frame_ms)?.unwrap_or(def.frame),
            open: ms("open_ms", t.open_ms)?.unwrap_or(def.open),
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
            let timeout = bounded_ms(
                path,
                text,
                &format!("features.{name}"),
                "timeout_ms",
                t.timeout_ms,
            )?;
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
                timeout,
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

/// The profiles shipped in `configs/cameras/`, compiled in: the last folder of the search path,
/// so that an installed binary run from any folder still applies the FO323C's corrections.
const SHIPPED: &[(&str, &str)] = &[
    (
        "foculus-fo323c.toml",
        include_str!("../../../configs/cameras/foculus-fo323c.toml"),
    ),
    (
        "mock.toml",
        include_str!("../../../configs/cameras/mock.toml"),
    ),
];

/// The folders quirk profiles are looked for in, first first: `explicit` (`--profiles DIR`, a
/// device file's `[camera] profiles`), the user's `$XDG_CONFIG_HOME/brushcam/cameras` (the
/// platform's config folder), and the `configs/cameras` of an installation or checkout found
/// from the executable (beside it, or up to three folders above it, or `../share/brushcam/
/// cameras`). The compiled-in copies of the shipped profiles come after all of them.
pub fn search_path(explicit: Option<&Path>) -> Vec<PathBuf> {
    let mut dirs = Vec::new();
    if let Some(d) = explicit {
        dirs.push(d.to_path_buf());
    }
    if let Some(c) = dirs::config_dir() {
        dirs.push(c.join("brushcam").join("cameras"));
    }
    if let Some(exe_dir) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(Path::to_path_buf))
    {
        dirs.push(exe_dir.join("../share/brushcam/cameras"));
        for up in exe_dir.ancestors().take(4) {
            let d = up.join("configs").join("cameras");
            if d.is_dir() {
                dirs.push(d);
                break;
            }
        }
    }
    dirs
}

/// All profiles of a folder (or of a search path), for choosing by vendor and model.
#[derive(Debug, Clone, Default)]
pub struct ProfileLibrary {
    pub profiles: Vec<CameraProfile>,
    /// Where the profiles were looked for, for the warning when none matches.
    pub searched: Vec<String>,
}

impl ProfileLibrary {
    /// Loads every `*.toml` in `dir` (sorted by name, so ties resolve the same way every time).
    pub fn load_dir(dir: &Path) -> Result<Self, CameraError> {
        let paths = Self::profile_files(dir)?;
        let profiles = paths
            .iter()
            .map(|p| CameraProfile::load(p))
            .collect::<Result<_, _>>()?;
        Ok(ProfileLibrary {
            profiles,
            searched: vec![dir.display().to_string()],
        })
    }

    fn profile_files(dir: &Path) -> Result<Vec<PathBuf>, CameraError> {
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
        Ok(paths)
    }

    /// The compiled-in copies of the shipped profiles.
    pub fn builtin() -> Self {
        let mut lib = ProfileLibrary {
            profiles: Vec::new(),
            searched: vec!["the built-in profiles".into()],
        };
        for (name, text) in SHIPPED {
            let path = PathBuf::from(format!("built-in:{name}"));
            match CameraProfile::parse(&path, text) {
                Ok(p) => lib.profiles.push(p),
                // A shipped profile is tested (see the tests below); never fail an open over it.
                Err(e) => tracing::error!("{e}"),
            }
        }
        lib
    }

    /// The profiles of every folder of [`search_path`]`(explicit)` that exists, then the
    /// compiled-in ones. A file in an earlier folder hides one of the same name in a later
    /// folder (so a user's `foculus-fo323c.toml` replaces the shipped one); among the rest the
    /// most specific match wins ([`ProfileLibrary::find`]). An `explicit` folder that does not
    /// exist is an error: the operator named it.
    pub fn search(explicit: Option<&Path>) -> Result<Self, CameraError> {
        if let Some(d) = explicit {
            if !d.is_dir() {
                return Err(CameraError::Config {
                    path: d.display().to_string(),
                    line: 0,
                    message: "no such profile folder".into(),
                });
            }
        }
        Self::search_dirs(&search_path(explicit))
    }

    /// [`ProfileLibrary::search`] over the given folders (missing ones are skipped).
    pub fn search_dirs(dirs: &[PathBuf]) -> Result<Self, CameraError> {
        let mut lib = ProfileLibrary::default();
        let mut names = std::collections::BTreeSet::new();
        for d in dirs.iter().filter(|d| d.is_dir()) {
            lib.searched.push(d.display().to_string());
            for p in Self::profile_files(d)? {
                let name = p.file_name().map(|n| n.to_os_string()).unwrap_or_default();
                if names.insert(name) {
                    lib.profiles.push(CameraProfile::load(&p)?);
                }
            }
        }
        let builtin = Self::builtin();
        lib.searched.extend(builtin.searched);
        for (p, (name, _)) in builtin.profiles.into_iter().zip(SHIPPED) {
            if names.insert((*name).into()) {
                lib.profiles.push(p);
            }
        }
        Ok(lib)
    }

    /// The most specific matching profile, or the neutral one (with a warning naming the
    /// camera: its quirks, if it has any, are not being corrected).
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
        match best {
            Some((_, p)) => p.clone(),
            None => {
                tracing::warn!(
                    "no quirk profile matches camera {id} (searched {}): believing everything \
                     it claims",
                    self.searched.join(", ")
                );
                CameraProfile::neutral()
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fo323c() -> CameraIdentity {
        CameraIdentity {
            backend: "iidc".into(),
            id: "1".into(),
            vendor: "New Electric Technology".into(),
            model: "FO323C".into(),
            serial: "1".into(),
        }
    }

    #[test]
    fn the_compiled_in_profiles_parse_and_match_the_fo323c() {
        let lib = ProfileLibrary::builtin();
        assert_eq!(lib.profiles.len(), SHIPPED.len());
        let p = lib.find(&fo323c());
        assert_eq!(p.name(), "built-in:foculus-fo323c.toml");
        assert!(p.verify_readback(Feature::Gamma));
    }

    #[test]
    fn an_earlier_folder_hides_a_profile_of_the_same_name_and_builtins_fill_in() {
        let dir = tempfile::tempdir().unwrap();
        let mine = "description = \"mine\"\n[match]\nmodel = \"FO323C\"\n";
        std::fs::write(dir.path().join("foculus-fo323c.toml"), mine).unwrap();
        let lib = ProfileLibrary::search_dirs(&[dir.path().to_path_buf()]).unwrap();
        assert_eq!(lib.find(&fo323c()).description, "mine");
        // mock.toml comes from the compiled-in copies.
        assert!(lib
            .profiles
            .iter()
            .any(|p| p.name() == "built-in:mock.toml"));
        // Without it the shipped one applies, from any folder.
        let empty = tempfile::tempdir().unwrap();
        let lib = ProfileLibrary::search_dirs(&[empty.path().to_path_buf()]).unwrap();
        assert!(lib.find(&fo323c()).verify_readback(Feature::Gamma));
    }

    #[test]
    fn a_named_folder_that_does_not_exist_is_an_error() {
        let e = ProfileLibrary::search(Some(Path::new("/no/such/profiles"))).unwrap_err();
        assert!(
            e.to_string().contains("/no/such/profiles") && e.to_string().contains("no such"),
            "{e}"
        );
    }

    #[test]
    fn timeouts_are_bounded_naming_file_line_table_key_value_and_bound() {
        let text = "[match]\nmodel = \"X\"\n[timeouts]\ncall_ms = 3600000\n";
        let e = CameraProfile::parse(Path::new("x.toml"), text).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("x.toml:4"), "{msg}");
        assert!(
            msg.contains("[timeouts] call_ms = 3600000: expected 1 to 60000 (ms)"),
            "{msg}"
        );
        let text = "[match]\nmodel = \"X\"\n[features.gamma]\ntimeout_ms = 0\n";
        let msg = CameraProfile::parse(Path::new("x.toml"), text)
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("x.toml:4") && msg.contains("[features.gamma] timeout_ms = 0"),
            "{msg}"
        );
    }
}
