//! Saving: the settings in force for `settings.toml` (from the device-state store), the save
//! itself, the save after a signal, and the shutdown that leaves the lights safe.

use super::{App, EXPORT_TIMEOUT};
use crate::console::session::{
    save_session, CameraSettings, FeatureSetting, LightSettings, SavedSession, ScannerSettings,
    SessionSettings,
};
use crate::console::speed::blur_delta_px;
use crate::console::ConsoleError;

impl App {
    // ---- saving -----------------------------------------------------------------------------

    /// The settings in force, for `settings.toml`: what the device-state store holds (the
    /// devices' read-backs), never a panel's copy.
    pub fn settings(&self) -> SessionSettings {
        let snap = self.store.snapshot();
        let features = snap
            .features
            .iter()
            .map(|r| {
                (
                    r.feature.name().to_string(),
                    FeatureSetting {
                        raw: r.raw,
                        absolute: r.absolute,
                        unit: r
                            .info
                            .absolute
                            .map(|a| a.unit.symbol().to_string())
                            .unwrap_or_default(),
                        mode: r.mode.map_or("unknown", |m| m.name()).to_string(),
                    },
                )
            })
            .collect();
        let levels = snap
            .light
            .levels
            .map(|l| l.iter().map(|(s, l)| (s.name().to_string(), l)).collect())
            .unwrap_or_default();
        let exposure = self.state.exposure_s;
        SessionSettings {
            saved: humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string(),
            devices: self.state.devices.clone(),
            profile: snap.profile.clone(),
            scanner: ScannerSettings {
                px_per_mm: self.state.px_per_mm,
                dpi: self.state.px_per_mm * 25.4,
                exposure_s: exposure,
                max_speed_mm_s: exposure
                    .filter(|e| *e > 0.0)
                    .map(|e| blur_delta_px(self.state.format) / e / self.state.px_per_mm),
            },
            camera: CameraSettings {
                identity: self.identity.clone(),
                profile: self.state.camera_profile.clone(),
                mode: self.state.frame_size.0.to_string()
                    + "x"
                    + &self.state.frame_size.1.to_string()
                    + " "
                    + self.state.format.name(),
                features,
            },
            light: LightSettings {
                controller: self.state.light.controller.clone(),
                levels,
            },
            engine: self.config.clone(),
        }
    }

    /// Saves the session; the outcome is also shown on the bottom bar.
    pub fn save(&mut self) -> Result<SavedSession, ConsoleError> {
        let result = self.try_save();
        match &result {
            Ok(s) => {
                self.state.unsaved = false;
                self.state.last_save = Some(s.dir.clone());
                self.state.info(format!(
                    "saved {}x{} mosaic, {} poses to {}",
                    s.size.0,
                    s.size.1,
                    s.frames,
                    s.dir.display()
                ));
            }
            Err(e) => self.state.error(format!("save failed: {e}")),
        }
        result
    }

    pub(super) fn try_save(&mut self) -> Result<SavedSession, ConsoleError> {
        let settings = self.settings();
        let engine = self
            .engine
            .as_ref()
            .ok_or(ConsoleError::EngineTimeout { seconds: 0.0 })?;
        // The scan's session is finished at the saved frame and the files go beside it.
        let export =
            engine
                .export_finishing(EXPORT_TIMEOUT)
                .ok_or(ConsoleError::EngineTimeout {
                    seconds: EXPORT_TIMEOUT.as_secs_f64(),
                })?;
        match &export.session {
            Some(dir) => {
                let saved = crate::console::session::save_session_into(
                    dir,
                    &export.canvas,
                    &export.poses,
                    &settings,
                )?;
                // Finished only now that its files are written: a failed save leaves the scan
                // session unfinished, and the next start offers to restore it.
                crate::session::mark_finished(dir).map_err(|e| ConsoleError::Io {
                    path: dir.clone(),
                    message: e.to_string(),
                })?;
                Ok(saved)
            }
            None => save_session(&self.sessions, &export.canvas, &export.poses, &settings),
        }
    }

    /// After SIGINT / SIGTERM / SIGHUP, a hang-up or a failed terminal (`signal` 0): saves an
    /// unsaved mosaic (there is no one to ask).
    pub fn save_on_signal(&mut self, signal: i32) {
        // Paused first: frames after the save would otherwise open a new session folder.
        if let Some(engine) = &self.engine {
            engine.set_mosaicking(false);
            self.state.mosaicking = false;
            // Frames pasted since the last tick read the reports (a tick reads them before the
            // snapshot, so the screen can show a mosaic whose reports are still queued): once
            // the engine has taken the pause, their reports are all sent; read them here.
            let synced = engine.sync(EXPORT_TIMEOUT);
            let pasted = engine.reports().filter(|r| r.pasted).count();
            tracing::debug!(
                signal,
                synced,
                pasted,
                unsaved = self.state.unsaved,
                "exit: looking for unsaved work"
            );
            if pasted > 0 {
                self.state.unsaved = true;
            }
        }
        if self.state.unsaved {
            tracing::info!(signal, "saving the unsaved mosaic before exiting");
            let _ = self.save();
        }
    }

    /// Stops the engine and capture (the engine writes the final checkpoint and finishes the
    /// open session) and sets the lights to their safe levels. Safe to call twice.
    pub fn shutdown(&mut self) {
        // Keys after a quit are moot; device jobs already asked for (a restore) still run.
        self.keys.clear();
        self.settle();
        if let Some(engine) = self.engine.take() {
            engine.stop(self.home());
        }
        if !self.lights_safe {
            match self.home().make_lights_safe() {
                Ok(()) => {
                    self.lights_safe = true;
                    tracing::info!("lights set to their safe levels");
                }
                // The watchdog still takes them there once the host stops talking.
                Err(e) => tracing::error!("setting the lights safe: {e}"),
            }
        }
    }
}
