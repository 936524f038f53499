//! The settings of one calibration run: snapshots, hand speed and scale (Eq. 22), the gain
//! step's target, the light segments searched, the directional step, settling, timeouts and
//! where the profile goes.

use std::path::PathBuf;
use std::time::Duration;

use crate::device::light::Segment;

use crate::calibration::flatfield::FlatFieldOptions;

/// Options of a calibration run.
#[derive(Debug, Clone)]
pub struct WorkflowOptions {
    /// White snapshots for the flat field.
    pub snapshots: usize,
    /// The operator's fastest hand movement, mm/s (Eq. 22).
    pub max_speed_mm_s: f64,
    /// Camera pixels per millimetre on the surface.
    pub px_per_mm: f64,
    /// Allowed motion during one exposure, pixels; `None`: 1 for Bayer cameras, 0.5 otherwise.
    pub blur_delta_px: Option<f64>,
    /// Step 3's ceiling for the 99.9th percentile (out of 255).
    pub p999_target: u8,
    /// Step 2 calls a level non-linear when the brightest pixels fall this fraction behind.
    pub linearity_tolerance: f64,
    /// The segments the illumination search raises together.
    pub segments: Vec<Segment>,
    /// Level of every other segment during the search (the thesis removed the ring light).
    pub other_level: u8,
    /// Frames discarded after every device change (frames already in flight).
    pub settle_frames: u32,
    /// White balance is neutral when each channel is within this fraction of green.
    pub wb_tolerance: f64,
    /// Take a dark frame (lights off) before the snapshots.
    pub dark_frame: bool,
    pub flat: FlatFieldOptions,
    /// Step 8: calibrate each light alone (off: the step records itself skipped).
    pub directional: bool,
    /// Step 8 also takes the ring on its own.
    pub directional_ring: bool,
    /// Step 8's level of a light alone; `None`: the level step 2 (or 5) found.
    pub directional_level: Option<u8>,
    /// Step 8's white frames averaged per light.
    pub directional_frames: usize,
    /// Reflectance of the white target (step 8's fields are divided by it).
    pub white_reflectance: f64,
    /// How long one poll waits for a frame.
    pub frame_timeout: Duration,
    /// Frames one step may take before it gives up.
    pub max_frames_per_step: u32,
    /// Where step 9 writes the profile: a folder or a `.toml` path; `None`: a new folder under
    /// [`crate::calibration::profile::default_dir`].
    pub output: Option<PathBuf>,
}

impl Default for WorkflowOptions {
    fn default() -> Self {
        WorkflowOptions {
            snapshots: 16,
            max_speed_mm_s: 50.0,
            px_per_mm: 18.0,
            blur_delta_px: None,
            p999_target: 250,
            linearity_tolerance: 0.002,
            segments: Segment::SQUARE.to_vec(),
            other_level: 0,
            settle_frames: 2,
            wb_tolerance: 0.003,
            dark_frame: false,
            flat: FlatFieldOptions::default(),
            directional: true,
            directional_ring: false,
            directional_level: None,
            directional_frames: 4,
            white_reflectance: 0.9,
            frame_timeout: Duration::from_millis(200),
            max_frames_per_step: 2000,
            output: None,
        }
    }
}
