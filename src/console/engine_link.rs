//! The console's end of the capture -> engine pipeline: a capture thread moves frames from the
//! camera's stream into the engine's drop-oldest queue (counting them), the engine runs on its own
//! thread, and the console only sends commands and takes the newest snapshot, never blocking.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use crate::imaging::{DemosaicMethod, FlatField, Frame, FramePipeline};
use crate::mosaic::runner::{EngineCommand, EngineHandle, MosaicExport, Snapshot};
use crate::mosaic::{Engine, EngineConfig, FrameReport};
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
        let mode = rig.camera.current_mode().map_err(ConsoleError::Camera)?;
        let mut engine =
            Engine::new(config, mode.width, mode.height).map_err(ConsoleError::Engine)?;
        if let Some((canvas, pose)) = restored {
            if canvas.tile_size() == engine.canvas().tile_size() {
                *engine.canvas_mut() = canvas;
                engine.resume_at(pose);
            } else {
                tracing::warn!("restored mosaic has another tile size; starting a new one");
            }
        }
        let (tx, rx) = drop_oldest(ENGINE_QUEUE);
        let handle = EngineHandle::spawn(
            engine,
            FramePipeline::new(DemosaicMethod::Bilinear, None),
            rx,
        );
        handle.send(EngineCommand::Pause);
        rig.camera.start().map_err(ConsoleError::Camera)?;
        let stream = rig.camera.stream();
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
        let capture = std::thread::Builder::new()
            .name("brushcam-capture".into())
            .spawn(move || {
                while !s.load(Ordering::Acquire) {
                    match st.recv_timeout(Duration::from_millis(50)) {
                        Ok(frame) => {
                            c.fetch_add(1, Ordering::Relaxed);
                            if tp_on.load(Ordering::Acquire) {
                                tp.publish(frame.clone());
                            }
                            if tx.send(frame).is_some() {
                                d.fetch_add(1, Ordering::Relaxed);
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
        Ok(EngineLink {
            engine: handle,
            capture: Some(capture),
            stop,
            captured,
            engine_queue_dropped: dropped,
            stream,
            frame_size: (mode.width, mode.height),
            tap,
            tap_on,
        })
    }

    /// Starts or stops copying raw frames for the calibration wizard.
    pub fn set_frame_tap(&self, on: bool) {
        self.tap_on.store(on, Ordering::Release);
        if !on {
            let _ = self.tap.take();
        }
    }

    /// The newest raw frame copied since the last call (see [`EngineLink::set_frame_tap`]).
    pub fn tapped_frame(&self) -> Option<Frame> {
        self.tap.take()
    }

    /// Replaces the engine's flat-field correction (a calibration profile's gain map).
    pub fn set_flat_field(&self, flat: Option<FlatField>) {
        self.engine.send(EngineCommand::SetFlatField(flat));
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

    pub fn reset(&self) {
        self.engine.send(EngineCommand::Reset);
    }

    pub fn preview_size(&self, width: u32, height: u32) {
        self.engine
            .send(EngineCommand::PreviewSize { width, height });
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
        }
    }

    /// A copy of the mosaic and the pose log, waiting up to `timeout`.
    pub fn export(&self, timeout: Duration) -> Option<MosaicExport> {
        self.engine.export(timeout)
    }

    /// Stops capture and the engine, and the camera stream.
    pub fn stop(mut self, rig: &mut Rig) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.capture.take() {
            let _ = t.join();
        }
        if let Err(e) = rig.camera.stop() {
            tracing::warn!("stopping the camera: {e}");
        }
        self.engine.stop();
    }
}
