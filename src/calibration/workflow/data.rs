//! What the steps found: the content of the calibration profile ([`crate::calibration::profile`]).

use std::path::PathBuf;

use crate::device::camera::{CameraIdentity, VideoMode};
use crate::imaging::{FlatField, Frame};

use crate::calibration::flatfield::FlatFieldStats;
use crate::calibration::measure::FrameReading;

use super::{ExposureBound, LinearityPoint, ManualRecord, Step};

/// Everything the steps found, the profile's content.
#[derive(Debug, Clone, Default)]
pub struct CalibrationData {
    /// The manual set-up before step 1: confirmed or skipped, in order.
    pub manual: Vec<ManualRecord>,
    pub identity: Option<CameraIdentity>,
    pub camera_profile: String,
    pub mode: Option<VideoMode>,
    /// Step 1: what each feature was set to (or why not).
    pub reset: Vec<String>,
    /// Steps per light channel (levels are `0..steps`).
    pub light_steps: u8,
    /// Step 2's (or step 5's) level of the searched segments.
    pub light_level: Option<u8>,
    pub linearity: Vec<LinearityPoint>,
    /// Raw gain and its absolute value.
    pub gain: Option<(u32, Option<f64>)>,
    /// Software white-balance gains R, G, B (folded into the applied gain map).
    pub wb_software: [f64; 3],
    /// Camera white balance raw values: V/R (red), U/B (blue).
    pub wb_camera: [Option<u32>; 2],
    /// Channel mean / green mean after the balance, R, G, B.
    pub wb_residual: [f64; 3],
    pub exposure: Option<ExposureBound>,
    pub flat: Option<(FlatField, FlatFieldStats)>,
    /// Snapshots turned down while taking the flat field.
    pub flat_rejections: Vec<String>,
    pub dark: Option<Frame>,
    /// Step 8: each light alone, its flat field and position (empty when skipped).
    pub directional: Vec<super::DirectionalLight>,
    /// Readings of the last measured frame of each step.
    pub readings: Vec<(Step, FrameReading)>,
    pub saved: Option<PathBuf>,
}
