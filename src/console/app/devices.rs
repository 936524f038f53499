//! The camera and light panels' device calls: every change goes to the device and the panels
//! show what the device-state store read back, never a value of their own.

use crate::device::camera::{Feature, FeatureMode};
use crate::device::light::{LightController, Segment};

use super::{App, Done};
use crate::console::action::Focus;
use crate::console::devices::Rig;
use crate::console::panels::light::SELECTION;
use crate::console::state::CameraRow;
use crate::device::camera::{CameraError, CameraHandle};

impl App {
    // ---- camera -----------------------------------------------------------------------------

    /// Reads every present feature back from the camera (one device-thread round trip) into
    /// the store, and the panels from it.
    pub fn refresh_camera(&mut self) {
        if let Err(e) = self.home().camera.read_back_all() {
            self.state.error(format!("camera features: {e}"));
        }
        self.sync_from_store();
    }

    /// Redraws the panels' device values from the device-state store when it changed: the
    /// panels never keep a setting of their own, whoever changed it (a key, the wizard, a
    /// profile, a reconnect).
    pub fn sync_from_store(&mut self) {
        let revision = self.store.revision();
        if self.synced_revision == Some(revision) {
            return;
        }
        self.synced_revision = Some(revision);
        let snap = self.store.snapshot();
        let errors: std::collections::HashMap<Feature, String> = self
            .state
            .camera_rows
            .iter()
            .filter_map(|r| r.error.clone().map(|e| (r.feature, e)))
            .collect();
        self.state.camera_rows = snap
            .features
            .iter()
            .map(|f| CameraRow {
                feature: f.feature,
                info: f.info,
                claimed: f.claimed,
                raw: f.raw,
                absolute: f.absolute,
                mode: f.mode,
                quirk: f.quirk.clone(),
                error: errors.get(&f.feature).cloned(),
            })
            .collect();
        self.state.camera_selected = self
            .state
            .camera_selected
            .min(self.state.camera_rows.len().saturating_sub(1));
        match snap.light.levels {
            Some(l) => self.state.light.levels = l,
            None => {
                self.state.light.error = Some("levels unknown until the controller reports".into())
            }
        }
        if snap.light.status.is_some() {
            self.state.light.status = snap.light.status;
        }
        self.state.settings_profile = snap.profile.clone();
        self.update_exposure();
    }

    /// The exposure the speed guard uses: the shutter's absolute value, else the simulated
    /// sensor's, else unknown.
    pub(super) fn update_exposure(&mut self) {
        let shutter = self
            .state
            .camera_rows
            .iter()
            .find(|r| r.feature == Feature::Shutter)
            .and_then(|r| r.absolute);
        self.state.exposure_s =
            shutter.or_else(|| self.mock.as_ref().map(|m| m.sensor_state().exposure_s));
        if let Some(fps) = self
            .state
            .camera_rows
            .iter()
            .find(|r| r.feature == Feature::FrameRate)
            .and_then(|r| r.absolute)
        {
            self.nominal_fps = fps;
        }
    }

    pub(super) fn step_selected(&mut self, direction: i64, coarse: bool) {
        // A step goes from what the device has now, whoever set it last.
        self.sync_from_store();
        match self.state.focus {
            Focus::Camera => {
                let i = self.state.camera_selected;
                let Some(row) = self.state.camera_rows.get(i) else {
                    return;
                };
                let span = row.info.raw_max.saturating_sub(row.info.raw_min) as i64;
                let step = if coarse {
                    (span / 20).max(1)
                } else {
                    (span / 1000).max(1)
                };
                let current = row.raw.unwrap_or(row.info.raw_min) as i64;
                let target = (current + direction * step)
                    .clamp(row.info.raw_min as i64, row.info.raw_max as i64)
                    as u32;
                self.set_raw(i, target);
            }
            Focus::Light => {
                let s = SELECTION[self.state.light_selected.min(SELECTION.len() - 1)];
                let top = self.state.light.steps.saturating_sub(1) as i64;
                let step = if coarse { 4 } else { 1 };
                let level =
                    (self.state.light.levels[s] as i64 + direction * step).clamp(0, top) as u8;
                self.set_light(s, level);
            }
            Focus::Preview => {}
        }
    }

    /// Sets a feature's raw value and shows what the camera reads back.
    pub fn set_raw(&mut self, index: usize, raw: u32) {
        let Some(feature) = self.state.camera_rows.get(index).map(|r| r.feature) else {
            return;
        };
        let what = format!("{feature} = {raw}");
        self.feature_job(index, what, move |camera| camera.set_raw(feature, raw));
    }

    /// A camera feature call as a device job; the row then shows what the camera read back.
    fn feature_job(
        &mut self,
        index: usize,
        what: String,
        call: impl FnOnce(&mut CameraHandle) -> Result<(), CameraError> + Send + 'static,
    ) {
        let name = what.clone();
        self.device(
            &name,
            Box::new(move |rig: &mut Rig| -> Done {
                let result = call(&mut rig.camera).map_err(|e| e.to_string());
                Box::new(move |app: &mut App| app.feature_result(index, result, &what))
            }),
        );
    }

    pub(super) fn feature_result(&mut self, index: usize, result: Result<(), String>, what: &str) {
        // The handle read the feature back after the call; the row shows that.
        self.sync_from_store();
        let Some(row) = self.state.camera_rows.get_mut(index) else {
            return;
        };
        match result {
            Ok(()) => {
                row.error = None;
                let back = crate::console::panels::camera::value_text(row);
                self.state.info(format!("{what}: read back {back}"));
            }
            Err(e) => {
                row.error = Some(e.clone());
                self.state.error(e);
            }
        }
    }

    pub(super) fn toggle_mode(&mut self, mode: FeatureMode) {
        if self.state.focus != Focus::Camera {
            return;
        }
        let i = self.state.camera_selected;
        let Some(row) = self.state.camera_rows.get(i) else {
            return;
        };
        let feature = row.feature;
        let target = if row.mode == Some(mode) && mode == FeatureMode::Auto {
            FeatureMode::Manual
        } else {
            mode
        };
        let what = format!("{feature} {}", target.name());
        self.feature_job(i, what, move |camera| {
            camera.set_feature_mode(feature, target)
        });
    }

    pub(super) fn apply_typed(&mut self, typed: &str) {
        match self.state.focus {
            Focus::Camera => {
                let i = self.state.camera_selected;
                let Some(row) = self.state.camera_rows.get(i).cloned() else {
                    return;
                };
                // One meaning for a typed value everywhere (`5` is 5 ms, `raw:5`, `6dB`), and
                // range errors in the unit typed: `device::camera::units`.
                let setting = crate::device::camera::TypedValue::parse(typed)
                    .and_then(|v| v.resolve(row.feature, &row.info));
                let what = format!("{} = {typed}", row.feature);
                let feature = row.feature;
                match setting {
                    Ok(crate::device::camera::Setting::Absolute(abs)) => {
                        self.feature_job(i, what, move |c| c.set_absolute(feature, abs))
                    }
                    Ok(crate::device::camera::Setting::Raw(raw)) => {
                        self.feature_job(i, what, move |c| c.set_raw(feature, raw))
                    }
                    Err(e) => self.feature_result(i, Err(e.to_string()), &what),
                }
            }
            Focus::Light => {
                let s = SELECTION[self.state.light_selected.min(SELECTION.len() - 1)];
                match typed.trim().parse::<u8>() {
                    Ok(level) => self.set_light(s, level),
                    Err(_) => self.state.error(format!("`{typed}` is not a light level")),
                }
            }
            Focus::Preview => {}
        }
    }

    // ---- light ------------------------------------------------------------------------------

    /// Sets one segment and shows what the controller reports back.
    pub fn set_light(&mut self, segment: Segment, level: u8) {
        self.light_job(format!("{segment} = {level}"), move |light| {
            light.set(segment, level)
        });
    }

    /// A light call's outcome (`read`: why the levels could not be read back after it), shown
    /// with what the controller reports.
    pub(super) fn light_done(
        &mut self,
        r: Result<(), crate::device::light::LightError>,
        read: Option<String>,
        what: &str,
    ) {
        self.sync_from_store();
        match r {
            Ok(()) => {
                self.state.light.error = read;
                let back = self.state.light.levels;
                self.state.info(format!(
                    "{what}: read back N{} E{} S{} W{} R{}",
                    back[Segment::North],
                    back[Segment::East],
                    back[Segment::South],
                    back[Segment::West],
                    back[Segment::Ring]
                ));
            }
            Err(e) => {
                self.state.light.error = Some(e.to_string());
                self.state.error(format!("light: {e}"));
            }
        }
    }

    /// Reads levels (and, with `identify`, the controller's identity) back.
    pub fn refresh_light(&mut self, identify: bool) {
        if identify {
            match self.home().light.identify() {
                Ok(id) => {
                    self.state.light.steps = id.steps;
                    self.state.light.controller = format!(
                        "{} fw {}.{}.{}",
                        id.model(),
                        id.firmware[0],
                        id.firmware[1],
                        id.firmware[2]
                    );
                }
                Err(e) => self.state.light.error = Some(e.to_string()),
            }
        }
        // The tracked controller publishes both replies to the store.
        if let Err(e) = self.home().light.get() {
            self.state.light.error = Some(e.to_string());
        }
        if let Err(e) = self.home().light.status() {
            self.state.light.error = Some(e.to_string());
        }
        self.sync_from_store();
    }
}
