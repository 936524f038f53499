//! Scene simulator: renders what the scanner's camera sees of a planar surface at known rigid poses,
//! with the light head's uneven illumination, vignetting, motion blur, sensor response and noise, in
//! the camera's own output format, and knows the truth (poses, illumination field, sensor response).
//!
//! - [`Surface`]: the printed page, photograph or white target on the world plane;
//! - [`CameraModel`], [`LensDistortion`]: frame size, format, resolution and optics;
//! - [`SensorModel`], [`SensorSettings`], [`LightLevels`]: the sensor chain and the LED levels;
//! - [`FocusField`]: the lens' focus and the head's tilt (a defocus varying across the frame);
//! - [`Renderer`]: frames at subpixel poses; [`Scan`]: a whole path;
//! - [`path`]: the experiments' camera paths;
//! - [`target`]: the printed checkerboard a lens calibration looks at, and its poses.

pub mod camera;
pub mod focus;
pub mod path;
pub mod relief;
pub mod render;
pub mod scan;
pub mod sensor;
pub mod surface;
pub mod target;

pub use camera::{CameraModel, LensDistortion};
pub use focus::FocusField;
pub use render::{LinearRgb, Renderer};
pub use scan::{Scan, SceneEvent};
pub use sensor::{IlluminationField, LightLevels, SensorModel, SensorSettings};
pub use surface::Surface;

use std::path::PathBuf;

/// Errors of the simulator.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// A surface image could not be read or decoded.
    #[error("surface image {path}: {message}")]
    Image { path: PathBuf, message: String },
    /// The surface scale (camera pixels per image pixel) is not a positive finite number up to 256.
    #[error("surface scale {scale} is invalid (expected a number in (0, 256])")]
    BadScale { scale: f64 },
    /// Surface planes do not match the declared size, or the size is zero.
    #[error("surface planes do not match a {width}x{height} surface")]
    SurfaceSize { width: u32, height: u32 },
}
