//! Guided white-target calibration (thesis sections 5.5 and 5.6) and calibration profiles.
//!
//! - [`planes`]: frames split per Bayer site (or channel) and the smoothing kernels;
//! - [`flatfield`]: the illumination map from white snapshots ([`flat_field_from_white_frames`]);
//! - [`measure`]: what each step reads off a frame (site histograms, percentiles, linearity);
//! - [`linearity`]: the response-linearity test's fit, onset and saturation (thesis Fig. 16);
//! - [`device`]: the camera as the workflow drives it ([`CalibrationCamera`], over a
//!   [`crate::device::camera::CameraHandle`] or any [`crate::device::camera::Camera`]);
//! - [`workflow`]: the state machine, one step a screen, each step measuring (one module a
//!   step), after the thesis' manual set-up (aperture, focus, polariser) the operator confirms;
//! - [`lens`]: lens and scale calibration from a printed checkerboard (issue 15 point 2);
//! - [`profile`]: the calibration profile on disk (TOML + 16-bit gain map), list, load, apply.

pub mod device;
pub mod directional;
pub mod flatfield;
pub mod lens;
pub mod linearity;
pub mod measure;
pub mod planes;
pub mod profile;
pub mod workflow;

pub use device::{CalibrationCamera, DirectCamera, FeatureControl, FrameSource};
pub use flatfield::{
    flat_field_from_white_frames, Combine, FlatFieldOptions, FlatFieldStats, Normalisation,
    Rejection, Smoothing, SnapshotChecker,
};
pub use profile::{CalibrationProfile, ProfileSummary};
pub use workflow::{
    ManualRecord, ManualStep, Phase, Step, StepOutcome, Workflow, WorkflowOptions, WorkflowView,
};

use std::path::PathBuf;

/// Errors of the calibration.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CalibrationError {
    /// A frame that cannot be measured (wrong length, odd Bayer size, bad YUV).
    #[error("frame {sequence}: {reason}")]
    Frame { sequence: u64, reason: String },
    /// Frames (or a dark frame) of different sizes or formats.
    #[error("{what}")]
    Mismatch { what: String },
    /// Too few snapshots survived the screening.
    #[error("only {used} usable white snapshots, {needed} needed (rejected: {rejected})")]
    NotEnoughSnapshots {
        used: usize,
        needed: usize,
        rejected: String,
    },
    /// The white target is too dark to measure (lights off, lens cap on).
    #[error("the white target is too dark (channel means R {:.2}, G {:.2}, B {:.2} DN)", channel_mean[0], channel_mean[1], channel_mean[2])]
    TooDark { channel_mean: [f64; 3] },
    /// A step could not reach its goal with the camera and lights available.
    #[error("step {step}: {message}")]
    Step { step: &'static str, message: String },
    /// A camera call failed (the error names the device and feature).
    #[error(transparent)]
    Camera(#[from] crate::device::camera::CameraError),
    /// A light controller call failed (the error names the port and command).
    #[error(transparent)]
    Light(#[from] crate::device::light::LightError),
    #[error(transparent)]
    Imaging(crate::imaging::ImagingError),
    /// A profile file that cannot be read, parsed or written.
    #[error("calibration profile {path}: {message}")]
    Profile { path: PathBuf, message: String },
    /// Saving would overwrite an existing profile.
    #[error("calibration profile {path} exists; choose another name or remove it first")]
    Exists { path: PathBuf },
}
