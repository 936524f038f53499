//! The camera as the calibration drives it: the one feature-control interface
//! ([`FeatureControl`], corrected by the quirk profile) and a [`FrameSource`]. A rig's camera
//! handle with its frame source is the scanner layer's (`crate::scanner::calibration`);
//! [`DirectCamera`] drives any [`Camera`] in the caller's thread, frames rendered only when asked
//! for (the workflow's headless tests).

use std::time::Duration;

pub use crate::device::camera::FeatureControl;
use crate::device::camera::{
    Camera, CameraError, CameraIdentity, CameraProfile, ErrorKind, Feature, FeatureInfo,
    FeatureMode, VideoMode,
};
use crate::imaging::Frame;

/// Where the calibration's frames come from.
pub trait FrameSource {
    /// The next frame, waiting at most `timeout`; `None` when none came.
    fn frame(&mut self, timeout: Duration) -> Result<Option<Frame>, CameraError>;
}

/// What the workflow needs of a camera: its features and its frames.
pub trait CalibrationCamera: FeatureControl + FrameSource {}

impl<T: FeatureControl + FrameSource + ?Sized> CalibrationCamera for T {}

/// A frame, or `None` for a timeout.
pub fn timeout_to_none(r: Result<Frame, CameraError>) -> Result<Option<Frame>, CameraError> {
    match r {
        Ok(f) => Ok(Some(f)),
        Err(e) if e.kind() == ErrorKind::Timeout => Ok(None),
        Err(e) => Err(e),
    }
}

/// Any [`Camera`] with a quirk profile applied to its claims and set calls, driven in the caller's
/// thread. Streaming starts on the first frame asked for.
pub struct DirectCamera<C: Camera> {
    camera: C,
    profile: CameraProfile,
    streaming: bool,
}

impl<C: Camera> DirectCamera<C> {
    pub fn new(camera: C, profile: CameraProfile) -> Self {
        DirectCamera {
            camera,
            profile,
            streaming: false,
        }
    }

    pub fn camera(&mut self) -> &mut C {
        &mut self.camera
    }

    /// The next frame ([`FrameSource::frame`]), callable without the trait in scope.
    pub fn frame(&mut self, timeout: Duration) -> Result<Option<Frame>, CameraError> {
        FrameSource::frame(self, timeout)
    }

    fn device(&mut self) -> String {
        self.camera.identify().map(|i| i.id).unwrap_or_default()
    }
}

impl<C: Camera> FeatureControl for DirectCamera<C> {
    fn identity(&mut self) -> Result<CameraIdentity, CameraError> {
        self.camera.identify()
    }
    fn profile_name(&self) -> String {
        self.profile.name()
    }
    fn feature_info(&mut self, feature: Feature) -> Result<FeatureInfo, CameraError> {
        let claimed = self.camera.feature_info(feature)?;
        Ok(self.profile.apply(feature, claimed))
    }
    fn get_raw(&mut self, feature: Feature) -> Result<u32, CameraError> {
        self.camera.get_raw(feature)
    }
    fn set_raw(&mut self, feature: Feature, raw: u32) -> Result<(), CameraError> {
        let info = self.feature_info(feature)?;
        let device = self.device();
        info.check_raw(&device, feature, raw)?;
        let result = self.camera.set_raw(feature, raw);
        if !self.profile.verify_readback(feature) {
            return result;
        }
        match result {
            Ok(()) | Err(CameraError::Device { .. }) => {
                let back = self.camera.get_raw(feature)?;
                if back == raw {
                    Ok(())
                } else {
                    Err(CameraError::device(
                        &device,
                        crate::device::camera::Operation::Feature(feature),
                        format!("read back {back} after setting {raw}"),
                    ))
                }
            }
            Err(e) => Err(e),
        }
    }
    fn get_absolute(&mut self, feature: Feature) -> Result<f64, CameraError> {
        self.camera.get_absolute(feature)
    }
    fn set_absolute(&mut self, feature: Feature, value: f64) -> Result<(), CameraError> {
        let info = self.feature_info(feature)?;
        let device = self.device();
        info.check_absolute(&device, feature, value)?;
        let result = self.camera.set_absolute(feature, value);
        if !self.profile.verify_readback(feature) {
            return result;
        }
        match result {
            Ok(()) | Err(CameraError::Device { .. }) => {
                let back = self.camera.get_absolute(feature)?;
                let step = info
                    .absolute
                    .map(|a| {
                        (a.max - a.min) / (info.raw_max.saturating_sub(info.raw_min).max(1)) as f64
                    })
                    .unwrap_or(0.0);
                if (back - value).abs() <= step.abs() * 0.5 + 1e-9 * value.abs().max(1.0) {
                    Ok(())
                } else {
                    Err(CameraError::device(
                        &device,
                        crate::device::camera::Operation::Feature(feature),
                        format!("read back {back} after setting {value}"),
                    ))
                }
            }
            Err(e) => Err(e),
        }
    }
    fn get_mode(&mut self, feature: Feature) -> Result<FeatureMode, CameraError> {
        self.camera.get_mode(feature)
    }
    fn set_feature_mode(&mut self, feature: Feature, mode: FeatureMode) -> Result<(), CameraError> {
        self.camera.set_feature_mode(feature, mode)
    }
    fn current_mode(&mut self) -> Result<VideoMode, CameraError> {
        self.camera.current_mode()
    }
}

impl<C: Camera> FrameSource for DirectCamera<C> {
    fn frame(&mut self, timeout: Duration) -> Result<Option<Frame>, CameraError> {
        if !self.streaming {
            self.camera.start()?;
            self.streaming = true;
        }
        timeout_to_none(self.camera.next_frame(timeout))
    }
}
