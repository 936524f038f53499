//! The console's data model: what every panel shows, filled by the app from the device-state
//! store ([`crate::device::state`]: device read-backs only) and engine snapshots, free of devices and terminals so panels render from it in tests.

use std::path::PathBuf;

use crate::device::camera::{Feature, FeatureInfo, FeatureMode};
use crate::device::light::{SegmentLevels, Status};
use crate::imaging::histogram::RgbHistogram;
use crate::imaging::PixelFormat;
use crate::mosaic::{FrameReport, Overview, StageTimes, TrackStatus};

use super::action::Focus;
use super::color::ColorMode;
use super::logging::LogBuffer;
use super::speed::SpeedReading;
use super::view::PreviewView;

/// One camera feature as the camera panel shows it.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraRow {
    pub feature: Feature,
    /// After the quirk profile.
    pub info: FeatureInfo,
    /// What the camera claims (differs from `info` where a quirk corrects it).
    pub claimed: FeatureInfo,
    pub raw: Option<u32>,
    pub absolute: Option<f64>,
    pub mode: Option<FeatureMode>,
    pub quirk: Option<String>,
    /// The last failed call on this feature.
    pub error: Option<String>,
}

impl CameraRow {
    /// Settable from the console.
    pub fn settable(&self) -> bool {
        self.info.present && self.info.modes.manual
    }
}

/// The light panel's read-back.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LightPanel {
    pub controller: String,
    /// Levels the controller reports.
    pub levels: SegmentLevels,
    /// Levels are `0..steps`.
    pub steps: u8,
    pub status: Option<Status>,
    pub error: Option<String>,
}

/// The live camera image, downscaled by the engine.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveImage {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

/// Rates and counters for the status panel.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Telemetry {
    pub capture_fps: f64,
    pub engine_fps: f64,
    pub preview_fps: f64,
    pub frames_processed: u64,
    pub frames_lost: u64,
    /// Sequence gaps: frames the camera or bus lost.
    pub camera_dropped: u64,
    /// Frames the engine did not take in time (drop-oldest queue).
    pub queue_dropped: u64,
    pub frames_rejected: u64,
    pub report: Option<FrameReport>,
    pub speed: Option<SpeedReading>,
    /// Engine time of the last frame, microseconds.
    pub last_frame_us: u64,
    /// Index of the last frame that found the map again after the track was lost.
    pub relocalised_at: Option<u64>,
}

impl Telemetry {
    pub fn status(&self) -> Option<TrackStatus> {
        self.report.as_ref().map(|r| r.status)
    }

    /// Frames the status line says RELOCALISED after the map was found again (1 s at 30 fr/s).
    pub const RELOCALISED_SHOWN: u64 = 30;

    /// Whether the track was found again within the last [`Self::RELOCALISED_SHOWN`] frames
    /// and is still held.
    pub fn recently_relocalised(&self) -> bool {
        match (&self.report, self.relocalised_at) {
            (Some(r), Some(at)) => {
                r.status.is_tracked() && r.index >= at && r.index - at < Self::RELOCALISED_SHOWN
            }
            _ => false,
        }
    }

    pub fn times(&self) -> StageTimes {
        self.report.as_ref().map(|r| r.times).unwrap_or_default()
    }
}

/// A one-line message on the bottom bar.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Notice {
    pub text: String,
    pub error: bool,
}

/// Everything the panels draw.
#[derive(Debug, Clone)]
pub struct ConsoleState {
    pub focus: Focus,
    /// A device job that has been running a while (its name): the bar says the devices are
    /// busy, and keys wait for them.
    pub devices_busy: Option<String>,
    pub devices: String,
    pub camera_identity: String,
    pub camera_profile: String,
    pub camera_rows: Vec<CameraRow>,
    pub camera_selected: usize,
    pub light: LightPanel,
    pub light_selected: usize,
    pub histogram: Option<RgbHistogram>,
    pub histogram_log: bool,
    pub overview: Option<Overview>,
    /// World corners of the camera's current footprint.
    pub footprint: Option<[(f64, f64); 4]>,
    pub live: Option<LiveImage>,
    pub view: PreviewView,
    pub telemetry: Telemetry,
    pub mosaicking: bool,
    pub frame_size: (u32, u32),
    pub format: PixelFormat,
    pub px_per_mm: f64,
    pub exposure_s: Option<f64>,
    /// Text being typed for the selected row.
    pub edit: Option<String>,
    pub notice: Option<Notice>,
    /// Ring the terminal's bell after the next draw (a relief set taken).
    pub bell: bool,
    /// Mosaic content not yet saved.
    pub unsaved: bool,
    pub last_save: Option<PathBuf>,
    pub log: LogBuffer,
    pub scripted: bool,
    pub color_mode: ColorMode,
    /// Mosaic size in world pixels (covered bounds).
    pub mosaic_size: Option<(u64, u64)>,
    /// Half-blocks or kitty / sixel graphics for the preview.
    pub graphics: super::graphics::GraphicsState,
    /// Engine snapshots folded in so far (the graphics preview recomposes only on a new one).
    pub snapshots: u64,
    /// The calibration profile or preset whose settings are in force (from the device store).
    pub settings_profile: Option<String>,
    /// The raw stream being recorded (key `r`), with its counters.
    pub recording: Option<super::record::RecordingStatus>,
}

impl ConsoleState {
    pub fn new(log: LogBuffer, color_mode: ColorMode) -> Self {
        ConsoleState {
            focus: Focus::Camera,
            devices_busy: None,
            devices: String::new(),
            camera_identity: String::new(),
            camera_profile: String::new(),
            camera_rows: Vec::new(),
            camera_selected: 0,
            light: LightPanel {
                steps: 16,
                ..LightPanel::default()
            },
            light_selected: 0,
            histogram: None,
            histogram_log: false,
            overview: None,
            footprint: None,
            live: None,
            view: PreviewView::default(),
            telemetry: Telemetry::default(),
            mosaicking: false,
            frame_size: (0, 0),
            format: PixelFormat::Gray8,
            px_per_mm: 1.0,
            exposure_s: None,
            edit: None,
            notice: None,
            bell: false,
            unsaved: false,
            last_save: None,
            log,
            scripted: false,
            color_mode,
            mosaic_size: None,
            graphics: super::graphics::GraphicsState::default(),
            snapshots: 0,
            settings_profile: None,
            recording: None,
        }
    }

    pub fn selected_row(&self) -> Option<&CameraRow> {
        self.camera_rows.get(self.camera_selected)
    }

    pub fn info(&mut self, text: impl Into<String>) {
        let text = text.into();
        tracing::info!("{text}");
        self.notice = Some(Notice { text, error: false });
    }

    pub fn error(&mut self, text: impl Into<String>) {
        let text = text.into();
        tracing::warn!("{text}");
        self.notice = Some(Notice { text, error: true });
    }
}
