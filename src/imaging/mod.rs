//! Image pipeline: frame types, demosaicing, colour conversion, flat-field correction, grayscale
//! and the focus measure ([`sharpness`]).
//!
//! Everything the engine needs to turn a camera [`Frame`] into an RGB image and the gray image the
//! trackers work on, with buffers reused from frame to frame.

pub mod bayer;
pub mod flatfield;
pub mod frame;
pub mod gray;
pub mod histogram;
pub mod interp;
pub mod luma;
pub mod pipeline;
pub mod profile;
pub mod sharpness;
#[cfg(test)]
mod testutil;
pub mod undistort;
pub mod yuv;

pub use bayer::{demosaic, demosaic_bilinear, demosaic_mhc, DemosaicMethod, Demosaicer};
pub use flatfield::{demosaic_bilinear_flat, demosaic_mhc_flat, FlatField};
pub use frame::{channel_index, BayerChannel, BayerPattern, Frame, PixelFormat};
pub use gray::{bayer_to_gray, gray_to_rgb, rgb_to_gray};
pub use pipeline::{FramePipeline, GrayView, ProcessedFrame};
pub use profile::FlatFieldProfile;
pub use undistort::{LensModel, UndistortError, UndistortMap};
pub use yuv::{rgb_to_yuv420p, rgb_to_yuv420p_with, yuv420p_to_rgb, yuv420p_to_rgb_with, YuvRange};

use std::path::PathBuf;

/// Errors of the image pipeline.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ImagingError {
    #[error("unknown pixel format `{name}` (expected one of bayer_rggb8, bayer_grbg8, bayer_gbrg8, bayer_bggr8, gray8, rgb8, yuv420p)")]
    UnknownFormat { name: String },
    #[error("frame of {width}x{height} is empty")]
    EmptyFrame { width: u32, height: u32 },
    #[error("{format} frame of {width}x{height} needs {expected} bytes, expected {expected} but got {actual}")]
    BufferSize {
        format: PixelFormat,
        width: u32,
        height: u32,
        expected: usize,
        actual: usize,
    },
    #[error("size mismatch: {what} is {actual_w}x{actual_h}, expected {expected_w}x{expected_h}")]
    SizeMismatch {
        what: String,
        expected_w: u32,
        expected_h: u32,
        actual_w: u32,
        actual_h: u32,
    },
    #[error("{path}: {message}")]
    File { path: PathBuf, message: String },
    /// A demosaicing method name that is not `bilinear` or `mhc`.
    #[error("unknown demosaicing method `{name}` (expected bilinear or mhc)")]
    UnknownMethod { name: String },
    /// A buffer handed to a conversion has the wrong length for its size.
    #[error("{what} needs {expected} bytes but got {actual}")]
    BufferLength {
        what: String,
        expected: usize,
        actual: usize,
    },
    /// A flat-field gain that is zero, negative, not finite or outside the Q4.12 range.
    #[error("flat-field gain {value} at pixel ({x}, {y}) channel {channel} is {reason}")]
    InvalidGain {
        x: u32,
        y: u32,
        channel: usize,
        value: f64,
        reason: &'static str,
    },
    /// A flat field must have one gain a pixel or one per RGB channel.
    #[error("a flat field has 1 or 3 gains a pixel, not {channels}")]
    FlatFieldChannels { channels: usize },
    /// A per-channel (RGB) flat field given for a frame without RGB channels before demosaicing.
    #[error("a flat field with {channels} gain(s) a pixel cannot correct {format} data")]
    FlatFieldFormat {
        channels: usize,
        format: PixelFormat,
    },
}
