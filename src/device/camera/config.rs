//! The `[camera]` table of a device configuration file (`configs/devices/*.toml`). Only this
//! table is parsed here (other tables belong to other devices); unknown keys inside it are errors
//! that name the file and line.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::error::CameraError;
use super::open::CameraSpec;
use super::profile::toml_error;

/// The camera settings of a device configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraConfig {
    /// Which camera (`mock:fo323c`, `v4l:/dev/video0`, `aravis:ADDRESS`, `iidc:GUID`).
    pub camera: CameraSpec,
    /// Folder of quirk profiles, relative to the configuration file.
    pub profiles: PathBuf,
    /// Frames buffered for a slow engine before the oldest is dropped.
    pub queue: usize,
    /// Seed of the simulated camera's surface and noise.
    pub seed: u64,
}

/// Most frames a `[camera]` table may buffer for a slow engine (`queue`): a few seconds of video
/// at full size; more only hides a stalled engine behind memory.
pub const MAX_QUEUE: usize = 256;

#[derive(Deserialize)]
struct File {
    camera: Option<Table>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Table {
    camera: String,
    #[serde(default = "default_profiles")]
    profiles: String,
    #[serde(default = "default_queue")]
    queue: usize,
    #[serde(default = "default_seed")]
    seed: u64,
}

fn default_profiles() -> String {
    "../cameras".into()
}
fn default_queue() -> usize {
    4
}
fn default_seed() -> u64 {
    1
}

impl CameraConfig {
    /// Reads the `[camera]` table of `path`; `None` when the file has none.
    pub fn load(path: &Path) -> Result<Option<Self>, CameraError> {
        let text = std::fs::read_to_string(path).map_err(|e| CameraError::Config {
            path: path.display().to_string(),
            line: 0,
            message: format!("cannot read: {e}"),
        })?;
        Self::parse(path, &text)
    }

    pub fn parse(path: &Path, text: &str) -> Result<Option<Self>, CameraError> {
        let file: File = toml::from_str(text).map_err(|e| toml_error(path, text, &e))?;
        let Some(t) = file.camera else {
            return Ok(None);
        };
        let camera = CameraSpec::parse(&t.camera).map_err(|e| CameraError::Config {
            path: path.display().to_string(),
            line: text
                .lines()
                .position(|l| l.trim_start().starts_with("camera ="))
                .map_or(1, |i| i + 1),
            message: e.to_string(),
        })?;
        if t.queue > MAX_QUEUE {
            return Err(CameraError::Config {
                path: path.display().to_string(),
                line: text
                    .lines()
                    .position(|l| l.trim_start().starts_with("queue"))
                    .map_or(1, |i| i + 1),
                message: format!("[camera] queue = {}: expected at most {MAX_QUEUE}", t.queue),
            });
        }
        let base = path.parent().unwrap_or(Path::new("."));
        Ok(Some(CameraConfig {
            camera,
            profiles: base.join(t.profiles),
            queue: t.queue.max(1),
            seed: t.seed,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_only_the_camera_table() {
        let text = "[light]\nport = \"mock\"\nwhatever = 1\n\n[camera]\ncamera = \"mock:webcam\"\nqueue = 8\n";
        let c = CameraConfig::parse(Path::new("configs/devices/x.toml"), text)
            .unwrap()
            .unwrap();
        assert_eq!(
            c.camera,
            CameraSpec::Mock {
                model: "webcam".into()
            }
        );
        assert_eq!(c.queue, 8);
        assert_eq!(c.profiles, Path::new("configs/devices/../cameras"));
        assert!(
            CameraConfig::parse(Path::new("a.toml"), "[light]\nport = 1\n")
                .unwrap()
                .is_none()
        );
    }

    #[test]
    fn unknown_keys_name_file_and_line() {
        let text = "[light]\nport = \"mock\"\n\n[camera]\ncamera = \"mock\"\nshutter = 3\n";
        let err = CameraConfig::parse(Path::new("dev.toml"), text).unwrap_err();
        let msg = err.to_string();
        assert!(msg.starts_with("dev.toml:"), "{msg}");
        assert!(msg.contains("shutter"), "{msg}");
        let bad = "[camera]\ncamera = \"firewire:1\"\n";
        let msg = CameraConfig::parse(Path::new("d.toml"), bad)
            .unwrap_err()
            .to_string();
        assert!(msg.starts_with("d.toml:2:"), "{msg}");
    }

    #[test]
    fn the_shipped_mock_configuration_parses() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/devices/mock.toml");
        let c = CameraConfig::load(&path)
            .unwrap()
            .expect("mock.toml has a [camera] table");
        assert!(matches!(c.camera, CameraSpec::Mock { .. }));
        assert!(c.profiles.join("foculus-fo323c.toml").is_file());
    }
}
