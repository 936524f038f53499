//! The engine side of the console: starting capture and the engine thread (restoring killed
//! scans, applying the active profile) and folding reports, snapshots and rates in on every tick.

use std::time::Instant;

use super::{App, RateMark, LIGHT_POLL, RATE_WINDOW};

/// A device job out longer than this is named on the bar (shorter ones would only flicker).
const BUSY_SHOWN: std::time::Duration = std::time::Duration::from_millis(300);
use crate::console::component::OverlayHost;
use crate::console::engine_link::EngineLink;
use crate::console::state::LiveImage;
use crate::console::ConsoleError;

impl App {
    /// Starts capture and the engine thread (paused: the live view and histogram run, mosaicking
    /// waits for Space).
    pub fn start_engine(&mut self) -> Result<(), ConsoleError> {
        let restored = self.restore_killed_sessions();
        // Every scan is a crash-safe session in the sessions folder (a restored one goes on in
        // its own); the engine thread journals and checkpoints it.
        let journal = crate::console::engine_link::JournalSetup {
            root: self.sessions.clone(),
            px_per_mm: Some(self.state.px_per_mm),
            source: format!("brushcam console: {}", self.state.devices),
            session: crate::session::SessionOptions {
                checkpoint_every: self.checkpoint_every,
                ..crate::session::SessionOptions::default()
            },
        };
        let config = self.config.clone();
        let link = EngineLink::start_journalled(self.home(), config, restored, journal)?;
        self.state.frame_size = link.frame_size();
        self.apply_active_calibration(&link);
        self.engine = Some(link);
        Ok(())
    }

    /// Applies the active calibration profile in full (camera settings, lights, gain map), if
    /// there is one and it was taken with this camera model in this video mode; otherwise says
    /// why it is not applied.
    pub(super) fn apply_active_calibration(&mut self, link: &EngineLink) {
        let Some(dir) = self.calibration.clone() else {
            return;
        };
        let Some(path) = crate::calibration::profile::active(&dir) else {
            return;
        };
        self.home();
        let Some(rig) = self.rig.home_mut() else {
            return;
        };
        let mut host = OverlayHost {
            rig,
            state: &mut self.state,
            engine: Some(link),
            jobs: &mut self.jobs,
        };
        // A device job: the first screen is drawn while the profile goes onto the devices.
        crate::console::panels::settings::apply_profile(&mut host, &path, true);
        self.start_jobs();
    }

    /// Recovers every scan session under the sessions folder that was killed mid-way
    /// (`crate::session`): each gets `recovered/mosaic.png` and `poses.csv`, and the newest one's
    /// mosaic, if its frame size matches the camera, is where mosaicking continues.
    pub(super) fn restore_killed_sessions(
        &mut self,
    ) -> Option<(crate::session::Recovered, crate::geometry::Pose)> {
        let mut restored = None;
        let frame = self
            .home()
            .camera
            .current_mode()
            .ok()
            .map(|m| (m.width, m.height));
        for dir in crate::session::unfinished_sessions(&self.sessions) {
            let result = crate::session::recover(&dir).and_then(|r| {
                crate::session::write_recovered(&r)?;
                Ok(r)
            });
            match result {
                Ok(r) => {
                    self.state.info(format!(
                        "restored killed scan {}: {} tiles, {} poses (recovered/ written)",
                        dir.display(),
                        r.canvas.tile_count(),
                        r.poses.len()
                    ));
                    let fits = frame == Some((r.info.frame_width, r.info.frame_height));
                    if let (true, Some(pose)) = (fits && r.canvas.bounds().is_some(), r.last_pose())
                    {
                        self.state.unsaved = true;
                        restored = Some((r, pose));
                    }
                }
                Err(e) => self
                    .state
                    .error(format!("cannot restore {}: {e}", dir.display())),
            }
        }
        restored
    }

    // ---- engine -----------------------------------------------------------------------------

    /// Folds in what arrived since the last tick: reports, the newest snapshot, camera events,
    /// rates and the light status. Never blocks.
    pub fn tick(&mut self, now: Instant) {
        // A finished device job's outcome, then the keys that waited for it.
        self.poll_jobs();
        self.state.devices_busy = self
            .rig
            .busy_for()
            .filter(|(_, d)| *d >= BUSY_SHOWN)
            .map(|(name, _)| name.to_string());
        if let Some(mut overlay) = self.overlay.take() {
            // The overlay runs with the devices home (a wizard lends them out for its steps).
            if let Some(rig) = self.rig.home_mut() {
                let mut host = OverlayHost {
                    rig,
                    state: &mut self.state,
                    engine: self.engine.as_ref(),
                    jobs: &mut self.jobs,
                };
                overlay.tick(&mut host);
            }
            self.overlay = Some(overlay);
            self.start_jobs();
        }
        self.sync_from_store();
        while let Ok(ev) = self.events.try_recv() {
            use crate::device::camera::CameraEvent;
            match ev {
                CameraEvent::Lost(e) | CameraEvent::Hung(e) => {
                    if let Some(engine) = &self.engine {
                        engine.camera_lost();
                    }
                    self.state.error(format!("{e} (x: reconnect)"))
                }
                CameraEvent::Corrupt(e) => tracing::debug!("{e}"),
                CameraEvent::Reconnected => self.state.info("camera reconnected"),
            }
        }
        if let Some(engine) = &self.engine {
            let radius = {
                let (w, h) = engine.frame_size();
                0.5 * (w as f64).hypot(h as f64)
            };
            let exposure = self.state.exposure_s.unwrap_or(0.0);
            for report in engine.reports() {
                if let Some(m) = report.motion {
                    self.state.telemetry.speed =
                        Some(self.speed.update(m, radius, self.nominal_fps, exposure));
                } else {
                    self.speed.reset();
                }
                if report.pasted {
                    self.state.unsaved = true;
                }
                if report.relocalised {
                    self.state.telemetry.relocalised_at = Some(report.index);
                }
                self.state.telemetry.report = Some(report);
            }
            if let Some(snap) = engine.take_snapshot() {
                self.state.snapshots += 1;
                self.state.mosaic_size = snap.overview.as_ref().map(|o| {
                    (
                        (o.width as f64 * o.scale).round() as u64,
                        (o.height as f64 * o.scale).round() as u64,
                    )
                });
                if snap.overview.is_some() || !self.state.mosaicking {
                    self.state.overview = snap.overview;
                }
                self.state.footprint = Some(snap.footprint);
                self.state.live =
                    snap.live
                        .map(|(width, height, rgb)| LiveImage { width, height, rgb });
                if snap.histogram.is_some() {
                    self.state.histogram = snap.histogram;
                }
                self.state.frame_size = snap.frame_size;
                self.state.mosaicking = !snap.paused;
                if self.state.telemetry.report.is_none() || snap.paused {
                    self.state.telemetry.report = Some(snap.report);
                }
            }
            crate::console::record::refresh(Some(engine), &mut self.state);
            let stats = engine.stats();
            let t = &mut self.state.telemetry;
            t.frames_processed = stats.frames_processed;
            t.frames_lost = stats.frames_lost;
            t.frames_rejected = stats.frames_rejected;
            t.queue_dropped = stats.queue_dropped;
            t.camera_dropped = stats.camera_dropped;
            t.last_frame_us = stats.last_frame_us;
            let mark = RateMark {
                at: now,
                captured: stats.captured,
                processed: stats.frames_processed,
                draws: self.draws,
            };
            match self.mark {
                None => self.mark = Some(mark),
                Some(m) if now.duration_since(m.at) >= RATE_WINDOW => {
                    let dt = now.duration_since(m.at).as_secs_f64();
                    t.capture_fps = (mark.captured - m.captured.min(mark.captured)) as f64 / dt;
                    t.engine_fps = (mark.processed - m.processed.min(mark.processed)) as f64 / dt;
                    t.preview_fps = (mark.draws - m.draws.min(mark.draws)) as f64 / dt;
                    self.mark = Some(mark);
                }
                Some(_) => {}
            }
        }
        if self
            .last_light_poll
            .is_none_or(|t| now.duration_since(t) >= LIGHT_POLL)
        {
            self.last_light_poll = Some(now);
            // Also what feeds the controller's watchdog while the console runs (a device job
            // feeds it as it starts, so a busy worker keeps it fed too).
            if self.rig.busy().is_none() && self.jobs.is_empty() {
                self.device(
                    "light status",
                    Box::new(|rig: &mut crate::console::devices::Rig| -> super::Done {
                        use crate::device::light::LightController;
                        let error = rig.light.status().err().map(|e| e.to_string());
                        Box::new(move |app: &mut App| {
                            if let Some(e) = error {
                                app.state.light.error = Some(e);
                            }
                        })
                    }),
                );
            }
        }
        self.sync_from_store();
    }

    /// Tells the engine the preview panel's size (in cells) when it or the zoom changed.
    pub fn preview_area(&mut self, cols: u16, rows: u16) {
        let want = self.state.view.overview_request(cols, rows);
        if self.requested_preview != Some(want) {
            if let Some(engine) = &self.engine {
                engine.preview_size(want.0, want.1);
                self.requested_preview = Some(want);
            }
        }
        // Keep the pan step in step with the view.
        if let Some(ov) = &self.state.overview {
            let cam = self.state.footprint.map_or((0.0, 0.0), |f| {
                (
                    f.iter().map(|p| p.0).sum::<f64>() / 4.0,
                    f.iter().map(|p| p.1).sum::<f64>() / 4.0,
                )
            });
            let _ = self.state.view.viewport(ov, cam, cols, rows);
        }
    }
}
