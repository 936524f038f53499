//! [`FeatureControl`]: the one small interface to a camera's features that presets, calibration
//! profiles and the calibration workflow drive. Implemented once, for the [`CameraHandle`] (quirk
//! profile, timeouts, read-back into the device store), and through it for anything that
//! dereferences to a handle.

use std::ops::DerefMut;

use super::{
    CameraError, CameraHandle, CameraIdentity, Feature, FeatureInfo, FeatureMode, VideoMode,
};

/// What presets, profiles and the calibration need of a camera's features.
pub trait FeatureControl {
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

    fn set_feature_mode(&mut self, feature: Feature, mode: FeatureMode) -> Result<(), CameraError>;

    fn set_manual(&mut self, feature: Feature) -> Result<(), CameraError> {
        self.set_feature_mode(feature, FeatureMode::Manual)
    }

    fn current_mode(&mut self) -> Result<VideoMode, CameraError>;
}

/// Calls the handle's own methods (inherent methods win over the trait's of the same name).
fn handle_identity(h: &CameraHandle) -> CameraIdentity {
    h.identity().clone()
}

impl FeatureControl for CameraHandle {
    fn identity(&mut self) -> Result<CameraIdentity, CameraError> {
        Ok(handle_identity(self))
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
    fn set_feature_mode(&mut self, feature: Feature, mode: FeatureMode) -> Result<(), CameraError> {
        CameraHandle::set_feature_mode(self, feature, mode)
    }
    fn current_mode(&mut self) -> Result<VideoMode, CameraError> {
        CameraHandle::current_mode(self)
    }
}

/// A camera the caller reaches through a handle (the calibration's view of a rig): the handle's
/// features, unchanged.
pub trait HandleRef: DerefMut<Target = CameraHandle> {}

impl<T: HandleRef> FeatureControl for T {
    fn identity(&mut self) -> Result<CameraIdentity, CameraError> {
        FeatureControl::identity(&mut **self)
    }
    fn profile_name(&self) -> String {
        FeatureControl::profile_name(&**self)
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
    fn set_feature_mode(&mut self, feature: Feature, mode: FeatureMode) -> Result<(), CameraError> {
        CameraHandle::set_feature_mode(self, feature, mode)
    }
    fn current_mode(&mut self) -> Result<VideoMode, CameraError> {
        CameraHandle::current_mode(self)
    }
}
