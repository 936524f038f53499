//! The one truth of what the devices are set to: a store on the host side of the device threads,
//! updated only from read-backs and device events (never from what a caller asked for), that
//! every view renders from: the console's panels, `settings.toml`, presets and the scripts'
//! `expect` checks ([`DeviceStore::snapshot`]).
//!
//! The camera handle publishes every feature it reads back after a set, a mode change, a
//! reconnect or a full refresh ([`crate::device::camera::CameraHandle::store`]); the light
//! controller wrapper [`crate::device::light::TrackedLight`] publishes the levels the controller
//! reports after every request that may change them. A camera that clamps or ignores a value
//! therefore shows the value it has, and the next relative step starts from it.
//!
//! It lives under `device/` (not the console) so that a future scanner layer shared by the
//! console, scripts and `brushcam mosaic` can own it.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};

use crate::device::camera::{Feature, FeatureInfo, FeatureMode};
use crate::device::light::{SegmentLevels, Status};

/// One camera feature as read back from the camera.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureState {
    pub feature: Feature,
    /// After the quirk profile.
    pub info: FeatureInfo,
    /// What the camera claims (differs from `info` where a quirk corrects it).
    pub claimed: FeatureInfo,
    pub raw: Option<u32>,
    pub absolute: Option<f64>,
    pub mode: Option<FeatureMode>,
    /// The quirk the profile applies, if any (`summary: note`).
    pub quirk: Option<String>,
}

/// The light controller's levels and status as it reported them.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LightReading {
    /// `None` until the controller has reported, and after a request whose outcome is unknown
    /// until it reports again.
    pub levels: Option<SegmentLevels>,
    pub status: Option<Status>,
}

/// Everything the devices reported, as one value (cheap enough to clone per view update).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DeviceState {
    /// Present features, in [`Feature::ALL`] order.
    pub features: Vec<FeatureState>,
    pub light: LightReading,
    /// The calibration profile (or settings preset) whose settings were last applied, by path
    /// or name; `None` when the settings are the operator's own.
    pub profile: Option<String>,
}

impl DeviceState {
    pub fn feature(&self, feature: Feature) -> Option<&FeatureState> {
        self.features.iter().find(|f| f.feature == feature)
    }

    /// The raw value the camera reported for `feature`.
    pub fn raw(&self, feature: Feature) -> Option<u32> {
        self.feature(feature).and_then(|f| f.raw)
    }

    /// The absolute value the camera reported for `feature`.
    pub fn absolute(&self, feature: Feature) -> Option<f64> {
        self.feature(feature).and_then(|f| f.absolute)
    }

    /// The levels the light controller reported.
    pub fn light_levels(&self) -> Option<SegmentLevels> {
        self.light.levels
    }
}

#[derive(Debug, Default)]
struct Shared {
    state: Mutex<DeviceState>,
    /// Bumped on every change, so a view redraws from the store only when it moved.
    revision: AtomicU64,
}

/// A shared handle on the device state (clone freely; all clones see the same state).
#[derive(Debug, Clone, Default)]
pub struct DeviceStore {
    shared: Arc<Shared>,
}

impl DeviceStore {
    pub fn new() -> Self {
        Self::default()
    }

    fn update(&self, f: impl FnOnce(&mut DeviceState) -> bool) {
        let mut s = self
            .shared
            .state
            .lock()
            .unwrap_or_else(PoisonError::into_inner);
        if f(&mut s) {
            self.shared.revision.fetch_add(1, Ordering::AcqRel);
        }
    }

    /// A copy of everything the devices reported.
    pub fn snapshot(&self) -> DeviceState {
        self.shared
            .state
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    /// Changes so far (a view compares it with the one it drew).
    pub fn revision(&self) -> u64 {
        self.shared.revision.load(Ordering::Acquire)
    }

    /// One feature as read back (a feature not present is removed).
    pub fn publish_feature(&self, reading: FeatureState) {
        self.update(|s| {
            let pos = s.features.iter().position(|f| f.feature == reading.feature);
            match (pos, reading.info.present) {
                (Some(i), true) if s.features[i] == reading => false,
                (Some(i), true) => {
                    s.features[i] = reading;
                    true
                }
                (Some(i), false) => {
                    s.features.remove(i);
                    true
                }
                (None, true) => {
                    s.features.push(reading);
                    let order = |f: &FeatureState| {
                        Feature::ALL
                            .iter()
                            .position(|&x| x == f.feature)
                            .unwrap_or(usize::MAX)
                    };
                    s.features.sort_by_key(order);
                    true
                }
                (None, false) => false,
            }
        });
    }

    /// Every present feature as read back (replaces the whole list: after a reconnect or a mode
    /// change the camera may offer other features).
    pub fn publish_features(&self, readings: Vec<FeatureState>) {
        let readings: Vec<_> = readings.into_iter().filter(|r| r.info.present).collect();
        self.update(|s| {
            if s.features == readings {
                return false;
            }
            s.features = readings;
            true
        });
    }

    /// Levels the light controller reported (`None`: unknown until it reports again).
    pub fn publish_light_levels(&self, levels: Option<SegmentLevels>) {
        self.update(|s| {
            let changed = s.light.levels != levels;
            s.light.levels = levels;
            changed
        });
    }

    /// A status the light controller reported.
    pub fn publish_light_status(&self, status: Status, levels: SegmentLevels) {
        self.update(|s| {
            let changed =
                s.light.status.as_ref() != Some(&status) || s.light.levels != Some(levels);
            s.light.status = Some(status);
            s.light.levels = Some(levels);
            changed
        });
    }

    /// Names the profile or preset whose settings are in force (`None`: the operator's own).
    pub fn set_profile(&self, profile: Option<String>) {
        self.update(|s| {
            let changed = s.profile != profile;
            s.profile = profile;
            changed
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reading(feature: Feature, raw: u32) -> FeatureState {
        FeatureState {
            feature,
            info: FeatureInfo::manual(0, 100),
            claimed: FeatureInfo::manual(0, 100),
            raw: Some(raw),
            absolute: None,
            mode: Some(FeatureMode::Manual),
            quirk: None,
        }
    }

    #[test]
    fn publishing_keeps_feature_order_and_counts_only_changes() {
        let store = DeviceStore::new();
        store.publish_feature(reading(Feature::Gain, 5));
        store.publish_feature(reading(Feature::Shutter, 7));
        let r0 = store.revision();
        let s = store.snapshot();
        let order: Vec<_> = s.features.iter().map(|f| f.feature).collect();
        let mut expected = vec![Feature::Gain, Feature::Shutter];
        expected.sort_by_key(|f| Feature::ALL.iter().position(|x| x == f));
        assert_eq!(order, expected);
        // The same reading again changes nothing.
        store.publish_feature(reading(Feature::Gain, 5));
        assert_eq!(store.revision(), r0);
        store.publish_feature(reading(Feature::Gain, 6));
        assert_eq!(store.revision(), r0 + 1);
        assert_eq!(store.snapshot().raw(Feature::Gain), Some(6));
        // A feature that went away is removed.
        let mut gone = reading(Feature::Gain, 6);
        gone.info = FeatureInfo::ABSENT;
        store.publish_feature(gone);
        assert_eq!(store.snapshot().feature(Feature::Gain), None);
    }

    #[test]
    fn clones_share_one_state() {
        let a = DeviceStore::new();
        let b = a.clone();
        a.publish_light_levels(Some(SegmentLevels::new(1, 2, 3, 4, 5)));
        assert_eq!(
            b.snapshot().light_levels(),
            Some(SegmentLevels::new(1, 2, 3, 4, 5))
        );
        b.set_profile(Some("p".into()));
        assert_eq!(a.snapshot().profile.as_deref(), Some("p"));
    }
}
