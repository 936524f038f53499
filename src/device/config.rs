//! A device configuration file (`configs/devices/*.toml`) as a whole: its `[light]` and
//! `[camera]` tables, each parsed by its own device module, and the real camera it names opened
//! with the table's quirk profiles and queue length. Errors name the file and the table. The
//! console and the script runner both start their rigs from here.

use std::path::{Path, PathBuf};

use super::camera::config::CameraConfig;
use super::camera::handle::{CameraHandle, HandleOptions, ProfileChoice};
use super::camera::open::{opener, CameraSpec};
use super::camera::profile::ProfileLibrary;
use super::camera::CameraError;
use super::light::{LightConfig, LightError};

/// Errors of a device configuration file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DeviceConfigError {
    /// The `[light]` table is missing or malformed (the error names the file and line).
    #[error("[light] table: {0}")]
    Light(LightError),
    /// The `[camera]` table is malformed (the error names the file and line).
    #[error("[camera] table: {0}")]
    Camera(CameraError),
    /// The file has no `[camera]` table.
    #[error(
        "{}: no [camera] table (add one: [camera] camera = \"mock:fo323c\", \"v4l:/dev/video0\", \
         \"aravis:ADDRESS\" or \"iidc:GUID\")",
        path.display()
    )]
    NoCamera { path: PathBuf },
    /// The camera the `[camera]` table names could not be opened.
    #[error("{} [camera] {spec}: {source}", path.display())]
    OpenCamera {
        path: PathBuf,
        spec: String,
        source: CameraError,
    },
}

/// Both tables of a device configuration file.
#[derive(Debug, Clone)]
pub struct DeviceConfig {
    pub path: PathBuf,
    pub light: LightConfig,
    pub camera: CameraConfig,
}

impl DeviceConfig {
    /// Reads `path`; both tables must be there.
    pub fn load(path: &Path) -> Result<DeviceConfig, DeviceConfigError> {
        let light = LightConfig::from_file(path).map_err(DeviceConfigError::Light)?;
        let camera = CameraConfig::load(path)
            .map_err(DeviceConfigError::Camera)?
            .ok_or_else(|| DeviceConfigError::NoCamera {
                path: path.to_path_buf(),
            })?;
        Ok(DeviceConfig {
            path: path.to_path_buf(),
            light,
            camera,
        })
    }

    /// The simulated camera's model when the table names one (`mock:fo323c`, `mock:webcam`).
    pub fn mock_model(&self) -> Option<&str> {
        match &self.camera.camera {
            CameraSpec::Mock { model } => Some(model),
            _ => None,
        }
    }

    /// The quirk profiles: the folder the table points at first, then the rest of the search
    /// path ([`ProfileLibrary::search`]), so a device file copied elsewhere (whose relative
    /// `profiles` folder is not beside it) still gets the shipped corrections.
    pub fn profile_choice(&self) -> Result<ProfileChoice, DeviceConfigError> {
        let dir = &self.camera.profiles;
        let explicit = if dir.is_dir() {
            Some(dir.as_path())
        } else {
            tracing::warn!(
                "{}: [camera] profiles folder {} not found; using the profile search path",
                self.path.display(),
                dir.display()
            );
            None
        };
        ProfileLibrary::search(explicit)
            .map(ProfileChoice::Library)
            .map_err(DeviceConfigError::Camera)
    }

    /// Opens the real camera the table names, with its profiles and queue length (for a mock
    /// spec this is a free-running simulated camera; rigs build their own simulated ones).
    pub fn open_camera(&self) -> Result<CameraHandle, DeviceConfigError> {
        let spec = &self.camera.camera;
        let open_err = |source| DeviceConfigError::OpenCamera {
            path: self.path.clone(),
            spec: spec.to_string(),
            source,
        };
        let profile = self.profile_choice()?;
        CameraHandle::open(
            opener(spec, None).map_err(open_err)?,
            HandleOptions {
                label: spec.to_string(),
                profile,
                queue_capacity: self.camera.queue,
            },
        )
        .map_err(open_err)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(text: &str) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("dev.toml");
        std::fs::write(&path, text).unwrap();
        (dir, path)
    }

    #[test]
    fn both_tables_or_an_error_naming_file_and_table() {
        let (_d, p) = write("[light]\nport = \"mock\"\n\n[camera]\ncamera = \"mock:webcam\"\n");
        let c = DeviceConfig::load(&p).unwrap();
        assert_eq!(c.mock_model(), Some("webcam"));
        assert!(c.light.is_mock());

        let (_d, p) = write("[light]\nport = \"mock\"\n");
        let msg = DeviceConfig::load(&p).unwrap_err().to_string();
        assert!(
            msg.contains("dev.toml") && msg.contains("no [camera] table"),
            "{msg}"
        );

        let (_d, p) = write("[camera]\ncamera = \"mock\"\n");
        let msg = DeviceConfig::load(&p).unwrap_err().to_string();
        assert!(
            msg.starts_with("[light] table: ") && msg.contains("dev.toml"),
            "{msg}"
        );

        let (_d, p) = write("[light]\nport = \"mock\"\n[camera]\ncamera = \"firewire:1\"\n");
        let msg = DeviceConfig::load(&p).unwrap_err().to_string();
        assert!(
            msg.starts_with("[camera] table: ") && msg.contains("dev.toml:4"),
            "{msg}"
        );
    }

    #[test]
    #[cfg(not(feature = "aravis"))]
    fn a_backend_not_built_in_names_file_table_and_feature() {
        let (_d, p) = write("[light]\nport = \"mock\"\n[camera]\ncamera = \"aravis:127.0.0.1\"\n");
        let c = DeviceConfig::load(&p).unwrap();
        let msg = c
            .open_camera()
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(
            msg.contains("dev.toml [camera] aravis:127.0.0.1") && msg.contains("aravis"),
            "{msg}"
        );
    }
}
