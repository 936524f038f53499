//! The camera as the calibration drives it: feature calls corrected by the quirk profile, and a
//! frame source. Implemented for the console's [`CameraHandle`] (quirks, timeouts, its own
//! device thread) and, through [`DirectCamera`], for any [`Camera`] driven in the caller's thread
//! (headless runs and tests, where frames are rendered only when asked for).

use std::time::Duration;

use crate::device::camera::{
    Camera, CameraError, CameraHandle, CameraIdentity, CameraProfile, ErrorKind, Feature,
    FeatureInfo, FeatureMode, VideoMode,
};
use crate::imaging::Frame;

/// What the workflow needs of a camera.
pub trait CalibrationCamera {
    fn identity(&mut self) -> Result<CameraIdentity, CameraError>;

    /// Name of the quirk profile in force.
    fn profile_name(&self) -> String;

    /// What the feature offers, corrected by the quirk profile.
    fn feature_info(&mut self, feature: Feature) -> Result<FeatureInfo, CameraError>;

    fn get_raw(&mut self, feature: Feature) -> Result<u32, CameraError>;

    /// Sets a raw value (range-checked, judged by read-back where the profile says so).
    fn set_raw(&mut self, feature: Feature, raw: u32) -> Result<(), CameraError>;

    fn get_absolute(&mut self, feature: Feature) -> Result<f64, CameraError>;

    fn set_absolute(&mut self, feature: Feature, value: f64) -> Result<(), CameraError>;

    fn get_mode(&mut self, feature: Feature) -> Result<FeatureMode, CameraError>;

    fn set_manual(&mut self, feature: Feature) -> Result<(), CameraError>;

    fn current_mode(&mut self) -> Result<VideoMode, CameraError>;

    /// The next frame, waiting at most `timeout`; `None` when none came.
    fn frame(&mut self, timeout: Duration) -> Result<Option<Frame>, CameraError>;
}

fn timeout_to_none(r: Result<Frame, CameraError>) -> Result<Option<Frame>, CameraError> {
    match r {
        Ok(f) => Ok(Some(f)),
        Err(e) if e.kind() == ErrorKind::Timeout => Ok(None),
        Err(e) => Err(e),
    }
}

impl CalibrationCamera for CameraHandle {
    fn identity(&mut self) -> Result<CameraIdentity, CameraError> {
        Ok(CameraHandle::identity(self).clone())
    }
    fn profile_name(&self) -> String {
        self.profile().name()
    }
    fn feature_info(&mut self, feature: Feature) -> Result<FeatureInfo, CameraError> {
        CameraHandle::feature_info(self, feature)
    }
    fn get_raw(&mut self, feature: Feature) -> Result<u32, CameraError> {
        CameraHandle::get_raw(self, feature)
    }
    fn set_raw(&mut self, feature: Feature, raw: u32) -> Result<(), CameraError> {
        CameraHandle::set_raw(self, feature, raw)
    }
    fn get_absolute(&mut self, feature: Feature) -> Result<f64, CameraError> {
        CameraHandle::get_absolute(self, feature)
    }
    fn set_absolute(&mut self, feature: Feature, value: f64) -> Result<(), CameraError> {
        CameraHandle::set_absolute(self, feature, value)
    }
    fn get_mode(&mut self, feature: Feature) -> Result<FeatureMode, CameraError> {
        CameraHandle::get_mode(self, feature)
    }
    fn set_manual(&mut self, feature: Feature) -> Result<(), CameraError> {
        CameraHandle::set_feature_mode(self, feature, FeatureMode::Manual)
    }
    fn current_mode(&mut self) -> Result<VideoMode, CameraError> {
        CameraHandle::current_mode(self)
    }
    fn frame(&mut self, timeout: Duration) -> Result<Option<Frame>, CameraError> {
        if !self.is_streaming() {
            self.start()?;
        }
        timeout_to_none(self.next_frame(timeout))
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

    fn device(&mut self) -> String {
        self.camera.identify().map(|i| i.id).unwrap_or_default()
    }
}

impl<C: Camera> CalibrationCamera for DirectCamera<C> {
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
    fn set_manual(&mut self, feature: Feature) -> Result<(), CameraError> {
        self.camera.set_feature_mode(feature, FeatureMode::Manual)
    }
    fn current_mode(&mut self) -> Result<VideoMode, CameraError> {
        self.camera.current_mode()
    }
    fn frame(&mut self, timeout: Duration) -> Result<Option<Frame>, CameraError> {
        if !self.streaming {
            self.camera.start()?;
            self.streaming = true;
        }
        timeout_to_none(self.camera.next_frame(timeout))
    }
}

/// A profile or preset applies to a bare camera through the same quirk-corrected,
/// read-back-verified calls the calibration uses.
impl<C: Camera> crate::device::preset::PresetCamera for DirectCamera<C> {
    fn feature_info(&mut self, feature: Feature) -> Result<FeatureInfo, CameraError> {
        CalibrationCamera::feature_info(self, feature)
    }
    fn get_raw(&mut self, feature: Feature) -> Result<u32, CameraError> {
        CalibrationCamera::get_raw(self, feature)
    }
    fn set_raw(&mut self, feature: Feature, raw: u32) -> Result<(), CameraError> {
        CalibrationCamera::set_raw(self, feature, raw)
    }
    fn get_mode(&mut self, feature: Feature) -> Result<FeatureMode, CameraError> {
        CalibrationCamera::get_mode(self, feature)
    }
    fn set_feature_mode(&mut self, feature: Feature, mode: FeatureMode) -> Result<(), CameraError> {
        self.camera.set_feature_mode(feature, mode)
    }
}
