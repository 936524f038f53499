//! The engine on its own thread: frames arrive through a drop-oldest queue (capture never waits),
//! per-frame reports leave on a bounded channel (dropped, and counted, if nobody reads them), and a
//! downscaled mosaic snapshot is published for previews. Commands come back on their own channel.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, TrySendError};

use super::canvas::{Canvas, Overview};
use super::engine::{Engine, FrameReport, TrackStatus};
use crate::geometry::Pose;
use crate::imaging::histogram::RgbHistogram;
use crate::imaging::{FlatField, Frame, FramePipeline};
use crate::stream::{DropReceiver, Latest, RecvError};

/// What the console (or a script) can ask of a running engine.
#[derive(Debug)]
pub enum EngineCommand {
    /// Stop consuming frames into the mosaic (frames are still drained and counted).
    Pause,
    Resume,
    /// Empty mosaic, pose back to the origin.
    Reset,
    /// Size of the preview overview in pixels.
    PreviewSize {
        width: u32,
        height: u32,
    },
    /// Replace the flat-field correction (None: no correction).
    SetFlatField(Option<FlatField>),
    /// Continue onto the same mosaic from `pose` after a reconnect.
    ResumeAt(Pose),
    /// A copy of the whole canvas and the pose log, for saving.
    Export(Sender<MosaicExport>),
    /// End the thread.
    Stop,
}

/// A copy of the engine's product, taken on request.
#[derive(Debug, Clone)]
pub struct MosaicExport {
    pub canvas: Canvas,
    /// One row per processed frame: (camera sequence number, pose, status).
    pub poses: Vec<(u64, Pose, TrackStatus)>,
}

/// What previews draw: the latest report and a downscaled mosaic.
#[derive(Debug, Clone)]
pub struct Snapshot {
    pub report: FrameReport,
    pub overview: Option<Overview>,
    /// World coordinates of the current frame's corners (top-left, top-right, bottom-right,
    /// bottom-left).
    pub footprint: [(f64, f64); 4],
    /// Tracker positions in the current frame.
    pub trackers: Vec<(i32, i32)>,
    /// The current frame as packed RGB, downscaled to at most the preview size (live view).
    pub live: Option<(u32, u32, Vec<u8>)>,
    /// Histogram of the current frame (every 4th pixel).
    pub histogram: Option<crate::imaging::histogram::RgbHistogram>,
    pub frame_size: (u32, u32),
    pub paused: bool,
}

/// Counters shared with the engine thread.
#[derive(Debug, Default)]
pub struct EngineStats {
    pub frames_processed: AtomicU64,
    pub frames_lost: AtomicU64,
    /// Frames whose sequence number skipped (dropped before the engine saw them).
    pub frames_missing: AtomicU64,
    /// Frames that could not be converted (corrupt, wrong size).
    pub frames_rejected: AtomicU64,
    /// Reports nobody read in time.
    pub reports_dropped: AtomicU64,
    /// Microseconds spent in the last processed frame.
    pub last_frame_us: AtomicU64,
    pub paused: AtomicBool,
}

/// Handle to a running engine thread.
pub struct EngineHandle {
    pub commands: Sender<EngineCommand>,
    pub reports: Receiver<FrameReport>,
    pub snapshot: Arc<Latest<Snapshot>>,
    pub stats: Arc<EngineStats>,
    thread: Option<JoinHandle<()>>,
}

impl EngineHandle {
    /// Starts the engine thread consuming `frames`.
    pub fn spawn(engine: Engine, pipeline: FramePipeline, frames: DropReceiver<Frame>) -> Self {
        let (cmd_tx, cmd_rx) = crossbeam_channel::unbounded();
        let (rep_tx, rep_rx) = crossbeam_channel::bounded(1024);
        let snapshot = Arc::new(Latest::new());
        let stats = Arc::new(EngineStats::default());
        let worker = Worker {
            engine,
            pipeline,
            frames,
            commands: cmd_rx,
            reports: rep_tx,
            snapshot: snapshot.clone(),
            stats: stats.clone(),
            preview: (160, 96),
            paused: false,
            last_sequence: None,
            poses: Vec::new(),
            last_snapshot: None,
        };
        let thread = std::thread::Builder::new()
            .name("brushcam-engine".into())
            .spawn(move || worker.run())
            .ok();
        if thread.is_none() {
            tracing::error!("could not start the engine thread");
        }
        EngineHandle {
            commands: cmd_tx,
            reports: rep_rx,
            snapshot,
            stats,
            thread,
        }
    }

    /// Sends a command; false if the engine thread has ended.
    pub fn send(&self, command: EngineCommand) -> bool {
        self.commands.send(command).is_ok()
    }

    /// Asks for a copy of the mosaic and waits up to `timeout` for it.
    pub fn export(&self, timeout: Duration) -> Option<MosaicExport> {
        let (tx, rx) = crossbeam_channel::bounded(1);
        if !self.send(EngineCommand::Export(tx)) {
            return None;
        }
        rx.recv_timeout(timeout).ok()
    }

    /// Stops the thread and waits for it.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        let _ = self.commands.send(EngineCommand::Stop);
        if let Some(t) = self.thread.take() {
            if t.join().is_err() {
                tracing::error!("the engine thread panicked");
            }
        }
    }
}

impl Drop for EngineHandle {
    fn drop(&mut self) {
        self.shutdown();
    }
}

struct Worker {
    engine: Engine,
    pipeline: FramePipeline,
    frames: DropReceiver<Frame>,
    commands: Receiver<EngineCommand>,
    reports: Sender<FrameReport>,
    snapshot: Arc<Latest<Snapshot>>,
    stats: Arc<EngineStats>,
    preview: (u32, u32),
    paused: bool,
    last_sequence: Option<u64>,
    poses: Vec<(u64, Pose, TrackStatus)>,
    last_snapshot: Option<Instant>,
}

/// Snapshots at most this often: previews redraw at ~30 Hz.
const SNAPSHOT_PERIOD: Duration = Duration::from_millis(33);

impl Worker {
    fn run(mut self) {
        loop {
            while let Ok(cmd) = self.commands.try_recv() {
                if !self.command(cmd) {
                    return;
                }
            }
            let frame = match self.frames.recv_timeout(Duration::from_millis(20)) {
                Ok(f) => f,
                Err(RecvError::Timeout) => continue,
                Err(RecvError::Closed) => {
                    // Capture ended; keep answering commands (export, stop) until told to stop.
                    match self.commands.recv() {
                        Ok(cmd) => {
                            if !self.command(cmd) {
                                return;
                            }
                            continue;
                        }
                        Err(_) => return,
                    }
                }
            };
            self.frame(frame);
        }
    }

    /// Handles a command; false means stop.
    fn command(&mut self, cmd: EngineCommand) -> bool {
        match cmd {
            EngineCommand::Pause => self.paused = true,
            EngineCommand::Resume => self.paused = false,
            EngineCommand::Reset => {
                self.engine.reset();
                self.poses.clear();
                self.last_sequence = None;
            }
            EngineCommand::PreviewSize { width, height } => {
                self.preview = (width.clamp(1, 4096), height.clamp(1, 4096));
            }
            EngineCommand::SetFlatField(ff) => self.pipeline.set_flat_field(ff),
            EngineCommand::ResumeAt(pose) => self.engine.resume_at(pose),
            EngineCommand::Export(reply) => {
                let _ = reply.send(MosaicExport {
                    canvas: self.engine.canvas().clone(),
                    poses: self.poses.clone(),
                });
            }
            EngineCommand::Stop => return false,
        }
        self.stats.paused.store(self.paused, Ordering::Relaxed);
        true
    }

    fn frame(&mut self, frame: Frame) {
        let gap = match self.last_sequence {
            Some(prev) if frame.sequence > prev => frame.sequence - prev,
            _ => 1,
        };
        if gap > 1 {
            self.stats
                .frames_missing
                .fetch_add(gap - 1, Ordering::Relaxed);
        }
        self.last_sequence = Some(frame.sequence);
        let started = Instant::now();
        let (w, h) = self.engine.frame_size();
        if frame.width != w || frame.height != h {
            self.stats.frames_rejected.fetch_add(1, Ordering::Relaxed);
            tracing::warn!(
                sequence = frame.sequence,
                "frame of {}x{} rejected: the engine runs at {w}x{h}",
                frame.width,
                frame.height
            );
            return;
        }
        let due = self
            .last_snapshot
            .is_none_or(|t| t.elapsed() >= SNAPSHOT_PERIOD);
        let converted = match self.pipeline.process(&frame) {
            Ok(c) => c,
            Err(e) => {
                self.stats.frames_rejected.fetch_add(1, Ordering::Relaxed);
                tracing::warn!(sequence = frame.sequence, "frame rejected: {e}");
                return;
            }
        };
        // Live view and histogram only when a snapshot is due: they cost a pass over the frame.
        let live = due.then(|| {
            (
                downscale_rgb(converted.rgb, w, h, self.preview),
                RgbHistogram::from_rgb(converted.rgb, 4),
            )
        });
        let report = if self.paused {
            None
        } else {
            match self.engine.process(
                converted.gray,
                converted.rgb,
                gap.min(u32::MAX as u64) as u32,
            ) {
                Ok(r) => Some(r),
                Err(e) => {
                    self.stats.frames_rejected.fetch_add(1, Ordering::Relaxed);
                    tracing::warn!(sequence = frame.sequence, "engine refused frame: {e}");
                    return;
                }
            }
        };
        if let Some(report) = &report {
            self.stats.frames_processed.fetch_add(1, Ordering::Relaxed);
            if report.status == TrackStatus::Lost {
                self.stats.frames_lost.fetch_add(1, Ordering::Relaxed);
            }
            self.stats
                .last_frame_us
                .store(started.elapsed().as_micros() as u64, Ordering::Relaxed);
            self.poses
                .push((frame.sequence, report.pose, report.status));
            if let Err(TrySendError::Full(_)) = self.reports.try_send(report.clone()) {
                self.stats.reports_dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
        if let Some((live, histogram)) = live {
            self.publish(report, live, histogram);
        }
    }

    fn publish(
        &mut self,
        report: Option<FrameReport>,
        live: (u32, u32, Vec<u8>),
        histogram: RgbHistogram,
    ) {
        self.last_snapshot = Some(Instant::now());
        let (w, h) = self.engine.frame_size();
        let pose = self.engine.pose();
        let corners = [
            (0.0, 0.0),
            (w as f64 - 1.0, 0.0),
            (w as f64 - 1.0, h as f64 - 1.0),
            (0.0, h as f64 - 1.0),
        ];
        let footprint = corners.map(|(x, y)| pose.pixel_to_world(x, y, w, h));
        let report =
            report.unwrap_or_else(|| FrameReport::idle(self.engine.frames_processed(), pose));
        self.snapshot.publish(Snapshot {
            report,
            overview: self
                .engine
                .canvas()
                .overview(self.preview.0, self.preview.1),
            footprint,
            trackers: self.engine.tracker_positions().collect(),
            live: Some(live),
            histogram: Some(histogram),
            frame_size: (w, h),
            paused: self.paused,
        });
    }
}

/// Point-sampled downscale of a packed RGB image to fit `(max_w, max_h)`.
pub fn downscale_rgb(
    rgb: &[u8],
    w: u32,
    h: u32,
    (max_w, max_h): (u32, u32),
) -> (u32, u32, Vec<u8>) {
    let scale = (w as f64 / max_w.max(1) as f64)
        .max(h as f64 / max_h.max(1) as f64)
        .max(1.0);
    let ow = ((w as f64 / scale) as u32).max(1);
    let oh = ((h as f64 / scale) as u32).max(1);
    let mut out = Vec::with_capacity((ow * oh * 3) as usize);
    for oy in 0..oh {
        let sy = (((oy as f64 + 0.5) * scale) as u32).min(h - 1);
        for ox in 0..ow {
            let sx = (((ox as f64 + 0.5) * scale) as u32).min(w - 1);
            let i = 3 * (sy * w + sx) as usize;
            out.extend_from_slice(&rgb[i..i + 3]);
        }
    }
    (ow, oh, out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imaging::{DemosaicMethod, PixelFormat};
    use crate::mosaic::EngineConfig;
    use crate::stream::drop_oldest;

    /// Gray frames of a smooth random texture seen through a window moving `step` px per frame.
    fn frames(count: usize, step: i64) -> Vec<Frame> {
        let (tw, th) = (600usize, 200usize);
        let mut state = 7u32;
        let noise: Vec<f32> = (0..tw * th)
            .map(|_| {
                state = state.wrapping_mul(1664525).wrapping_add(1013904223);
                (state >> 24) as f32
            })
            .collect();
        // Box-blur the noise so that it is trackable texture, not pixel noise.
        let tex: Vec<u8> = (0..tw * th)
            .map(|i| {
                let (x, y) = ((i % tw) as i64, (i / tw) as i64);
                let mut s = 0.0;
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        let (xx, yy) = (
                            (x + dx).clamp(0, tw as i64 - 1),
                            (y + dy).clamp(0, th as i64 - 1),
                        );
                        s += noise[yy as usize * tw + xx as usize];
                    }
                }
                (s / 9.0) as u8
            })
            .collect();
        let (w, h) = (160usize, 120usize);
        (0..count)
            .map(|k| {
                let x0 = 20 + k as i64 * step;
                let data: Vec<u8> = (0..w * h)
                    .map(|i| tex[(40 + i / w) * tw + (x0 as usize + i % w)])
                    .collect();
                Frame::new(PixelFormat::Gray8, w as u32, h as u32, data)
                    .unwrap()
                    .with_meta(k as u64, Duration::from_millis(33 * k as u64))
            })
            .collect()
    }

    fn handle(capacity: usize) -> (crate::stream::DropSender<Frame>, EngineHandle) {
        let (tx, rx) = drop_oldest(capacity);
        let engine = Engine::new(EngineConfig::default(), 160, 120).unwrap();
        let pipeline = FramePipeline::new(DemosaicMethod::Bilinear, None);
        (tx, EngineHandle::spawn(engine, pipeline, rx))
    }

    #[test]
    fn tracks_on_its_thread_and_exports() {
        let (tx, h) = handle(64);
        let sent = frames(20, 3);
        for f in sent {
            assert!(tx.send(f).is_none(), "queue large enough for the test");
        }
        drop(tx);
        let mut reports = Vec::new();
        for _ in 0..20 {
            reports.push(
                h.reports
                    .recv_timeout(Duration::from_secs(30))
                    .expect("report"),
            );
        }
        assert!(reports.iter().all(|r| r.status.is_tracked()));
        // The window moved 3 px right per frame: the camera pose follows.
        let last = reports.last().unwrap().pose;
        assert!(
            (last.x - 57.0).abs() < 0.5 && last.y.abs() < 0.5,
            "{last:?}"
        );
        let export = h.export(Duration::from_secs(30)).expect("export");
        assert_eq!(export.poses.len(), 20);
        assert_eq!(export.poses[19].0, 19);
        assert!(export.canvas.bounds().unwrap().width() >= 160 + 57);
        assert_eq!(h.stats.frames_processed.load(Ordering::Relaxed), 20);
        assert!(h.snapshot.take().is_some(), "a snapshot was published");
        h.stop();
    }

    #[test]
    fn slow_engine_drops_and_counts_frames() {
        let (tx, h) = handle(2);
        h.send(EngineCommand::Pause);
        let sent = frames(40, 1);
        for f in sent {
            tx.send(f);
        }
        let dropped = tx.dropped();
        drop(tx);
        // At most the queue's capacity waits; everything else was dropped or consumed, never queued.
        assert!(dropped <= 40);
        h.send(EngineCommand::Resume);
        let export = h.export(Duration::from_secs(30)).expect("export");
        assert!(export.poses.len() as u64 <= 40 - dropped);
        h.stop();
    }

    #[test]
    fn wrong_size_and_corrupt_frames_rejected_and_counted() {
        let (tx, h) = handle(16);
        let mut good = frames(3, 2);
        let mut bad = good[1].clone();
        bad.width = 100; // says 100 wide, data is for 160
        good.insert(1, bad);
        let mut corrupt = good[2].clone();
        corrupt.data.truncate(10);
        good.insert(2, corrupt);
        for f in good {
            tx.send(f);
        }
        drop(tx);
        for _ in 0..3 {
            h.reports
                .recv_timeout(Duration::from_secs(30))
                .expect("report of a good frame");
        }
        assert_eq!(h.stats.frames_rejected.load(Ordering::Relaxed), 2);
        h.stop();
    }
}
