//! Saving the operator's work to a session folder: `mosaic.png` (with its physical resolution as
//! DPI), `poses.csv` (one row per processed frame) and `settings.toml` (camera features, light
//! levels, scanner geometry and the engine configuration in force). While mosaicking, the same
//! folder holds the crash-safe scan session ([`crate::session`]: journal, tile checkpoints) the
//! engine thread keeps; a save writes beside it and finishes it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::SystemTime;

use serde::Serialize;

use crate::geometry::Pose;
use crate::mosaic::{Canvas, EngineConfig, TrackStatus};

use super::ConsoleError;

/// One camera feature as saved.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FeatureSetting {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub raw: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub absolute: Option<f64>,
    #[serde(skip_serializing_if = "String::is_empty")]
    pub unit: String,
    pub mode: String,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CameraSettings {
    pub identity: String,
    pub profile: String,
    pub mode: String,
    pub features: BTreeMap<String, FeatureSetting>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LightSettings {
    pub controller: String,
    /// Segment name -> level (0..steps-1).
    pub levels: BTreeMap<String, u8>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScannerSettings {
    pub px_per_mm: f64,
    pub dpi: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub exposure_s: Option<f64>,
    /// Eq. 22 hand-speed limit at that exposure.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_speed_mm_s: Option<f64>,
}

/// Everything in force when the session was saved.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SessionSettings {
    pub saved: String,
    pub devices: String,
    /// The calibration profile or settings preset in force (`None`: the operator's own).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub profile: Option<String>,
    pub scanner: ScannerSettings,
    pub camera: CameraSettings,
    pub light: LightSettings,
    pub engine: EngineConfig,
}

/// What a save wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct SavedSession {
    pub dir: PathBuf,
    pub mosaic: PathBuf,
    pub poses: PathBuf,
    pub settings: PathBuf,
    /// Mosaic size in pixels.
    pub size: (u32, u32),
    pub frames: usize,
}

/// Creates and returns the first `STEM-N/` (N = 1, 2, ...) not yet in `root` (creating `root`
/// too): a folder of its own for each saved measurement (linearity, relief sets), never one
/// that already holds something.
pub fn create_numbered_dir(root: &Path, stem: &str) -> std::io::Result<PathBuf> {
    std::fs::create_dir_all(root)?;
    for n in 1..100_000u32 {
        let dir = root.join(format!("{stem}-{n}"));
        match std::fs::create_dir(&dir) {
            Ok(()) => return Ok(dir),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e),
        }
    }
    Err(std::io::Error::other(format!(
        "{}: no free {stem}-N folder name",
        root.display()
    )))
}

/// The default sessions folder: `<data dir>/brushcam/sessions`.
pub fn default_sessions_dir() -> PathBuf {
    dirs::data_dir()
        .unwrap_or_else(|| PathBuf::from("."))
        .join("brushcam")
        .join("sessions")
}

/// A new, empty session folder under `root`, named by the UTC time (`2024-05-01T12-30-05Z`),
/// with a `-2`, `-3`... suffix when two saves share a second.
pub fn new_session_dir(root: &Path, now: SystemTime) -> Result<PathBuf, ConsoleError> {
    crate::session::new_session_dir(root, now).map_err(|e| match e {
        crate::session::SessionError::Io { path, message } => ConsoleError::Io { path, message },
        other => ConsoleError::Io {
            path: root.to_path_buf(),
            message: other.to_string(),
        },
    })
}

/// Writes the pose CSV: `frame,sequence,x,y,theta,status` (pixels, radians, `ok`/`weak`/`lost`),
/// through the one scan-log writer ([`crate::sequence::pose_csv::write_scan`]).
pub fn write_poses_csv(
    path: &Path,
    poses: &[(u64, Pose, TrackStatus)],
) -> Result<(), ConsoleError> {
    let rows = poses
        .iter()
        .map(|&(seq, p, status)| (seq, p, crate::session::status_word(status)));
    crate::sequence::pose_csv::write_scan(path, rows).map_err(|e| match e {
        crate::sequence::SequenceError::Io { path, source } => ConsoleError::io(&path, source),
        other => ConsoleError::Io {
            path: path.to_path_buf(),
            message: other.to_string(),
        },
    })
}

/// Writes through [`crate::fsio`] (temporary beside it, fsync, rename), so a crash never leaves
/// half a file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ConsoleError> {
    crate::fsio::write_atomic(path, bytes).map_err(|e| ConsoleError::io(&e.path, e.source))
}

/// Saves a session into a new folder under `root`.
pub fn save_session(
    root: &Path,
    canvas: &Canvas,
    poses: &[(u64, Pose, TrackStatus)],
    settings: &SessionSettings,
) -> Result<SavedSession, ConsoleError> {
    let dir = new_session_dir(root, SystemTime::now())?;
    save_session_into(&dir, canvas, poses, settings)
}

/// Saves a session into `dir`, which exists: the folder of the crash-safe scan session the
/// mosaic came from (its journal and tiles stay beside the saved files), or a new one.
pub fn save_session_into(
    dir: &Path,
    canvas: &Canvas,
    poses: &[(u64, Pose, TrackStatus)],
    settings: &SessionSettings,
) -> Result<SavedSession, ConsoleError> {
    let dir = dir.to_path_buf();
    let mosaic = dir.join("mosaic.png");
    let size = crate::output::save_mosaic(canvas, &mosaic, Some(settings.scanner.px_per_mm))
        .map_err(ConsoleError::Output)?;
    let poses_path = dir.join("poses.csv");
    write_poses_csv(&poses_path, poses)?;
    let settings_path = dir.join("settings.toml");
    let text = toml::to_string_pretty(settings).map_err(|e| ConsoleError::Settings {
        message: e.to_string(),
    })?;
    write_atomic(&settings_path, text.as_bytes())?;
    tracing::info!(dir = %dir.display(), "session saved");
    Ok(SavedSession {
        dir,
        mosaic,
        poses: poses_path,
        settings: settings_path,
        size,
        frames: poses.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn session_dirs_are_unique_and_named_by_time() {
        let root = tempfile::tempdir().unwrap();
        let t = SystemTime::UNIX_EPOCH + std::time::Duration::from_secs(1_700_000_000);
        let a = new_session_dir(root.path(), t).unwrap();
        let b = new_session_dir(root.path(), t).unwrap();
        assert_eq!(a.file_name().unwrap(), "2023-11-14T22-13-20Z");
        assert_eq!(b.file_name().unwrap(), "2023-11-14T22-13-20Z-2");
    }

    #[test]
    fn poses_csv_rows() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("poses.csv");
        write_poses_csv(
            &p,
            &[
                (0, Pose::ORIGIN, TrackStatus::Ok),
                (2, Pose::new(1.5, -2.25, 0.01), TrackStatus::Weak),
            ],
        )
        .unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "frame,sequence,x,y,theta,status");
        assert_eq!(lines[2], "1,2,1.5000,-2.2500,0.010000,weak");
        assert!(!dir.path().join("poses.partial").exists());
    }
}
