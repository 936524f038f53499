//! The `Camera` trait: a few required device calls, and defaults built on them (probe-rs /
//! embedded-hal style), plus the identity and video-mode types every backend reports.

use std::time::Duration;

use crate::imaging::frame::{Frame, PixelFormat};

use super::error::CameraError;
use super::feature::{Feature, FeatureInfo, FeatureMode};
use super::modes::{Roi, RoiLimits, TriggerCaps, TriggerSetting};

/// Who a camera is: enough to pick its quirk profile and to find it again after a reconnect.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CameraIdentity {
    /// Backend that drives it: `mock`, `v4l`, `aravis`, `iidc`.
    pub backend: String,
    /// Address the backend opens it by (`/dev/video0`, `127.0.0.1`, a GUID, `mock`).
    pub id: String,
    pub vendor: String,
    pub model: String,
    /// Serial number or IIDC GUID.
    pub serial: String,
}

impl std::fmt::Display for CameraIdentity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}:{} ({} {}, serial {})",
            self.backend, self.id, self.vendor, self.model, self.serial
        )
    }
}

/// One video mode: size, pixel format and the frame rates it runs at.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoMode {
    pub width: u32,
    pub height: u32,
    pub format: PixelFormat,
    /// Frame rates offered, in frames per second; empty when the camera runs free.
    pub frame_rates: Vec<f64>,
}

impl std::fmt::Display for VideoMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}x{} {}", self.width, self.height, self.format)?;
        if !self.frame_rates.is_empty() {
            let rates: Vec<String> = self.frame_rates.iter().map(|r| format!("{r}")).collect();
            write!(f, " @ {} fps", rates.join("/"))?;
        }
        Ok(())
    }
}

/// A camera device. Implementations need not be `Send`: a [`super::CameraHandle`] opens and
/// drives each camera on a thread of its own, so library objects bound to one thread work too.
pub trait Camera {
    /// Vendor, model, serial/GUID.
    fn identify(&mut self) -> Result<CameraIdentity, CameraError>;

    /// Video modes the camera offers.
    fn modes(&mut self) -> Result<Vec<VideoMode>, CameraError>;

    /// Selects a video mode (one of [`Camera::modes`]); `frame_rate` picks one of its rates.
    fn set_mode(&mut self, mode: &VideoMode, frame_rate: Option<f64>) -> Result<(), CameraError>;

    /// The mode in use.
    fn current_mode(&mut self) -> Result<VideoMode, CameraError>;

    /// What the camera claims about a feature (uncorrected by quirk profiles).
    fn feature_info(&mut self, feature: Feature) -> Result<FeatureInfo, CameraError>;

    fn get_raw(&mut self, feature: Feature) -> Result<u32, CameraError>;

    fn set_raw(&mut self, feature: Feature, raw: u32) -> Result<(), CameraError>;

    /// The absolute (physical) value, for features whose info has an absolute range.
    fn get_absolute(&mut self, feature: Feature) -> Result<f64, CameraError> {
        let id = self.identify()?;
        Err(CameraError::not_supported(
            &id.id,
            format!("absolute control of {feature}"),
        ))
    }

    fn set_absolute(&mut self, feature: Feature, value: f64) -> Result<(), CameraError> {
        let _ = value;
        let id = self.identify()?;
        Err(CameraError::not_supported(
            &id.id,
            format!("absolute control of {feature}"),
        ))
    }

    /// The control mode of a feature; cameras without mode control are always manual.
    fn get_mode(&mut self, feature: Feature) -> Result<FeatureMode, CameraError> {
        let _ = feature;
        Ok(FeatureMode::Manual)
    }

    fn set_feature_mode(&mut self, feature: Feature, mode: FeatureMode) -> Result<(), CameraError> {
        if mode == FeatureMode::Manual {
            return Ok(());
        }
        let id = self.identify()?;
        Err(CameraError::not_supported(
            &id.id,
            format!("{} mode of {feature}", mode.name()),
        ))
    }

    /// The regions the camera accepts in its current mode; `None` when it has no ROI (Format7,
    /// GenICam region) control, the default.
    fn roi_limits(&mut self) -> Result<Option<RoiLimits>, CameraError> {
        Ok(None)
    }

    /// The region in use (the whole mode where the camera has no ROI control).
    fn roi(&mut self) -> Result<Roi, CameraError> {
        let m = self.current_mode()?;
        Ok(Roi::full(m.width, m.height))
    }

    /// Selects a region (checked against [`Camera::roi_limits`] by the handle first).
    fn set_roi(&mut self, roi: Roi) -> Result<(), CameraError> {
        let id = self.identify()?;
        Err(CameraError::not_supported(
            &id.id,
            format!("region of interest {roi}"),
        ))
    }

    /// Trigger modes and sources offered; the default is a free-running camera only.
    fn trigger_caps(&mut self) -> Result<TriggerCaps, CameraError> {
        Ok(TriggerCaps {
            modes: vec![super::modes::TriggerMode::FreeRun],
            sources: Vec::new(),
        })
    }

    fn trigger(&mut self) -> Result<TriggerSetting, CameraError> {
        Ok(TriggerSetting::FREE_RUN)
    }

    fn set_trigger(&mut self, setting: TriggerSetting) -> Result<(), CameraError> {
        if setting.mode == super::modes::TriggerMode::FreeRun {
            return Ok(());
        }
        let id = self.identify()?;
        Err(CameraError::not_supported(
            &id.id,
            format!("trigger {setting}"),
        ))
    }

    /// Fires the software trigger: a camera in software-trigger mode exposes one frame.
    fn fire_trigger(&mut self) -> Result<(), CameraError> {
        let id = self.identify()?;
        Err(CameraError::not_supported(&id.id, "software trigger"))
    }

    fn start(&mut self) -> Result<(), CameraError>;

    fn stop(&mut self) -> Result<(), CameraError>;

    /// Waits up to `timeout` for the next frame. The frame carries the device's sequence number
    /// (gaps mean dropped frames) and its capture time since the stream started.
    fn next_frame(&mut self, timeout: Duration) -> Result<Frame, CameraError>;

    /// How long until the next frame is due, for a camera that knows (the simulated one paces
    /// itself): the device thread waits that long for commands instead of inside
    /// [`Camera::next_frame`], so a feature call is served at once, not after the next frame.
    /// When the wait ends the camera is asked again (a triggered camera stays not due until its
    /// trigger). `None` (the default): unknown, `next_frame` waits.
    fn frame_wait(&mut self) -> Option<Duration> {
        None
    }

    /// Brings a lost device back (bus reset where the backend has one). The default reports that
    /// the backend cannot, and the handle then reopens the camera instead.
    fn reconnect(&mut self) -> Result<(), CameraError> {
        let id = self.identify()?;
        Err(CameraError::not_supported(&id.id, "reconnect in place"))
    }

    /// All features with their claimed info (default: ask each in turn).
    fn features(&mut self) -> Result<Vec<(Feature, FeatureInfo)>, CameraError> {
        Feature::ALL
            .iter()
            .map(|&f| self.feature_info(f).map(|i| (f, i)))
            .collect()
    }

    /// Sets a raw value after checking the claimed info (default: info, then set).
    fn set_raw_checked(&mut self, feature: Feature, raw: u32) -> Result<(), CameraError> {
        let info = self.feature_info(feature)?;
        let id = self.identify()?;
        info.check_raw(&id.id, feature, raw)?;
        self.set_raw(feature, raw)
    }

    /// Hands the camera the pool its consumers give spent frames' buffers back to
    /// ([`crate::stream::Recycler`]). A camera that fills buffers of its own takes new frames'
    /// buffers from it; the default ignores it (a driver's buffers are the driver's).
    fn use_buffer_pool(&mut self, _pool: crate::stream::BufferPool) {}
}

impl<T: Camera + ?Sized> Camera for Box<T> {
    fn identify(&mut self) -> Result<CameraIdentity, CameraError> {
        (**self).identify()
    }
    fn modes(&mut self) -> Result<Vec<VideoMode>, CameraError> {
        (**self).modes()
    }
    fn set_mode(&mut self, mode: &VideoMode, frame_rate: Option<f64>) -> Result<(), CameraError> {
        (**self).set_mode(mode, frame_rate)
    }
    fn current_mode(&mut self) -> Result<VideoMode, CameraError> {
        (**self).current_mode()
    }
    fn feature_info(&mut self, feature: Feature) -> Result<FeatureInfo, CameraError> {
        (**self).feature_info(feature)
    }
    fn get_raw(&mut self, feature: Feature) -> Result<u32, CameraError> {
        (**self).get_raw(feature)
    }
    fn set_raw(&mut self, feature: Feature, raw: u32) -> Result<(), CameraError> {
        (**self).set_raw(feature, raw)
    }
    fn get_absolute(&mut self, feature: Feature) -> Result<f64, CameraError> {
        (**self).get_absolute(feature)
    }
    fn set_absolute(&mut self, feature: Feature, value: f64) -> Result<(), CameraError> {
        (**self).set_absolute(feature, value)
    }
    fn get_mode(&mut self, feature: Feature) -> Result<FeatureMode, CameraError> {
        (**self).get_mode(feature)
    }
    fn set_feature_mode(&mut self, feature: Feature, mode: FeatureMode) -> Result<(), CameraError> {
        (**self).set_feature_mode(feature, mode)
    }
    fn roi_limits(&mut self) -> Result<Option<RoiLimits>, CameraError> {
        (**self).roi_limits()
    }
    fn roi(&mut self) -> Result<Roi, CameraError> {
        (**self).roi()
    }
    fn set_roi(&mut self, roi: Roi) -> Result<(), CameraError> {
        (**self).set_roi(roi)
    }
    fn trigger_caps(&mut self) -> Result<TriggerCaps, CameraError> {
        (**self).trigger_caps()
    }
    fn trigger(&mut self) -> Result<TriggerSetting, CameraError> {
        (**self).trigger()
    }
    fn set_trigger(&mut self, setting: TriggerSetting) -> Result<(), CameraError> {
        (**self).set_trigger(setting)
    }
    fn fire_trigger(&mut self) -> Result<(), CameraError> {
        (**self).fire_trigger()
    }
    fn start(&mut self) -> Result<(), CameraError> {
        (**self).start()
    }
    fn stop(&mut self) -> Result<(), CameraError> {
        (**self).stop()
    }
    fn next_frame(&mut self, timeout: Duration) -> Result<Frame, CameraError> {
        (**self).next_frame(timeout)
    }
    fn frame_wait(&mut self) -> Option<Duration> {
        (**self).frame_wait()
    }
    fn reconnect(&mut self) -> Result<(), CameraError> {
        (**self).reconnect()
    }
    fn features(&mut self) -> Result<Vec<(Feature, FeatureInfo)>, CameraError> {
        (**self).features()
    }
    fn use_buffer_pool(&mut self, pool: crate::stream::BufferPool) {
        (**self).use_buffer_pool(pool)
    }
}
