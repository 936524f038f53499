//! The mosaicking engine of the thesis (section 4): Shi-Tomasi corners, SSE point trackers with
//! subpixel refinement, 2-point RANSAC with Umeyama's rigid fit, pose composition (Eq. 21) and a
//! tiled rough mosaic.
//!
//! [`Engine`] is the per-frame loop; the stages are separate modules, each tested on its own.

pub mod canvas;
pub mod config;
pub mod corners;
pub mod direct;
#[cfg(target_arch = "x86_64")]
mod direct_avx2;
pub mod engine;
pub mod export;
pub mod keyframe;
pub mod metrics;
pub mod pyramid;
pub mod ransac;
pub mod refine;
pub mod relocalise;
pub mod rigid;
pub mod sse;
pub mod subpixel;
pub mod tracker;

pub use canvas::{Canvas, Overview};
pub use config::EngineConfig;
pub use engine::{Engine, FrameReport, StageTimes, TrackStatus};

/// Errors of the engine.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EngineError {
    #[error("{origin}: {message}")]
    Config { origin: String, message: String },
    #[error("frame of {width}x{height} is too small for the tracker settings (each side needs at least {min_side} px)")]
    FrameTooSmall {
        width: u32,
        height: u32,
        min_side: u32,
    },
    #[error("frame of {width}x{height} is larger than the engine accepts ({cap} px a side)")]
    FrameTooLarge { width: u32, height: u32, cap: u32 },
    #[error("frame buffers do not match the engine's frame size: gray {gray} bytes (expected {expected_gray}), rgb {rgb} bytes (expected {expected_rgb})")]
    BufferSize {
        expected_gray: usize,
        expected_rgb: usize,
        gray: usize,
        rgb: usize,
    },
    #[error(transparent)]
    Imaging(#[from] crate::imaging::ImagingError),
}
