//! [`TrackedLight`]: a light controller that publishes what the controller reports to the
//! [`DeviceStore`] after every request that may change the levels (whoever sent it: a key, the
//! calibration wizard, a profile, a script), and that arms the controller's watchdog on
//! connect, so that the lights fall to [`SAFE_LEVELS`] when the host stops talking (a killed
//! console, a pulled cable).
//!
//! Every request the host sends (the console polls the status once a second) feeds the
//! watchdog; [`TrackedLight::make_safe`] sets the safe levels explicitly on a clean exit.

use std::time::Duration;

use firmware_protocol::{Reply, Request};

use super::{LightController, LightError, SegmentLevels, SegmentMap};
use crate::device::state::DeviceStore;

/// The levels the lights fall to when the host is gone: all off (no LED left burning on an
/// unattended sheet).
pub const SAFE_LEVELS: SegmentLevels = SegmentLevels::OFF;

/// How long the controller waits for a request before it falls to the safe levels. The console
/// polls the status every second and each device job feeds it as it starts and ends; 3 s was
/// missed by a live console on a loaded 2-core machine (a wizard step's device job outlasted it,
/// and the lights went off mid-calibration), so ten missed polls trip it: the lights go safe
/// within 10 s of the host's death.
pub const WATCHDOG_TIMEOUT: Duration = Duration::from_secs(10);

/// A controller whose reports go to a device-state store.
pub struct TrackedLight<L: LightController> {
    inner: L,
    store: DeviceStore,
}

/// Requests after which the levels must be read back.
fn changes_levels(r: &Request) -> bool {
    matches!(
        r,
        Request::SetLevel { .. }
            | Request::SetAll(_)
            | Request::AllOff
            | Request::SetMax { .. }
            | Request::StrobeArm(_)
            | Request::StrobeStep
            | Request::StrobeStop
            | Request::Watchdog { .. }
    )
}

impl<L: LightController> TrackedLight<L> {
    /// Wraps `inner`; nothing is sent yet.
    pub fn new(inner: L, store: DeviceStore) -> Self {
        TrackedLight { inner, store }
    }

    /// Wraps `inner`, arms its watchdog (`timeout`, falling to [`SAFE_LEVELS`]) and reads the
    /// levels back.
    pub fn connect(inner: L, store: DeviceStore, timeout: Duration) -> Result<Self, LightError> {
        let mut t = Self::new(inner, store);
        t.watchdog(timeout, SAFE_LEVELS)?;
        Ok(t)
    }

    pub fn store(&self) -> &DeviceStore {
        &self.store
    }

    pub fn inner(&self) -> &L {
        &self.inner
    }

    pub fn inner_mut(&mut self) -> &mut L {
        &mut self.inner
    }

    /// Sets the safe levels explicitly (a clean exit does not wait for the watchdog).
    pub fn make_safe(&mut self) -> Result<(), LightError> {
        self.set_all(SAFE_LEVELS)
    }

    fn read_back(&mut self) {
        match self.inner.transact(&Request::GetLevels) {
            Ok(Reply::Levels(l)) => {
                let s = self.inner.segments().to_segments(&l);
                self.store.publish_light_levels(Some(s));
            }
            Ok(other) => tracing::warn!("light read-back: unexpected reply {other:?}"),
            Err(e) => {
                tracing::warn!("light read-back failed: {e}");
                // Applied or not: unknown until the controller reports.
                self.store.publish_light_levels(None);
            }
        }
    }
}

/// A read-only view of the link (its statistics, what the host believes): requests still go
/// through the tracked controller, so every change is read back.
impl<L: LightController> std::ops::Deref for TrackedLight<L> {
    type Target = L;
    fn deref(&self) -> &L {
        &self.inner
    }
}

impl<L: LightController> LightController for TrackedLight<L> {
    fn transact(&mut self, request: &Request) -> Result<Reply, LightError> {
        let result = self.inner.transact(request);
        match &result {
            Ok(Reply::Levels(l)) => {
                let s = self.inner.segments().to_segments(l);
                self.store.publish_light_levels(Some(s));
            }
            Ok(Reply::Status(st)) => {
                let map = self.inner.segments();
                let mut levels = SegmentLevels::OFF;
                for seg in super::Segment::ALL {
                    levels[seg] = st
                        .channels()
                        .get(map.channel(seg) as usize)
                        .map_or(0, |c| c.level);
                }
                self.store.publish_light_status(*st, levels);
            }
            // A refusal may still leave the device clamped; an error may have been applied:
            // read back either way.
            _ if changes_levels(request) => self.read_back(),
            _ => {}
        }
        result
    }

    fn segments(&self) -> SegmentMap {
        self.inner.segments()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::device::light::{MockLightController, Segment};

    #[test]
    fn every_change_is_read_back_into_the_store() {
        let store = DeviceStore::new();
        let mut light = TrackedLight::connect(
            MockLightController::default(),
            store.clone(),
            WATCHDOG_TIMEOUT,
        )
        .unwrap();
        light.set(Segment::North, 9).unwrap();
        assert_eq!(store.snapshot().light_levels().unwrap()[Segment::North], 9);
        light.set_all(SegmentLevels::new(1, 2, 3, 4, 5)).unwrap();
        assert_eq!(
            store.snapshot().light_levels(),
            Some(SegmentLevels::new(1, 2, 3, 4, 5))
        );
        // A refused level (above the steps) leaves what the device has.
        assert!(light.set(Segment::East, 200).is_err());
        assert_eq!(store.snapshot().light_levels().unwrap()[Segment::East], 2);
        let st = light.status().unwrap();
        assert!(st.flags & firmware_protocol::Status::WATCHDOG_ENABLED != 0);
        light.make_safe().unwrap();
        assert_eq!(store.snapshot().light_levels(), Some(SAFE_LEVELS));
    }
}
