//! The console's end of the capture -> engine pipeline: a capture thread moves frames from the
//! camera's stream into the engine's drop-oldest queue (counting them), the engine runs on its own
//! thread, and the console only sends commands and takes the newest snapshot, never blocking.
//! With [`EngineLink::start_journalled`] every scan is a crash-safe session in the sessions
//! folder, journalled and checkpointed on the engine's side ([`crate::scanner::live`]); a scan
//! killed earlier and recovered goes on in its own session folder.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use crate::imaging::{DemosaicMethod, FlatField, Frame, FramePipeline};
use crate::mosaic::{Engine, EngineConfig, FrameReport};
use crate::scanner::live::{EngineCommand, EngineHandle, JournalOptions, MosaicExport, Snapshot};
use crate::session::{Recovered, ScanSession, SessionOptions};
use crate::stream::{drop_oldest, Latest};

use super::devices::Rig;
use super::ConsoleError;

/// Frames queued between capture and engine before the oldest is dropped.
pub const ENGINE_QUEUE: usize = 2;

/// Counters for the status panel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LinkStats {
    /// Frames the capture thread handed to the engine queue.
    pub captured: u64,
    pub frames_processed: u64,
    pub frames_lost: u64,
    pub frames_rejected: u64,
    /// Frames dropped because the engine fell behind (both queues).
    pub queue_dropped: u64,
    /// Frames the camera or bus lost (sequence gaps).
    pub camera_dropped: u64,
    pub last_frame_us: u64,
    /// Scan-session checkpoints committed.
    pub checkpoints: u64,
    /// Scan-session writes that failed.
    pub session_errors: u64,
}

/// Where and how often a console scan is made crash-safe.
#[derive(Debug, Clone)]
pub struct JournalSetup {
    /// The sessions folder: one folder per scan.
    pub root: std::path::PathBuf,
    pub px_per_mm: Option<f64>,
    /// Devices, for `session.toml`.
    pub source: String,
    pub session: SessionOptions,
}

/// A running capture thread and engine.
pub struct EngineLink {
    engine: EngineHandle,
    capture: Option<JoinHandle<()>>,
    stop: Arc<AtomicBool>,
    captured: Arc<AtomicU64>,
    engine_queue_dropped: Arc<AtomicU64>,
    stream: crate::device::camera::FrameStream,
    frame_size: (u32, u32),
    /// A copy of the newest raw frame for the calibration wizard, while it asks for one.
    tap: Arc<Latest<Frame>>,
    tap_on: Arc<AtomicBool>,
    /// The stream recording in progress: the capture thread offers it every frame.
    recorder: Arc<Mutex<Option<crate::sequence::recorder::Recorder>>>,
    /// The capture thread leaves the camera's frames alone while set: a device job reads them
    /// itself (a strobed relief run needs every frame, in order).
    held: Arc<AtomicBool>,
}

impl EngineLink {
    /// Starts the camera streaming, the capture thread and the engine (paused).
    pub fn start(rig: &mut Rig, config: EngineConfig) -> Result<EngineLink, ConsoleError> {
        Self::start_with(rig, config, None)
    }

    /// As [`EngineLink::start`], continuing onto a restored mosaic from the given pose (a killed
    /// scan recovered from its session folder).
    pub fn start_with(
        rig: &mut Rig,
        config: EngineConfig,
        restored: Option<(crate::mosaic::Canvas, crate::geometry::Pose)>,
    ) -> Result<EngineLink, ConsoleError> {
        Self::start_inner(rig, config, restored).map(|(link, _)| link)
    }

    /// As [`EngineLink::start_with`], with every scan journalled and checkpointed under
    /// `journal.root`. A recovered session (`restored`) is continued in its own folder: its
    /// mosaic and poses are the engine's, its journal is appended to, its next checkpoint builds
    /// on the recovered one.
    pub fn start_journalled(
        rig: &mut Rig,
        config: EngineConfig,
        restored: Option<(Recovered, crate::geometry::Pose)>,
        journal: JournalSetup,
    ) -> Result<EngineLink, ConsoleError> {
        let (resume, canvas) = match restored {
            Some((r, pose)) => {
                let poses: Vec<_> = r
                    .poses
                    .iter()
                    .map(|row| (row.sequence, row.pose, row.status))
                    .collect();
                let session = match ScanSession::resume(&r.dir, &r, journal.session) {
                    Ok(s) => Some((s, poses)),
                    Err(e) => {
                        tracing::warn!(
                            "cannot continue the recovered session {}: {e}; a new one starts",
                            r.dir.display()
                        );
                        None
                    }
                };
                (session, Some((r.canvas, pose)))
            }
            None => (None, None),
        };
        let (link, applied) = Self::start_inner(rig, config, canvas)?;
        link.set_journal(Some(JournalOptions {
            root: journal.root,
            px_per_mm: journal.px_per_mm,
            source: journal.source,
            session: journal.session,
            // The recovered tiles are the engine's only if the mosaic was taken over.
            resume: resume.filter(|_| applied),
        }));
        Ok(link)
    }

    fn start_inner(
        rig: &mut Rig,
        config: EngineConfig,
        restored: Option<(crate::mosaic::Canvas, crate::geometry::Pose)>,
    ) -> Result<(EngineLink, bool), ConsoleError> {
        let mode = rig.camera.current_mode().map_err(ConsoleError::Camera)?;
        let mut engine =
            Engine::new(config, mode.width, mode.height).map_err(ConsoleError::Engine)?;
        let mut applied = false;
        if let Some((canvas, pose)) = restored {
            if canvas.tile_size() == engine.canvas().tile_size() {
                *engine.canvas_mut() = canvas;
                engine.resume_at(pose);
                applied = true;
            } else {
                tracing::warn!("restored mosaic has another tile size; starting a new one");
            }
        }
        let (tx, rx) = drop_oldest(ENGINE_QUEUE);
        let stream = rig.camera.stream();
        let handle = EngineHandle::spawn_recycling(
            engine,
            FramePipeline::new(DemosaicMethod::Bilinear, None),
            rx,
            stream.recycler(),
        );
        handle.send(EngineCommand::Pause);
        rig.camera.start().map_err(ConsoleError::Camera)?;
        let stop = Arc::new(AtomicBool::new(false));
        let captured = Arc::new(AtomicU64::new(0));
        let dropped = Arc::new(AtomicU64::new(0));
        let tap = Arc::new(Latest::new());
        let tap_on = Arc::new(AtomicBool::new(false));
        let (s, c, d, st) = (
            stop.clone(),
            captured.clone(),
            dropped.clone(),
            stream.clone(),
        );
        let (tp, tp_on) = (tap.clone(), tap_on.clone());
        let recorder = Arc::new(Mutex::new(None::<crate::sequence::recorder::Recorder>));
        let rec = recorder.clone();
        let held = Arc::new(AtomicBool::new(false));
        let hold = held.clone();
        let capture = std::thread::Builder::new()
            .name("brushcam-capture".into())
            .spawn(move || {
                while !s.load(Ordering::Acquire) {
                    if hold.load(Ordering::Acquire) {
                        // Lent to a device job: woken when it is handed back.
                        std::thread::park_timeout(Duration::from_millis(50));
                        continue;
                    }
                    match st.recv_timeout(Duration::from_millis(50)) {
                        Ok(frame) => {
                            c.fetch_add(1, Ordering::Relaxed);
                            if tp_on.load(Ordering::Acquire) {
                                tp.publish(frame.clone());
                            }
                            // Never waits: a full recorder queue counts a drop.
                            if let Some(r) = rec.lock().unwrap_or_else(|e| e.into_inner()).as_ref()
                            {
                                r.offer(frame.clone());
                            }
                            if let Some(old) = tx.send(frame) {
                                d.fetch_add(1, Ordering::Relaxed);
                                st.recycle(old);
                            }
                        }
                        Err(crate::stream::RecvError::Timeout) => {}
                        Err(crate::stream::RecvError::Closed) => break,
                    }
                }
            })
            .map_err(|e| ConsoleError::Terminal {
                message: format!("cannot start the capture thread: {e}"),
            })?;
        Ok((
            EngineLink {
                engine: handle,
                capture: Some(capture),
                stop,
                captured,
                engine_queue_dropped: dropped,
                stream,
                frame_size: (mode.width, mode.height),
                tap,
                tap_on,
                recorder,
                held,
            },
            applied,
        ))
    }

    /// Turns crash-safe scan sessions on (or off, finishing the open one).
    pub fn set_journal(&self, options: Option<JournalOptions>) {
        self.engine
            .send(EngineCommand::Journal(options.map(Box::new)));
    }

    /// The open scan session's folder, if one is open.
    pub fn session_dir(&self) -> Option<std::path::PathBuf> {
        self.engine
            .stats
            .session_dir
            .lock()
            .ok()
            .and_then(|d| d.clone())
    }

    /// A copy of the mosaic and the pose log, the open scan session finished at that frame (its
    /// folder is in the export), waiting up to `timeout`.
    pub fn export_finishing(&self, timeout: Duration) -> Option<MosaicExport> {
        let (tx, rx) = crossbeam_channel::bounded(1);
        if !self.engine.send(EngineCommand::ExportFinishing(tx)) {
            return None;
        }
        rx.recv_timeout(timeout).ok()
    }

    /// Starts or stops copying raw frames for the calibration wizard.
    pub fn set_frame_tap(&self, on: bool) {
        self.tap_on.store(on, Ordering::Release);
        if !on {
            let _ = self.tap.take();
        }
    }

    /// The tap itself, for a reader on another thread (the wizard's device jobs): `take()` is
    /// [`EngineLink::tapped_frame`].
    pub fn tap(&self) -> Arc<Latest<Frame>> {
        self.tap.clone()
    }

    /// The newest raw frame copied since the last call (see [`EngineLink::set_frame_tap`]).
    pub fn tapped_frame(&self) -> Option<Frame> {
        self.tap.take()
    }

    /// Replaces the engine's flat-field correction (a calibration profile's gain map).
    pub fn set_flat_field(&self, flat: Option<FlatField>) {
        self.engine.send(EngineCommand::SetFlatField(flat));
    }

    /// Replaces the engine's lens correction (a calibration profile's `[lens]`, as a remap
    /// table built once: the frame path only looks it up).
    pub fn set_lens(&self, map: Option<crate::imaging::UndistortMap>) {
        self.engine.send(EngineCommand::SetLens(map));
    }

    pub fn frame_size(&self) -> (u32, u32) {
        self.frame_size
    }

    pub fn set_mosaicking(&self, on: bool) {
        self.engine.send(if on {
            EngineCommand::Resume
        } else {
            EngineCommand::Pause
        });
    }

    /// The camera was lost: the engine re-acquires the track on the mosaic with the next
    /// mosaicked frame (the scanner may have moved meanwhile).
    pub fn camera_lost(&self) {
        self.engine.send(EngineCommand::CameraLost);
    }

    pub fn reset(&self) {
        self.engine.send(EngineCommand::Reset);
    }

    pub fn preview_size(&self, width: u32, height: u32) {
        self.engine
            .send(EngineCommand::PreviewSize { width, height });
    }

    /// See [`EngineHandle::sync`].
    pub fn sync(&self, timeout: Duration) -> bool {
        self.engine.sync(timeout)
    }

    /// Reports that arrived since the last call.
    pub fn reports(&self) -> impl Iterator<Item = FrameReport> + '_ {
        self.engine.reports.try_iter()
    }

    /// The newest snapshot, if one arrived since the last take.
    pub fn take_snapshot(&self) -> Option<Snapshot> {
        self.engine.snapshot.take()
    }

    pub fn stats(&self) -> LinkStats {
        let s = &self.engine.stats;
        let cam = self.stream.stats();
        LinkStats {
            captured: self.captured.load(Ordering::Relaxed),
            frames_processed: s.frames_processed.load(Ordering::Relaxed),
            frames_lost: s.frames_lost.load(Ordering::Relaxed),
            frames_rejected: s.frames_rejected.load(Ordering::Relaxed),
            queue_dropped: cam.queue_dropped + self.engine_queue_dropped.load(Ordering::Relaxed),
            camera_dropped: cam.dropped,
            last_frame_us: s.last_frame_us.load(Ordering::Relaxed),
            checkpoints: s.checkpoints.load(Ordering::Relaxed),
            session_errors: s.session_errors.load(Ordering::Relaxed),
        }
    }

    /// A copy of the mosaic and the pose log, waiting up to `timeout`.
    pub fn export(&self, timeout: Duration) -> Option<MosaicExport> {
        self.engine.export(timeout)
    }

    /// Hands the capture thread a recorder, or takes it back (`None`); returns the one that
    /// was recording.
    pub fn set_recorder(
        &self,
        recorder: Option<crate::sequence::recorder::Recorder>,
    ) -> Option<crate::sequence::recorder::Recorder> {
        let mut slot = self.recorder.lock().unwrap_or_else(|e| e.into_inner());
        std::mem::replace(&mut *slot, recorder)
    }

    /// Lends the camera's frames to a device job (`true`) or takes them back: while lent, the
    /// capture thread takes none (the engine sees a gap, as after a drop).
    pub fn lend_frames(&self, lent: bool) {
        self.held.store(lent, Ordering::Release);
        if !lent {
            if let Some(t) = &self.capture {
                t.thread().unpark();
            }
        }
    }

    pub fn is_recording(&self) -> bool {
        self.recorder
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .is_some()
    }

    /// Frames written and dropped by the recording in progress.
    pub fn recording_counts(&self) -> Option<(u64, u64)> {
        let slot = self.recorder.lock().unwrap_or_else(|e| e.into_inner());
        slot.as_ref().map(|r| (r.written(), r.dropped()))
    }

    /// Stops capture and the engine, and the camera stream.
    pub fn stop(mut self, rig: &mut Rig) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.capture.take() {
            let _ = t.join();
        }
        if let Some(r) = self.set_recorder(None) {
            match r.finish() {
                Ok(s) => tracing::info!("recorded {} frames ({} dropped)", s.written, s.dropped),
                Err(e) => tracing::error!("recording: {e}"),
            }
        }
        if let Err(e) = rig.camera.stop() {
            tracing::warn!("stopping the camera: {e}");
        }
        self.engine.stop();
    }
}
