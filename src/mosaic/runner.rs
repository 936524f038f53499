//! The engine on its own thread: frames arrive through a drop-oldest queue (capture never waits),
//! per-frame reports leave on a bounded channel (dropped, and counted, if nobody reads them), and a
//! downscaled mosaic snapshot is published for previews. Commands come back on their own channel.
//!
//! With journalling on ([`EngineCommand::Journal`]), every scan is a crash-safe
//! [`crate::session::ScanSession`]: opened in a new folder when the first frame is mosaicked,
//! each processed frame's pose journalled, the changed tiles checkpointed every few seconds,
//! closed on [`EngineCommand::ExportFinishing`] (the save marks it finished once its files are
//! written), finished on [`EngineCommand::Reset`] and stop. The engine
//! thread only copies the changed tiles ([`TileBatch::take_dirty`]); a writer thread per session
//! does the file work (journal appends, fsyncs, tile files, the manifest's rename), so neither the
//! console nor the engine waits for the disk.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, TrySendError};

use super::canvas::{Canvas, Overview};
use super::engine::{Engine, FrameReport, TrackStatus};
use crate::geometry::Pose;
use crate::imaging::histogram::RgbHistogram;
use crate::imaging::{FlatField, Frame, FramePipeline};
use crate::session::{JournalRow, ScanSession, SessionInfo, SessionOptions, TileBatch};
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
    /// As `Export`, and the open scan session is finished at the same frame (its folder is in
    /// the export); the next mosaicked frame opens a new one.
    ExportFinishing(Sender<MosaicExport>),
    /// Crash-safe scan sessions on (`Some`) or off (`None`, finishing the open one).
    Journal(Option<Box<JournalOptions>>),
    /// End the thread (finishing the open session).
    Stop,
}

/// How the engine journals and checkpoints its scans.
#[derive(Debug)]
pub struct JournalOptions {
    /// New sessions get a new folder here, named by the time ([`crate::session::new_session_dir`]).
    pub root: PathBuf,
    /// Camera pixels per millimetre, for `session.toml` (and the recovered mosaic's DPI).
    pub px_per_mm: Option<f64>,
    /// Who scanned, for `session.toml`.
    pub source: String,
    /// Checkpoint period and journal fsync rate.
    pub session: SessionOptions,
    /// A recovered session to go on with: its mosaic is already the engine's (tiles clean, as
    /// checkpointed), its poses open the pose log.
    pub resume: Option<(ScanSession, PoseLog)>,
}

/// The pose log: one row per processed frame, (camera sequence number, pose, status).
pub type PoseLog = Vec<(u64, Pose, TrackStatus)>;

/// A copy of the engine's product, taken on request.
#[derive(Debug, Clone)]
pub struct MosaicExport {
    pub canvas: Canvas,
    /// One row per processed frame: (camera sequence number, pose, status).
    pub poses: Vec<(u64, Pose, TrackStatus)>,
    /// The folder of the scan session the mosaic belongs to (journalling on and a session open).
    pub session: Option<PathBuf>,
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
    /// Scan-session checkpoints committed to disk.
    pub checkpoints: AtomicU64,
    /// Scan-session writes that failed (journal, tiles, manifest); the next checkpoint rewrites
    /// every tile.
    pub session_errors: AtomicU64,
    /// The open scan session's folder.
    pub session_dir: Mutex<Option<PathBuf>>,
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
            journal: None,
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
    journal: Option<Journal>,
}

/// Snapshots at most this often: previews redraw at ~30 Hz.
const SNAPSHOT_PERIOD: Duration = Duration::from_millis(33);

impl Worker {
    fn run(mut self) {
        self.run_loop();
        self.close_journal();
    }

    fn run_loop(&mut self) {
        loop {
            while let Ok(cmd) = self.commands.try_recv() {
                if !self.command(cmd) {
                    return;
                }
            }
            self.journal_tick(Instant::now());
            let frame = match self.frames.recv_timeout(Duration::from_millis(20)) {
                Ok(f) => f,
                Err(RecvError::Timeout) => continue,
                Err(RecvError::Closed) => {
                    // Capture ended; keep answering commands (export, stop) until told to stop,
                    // and keep checkpointing on time.
                    match self.commands.recv_timeout(Duration::from_millis(20)) {
                        Ok(cmd) => {
                            if !self.command(cmd) {
                                return;
                            }
                            continue;
                        }
                        Err(crossbeam_channel::RecvTimeoutError::Timeout) => continue,
                        Err(crossbeam_channel::RecvTimeoutError::Disconnected) => return,
                    }
                }
            };
            // Commands sent while the worker waited for this frame go first: a pause (or a
            // journal) asked for before the frame arrived applies to it.
            while let Ok(cmd) = self.commands.try_recv() {
                if !self.command(cmd) {
                    return;
                }
            }
            self.frame(frame);
        }
    }

    /// Handles a command; false means stop.
    fn command(&mut self, cmd: EngineCommand) -> bool {
        match cmd {
            EngineCommand::Pause => self.paused = true,
            EngineCommand::Resume => self.paused = false,
            EngineCommand::Reset => {
                // The session keeps what was scanned before the reset, finished.
                self.finish_session(true);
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
                    session: self.session_dir(),
                });
            }
            EngineCommand::ExportFinishing(reply) => {
                let session = self.session_dir();
                // The save marks it finished once the saved files are on disk.
                self.finish_session(false);
                let _ = reply.send(MosaicExport {
                    canvas: self.engine.canvas().clone(),
                    poses: self.poses.clone(),
                    session,
                });
            }
            EngineCommand::Journal(options) => {
                self.close_journal();
                if let Some(mut o) = options.map(|b| *b) {
                    let resume = o.resume.take();
                    let mut journal = Journal {
                        options: o,
                        open: None,
                        finishing: Vec::new(),
                        retry_at: None,
                    };
                    if let Some((session, poses)) = resume {
                        self.poses.splice(0..0, poses);
                        journal.open = Some(OpenSession::spawn(
                            SessionStart::Resume(Box::new(session)),
                            &self.stats,
                        ));
                    }
                    self.journal = Some(journal);
                    self.publish_session_dir();
                }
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
            self.journal_row(JournalRow {
                sequence: frame.sequence,
                pose: report.pose,
                status: report.status,
            });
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

// ---- crash-safe sessions ------------------------------------------------------------------------

/// Journalling state of the engine thread.
struct Journal {
    options: JournalOptions,
    open: Option<OpenSession>,
    /// Writers finishing their last checkpoint; joined on stop.
    finishing: Vec<JoinHandle<()>>,
    /// After a session could not be opened, no new attempt before this.
    retry_at: Option<Instant>,
}

enum SessionStart {
    Create {
        dir: PathBuf,
        info: SessionInfo,
        options: SessionOptions,
    },
    Resume(Box<ScanSession>),
}

enum WriterMsg {
    Row(JournalRow),
    Checkpoint(TileBatch),
    /// The last checkpoint; `true`: also the `finished` marker (false for a save, which marks
    /// the session itself once its files are written).
    Finish(TileBatch, bool),
}

/// The engine's side of an open session: the writer thread and when to checkpoint next.
struct OpenSession {
    dir: PathBuf,
    tx: Sender<WriterMsg>,
    thread: Option<JoinHandle<()>>,
    every: Duration,
    last_checkpoint: Instant,
    /// Rows sent, and rows covered by the last batch sent.
    rows: u64,
    rows_checkpointed: u64,
    /// Set by the writer when a write failed: every tile goes into the next batch.
    failed: Arc<AtomicBool>,
}

impl OpenSession {
    fn spawn(start: SessionStart, stats: &Arc<EngineStats>) -> OpenSession {
        let (dir, every) = match &start {
            SessionStart::Create { dir, options, .. } => (dir.clone(), options.checkpoint_every),
            SessionStart::Resume(s) => (s.dir().to_path_buf(), s.options().checkpoint_every),
        };
        let (tx, rx) = crossbeam_channel::unbounded();
        let failed = Arc::new(AtomicBool::new(false));
        let (f, st) = (failed.clone(), stats.clone());
        let thread = std::thread::Builder::new()
            .name("brushcam-session".into())
            .spawn(move || session_writer(start, rx, f, st))
            .map_err(|e| tracing::error!("cannot start the session writer thread: {e}"))
            .ok();
        OpenSession {
            dir,
            tx,
            thread,
            every,
            last_checkpoint: Instant::now(),
            rows: 0,
            rows_checkpointed: 0,
            failed,
        }
    }

    /// Whether the writer is still there to take work.
    fn alive(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| !t.is_finished())
    }
}

/// The writer thread of one session: creates or continues it, appends rows, writes checkpoints,
/// and on `Finish` (or when the engine lets go) the last checkpoint and the `finished` marker.
fn session_writer(
    start: SessionStart,
    rx: Receiver<WriterMsg>,
    failed: Arc<AtomicBool>,
    stats: Arc<EngineStats>,
) {
    let fail = |what: &str, e: &dyn std::fmt::Display| {
        stats.session_errors.fetch_add(1, Ordering::Relaxed);
        failed.store(true, Ordering::Release);
        tracing::error!("scan session: {what}: {e}");
    };
    let mut session = match start {
        SessionStart::Create { dir, info, options } => {
            match ScanSession::create(&dir, info, options) {
                Ok(s) => s,
                Err(e) => return fail("cannot open it", &e),
            }
        }
        SessionStart::Resume(s) => *s,
    };
    tracing::info!(dir = %session.dir().display(), "scan session open");
    let mut row_errors = 0u64;
    for msg in rx.iter() {
        match msg {
            WriterMsg::Row(row) => {
                if let Err(e) = session.record_row(&row) {
                    // One message per failing run of rows, not one per frame.
                    if row_errors == 0 {
                        fail("journal", &e);
                    }
                    row_errors += 1;
                } else {
                    row_errors = 0;
                }
            }
            WriterMsg::Checkpoint(batch) => match session.checkpoint_batch(&batch) {
                Ok(_) => {
                    stats.checkpoints.fetch_add(1, Ordering::Relaxed);
                }
                Err(e) => fail("checkpoint", &e),
            },
            WriterMsg::Finish(batch, mark) => {
                let dir = session.dir().to_path_buf();
                let done = if mark {
                    session.finish_batch(&batch)
                } else {
                    session.close_batch(&batch)
                };
                match done {
                    Ok(_) => {
                        stats.checkpoints.fetch_add(1, Ordering::Relaxed);
                        tracing::info!(dir = %dir.display(), "scan session finished");
                    }
                    Err(e) => fail("finishing", &e),
                }
                return;
            }
        }
    }
    // The engine went away without finishing (it cannot, short of a panic): the journal and
    // the last checkpoint stand, the session stays unfinished and recoverable.
}

impl Worker {
    fn session_dir(&self) -> Option<PathBuf> {
        self.journal
            .as_ref()
            .and_then(|j| j.open.as_ref())
            .map(|o| o.dir.clone())
    }

    fn publish_session_dir(&self) {
        if let Ok(mut d) = self.stats.session_dir.lock() {
            *d = self.session_dir();
        }
    }

    /// Journals a processed frame, opening a session first if none is open.
    fn journal_row(&mut self, row: JournalRow) {
        let Some(journal) = self.journal.as_mut() else {
            return;
        };
        if journal.open.is_none() {
            if journal.retry_at.is_some_and(|t| Instant::now() < t) {
                return;
            }
            let root = &journal.options.root;
            match crate::session::new_session_dir(root, std::time::SystemTime::now()) {
                Ok(dir) => {
                    let (w, h) = self.engine.frame_size();
                    let info = SessionInfo {
                        frame_width: w,
                        frame_height: h,
                        tile_size: self.engine.canvas().tile_size() as u32,
                        px_per_mm: journal.options.px_per_mm,
                        started: humantime::format_rfc3339_seconds(std::time::SystemTime::now())
                            .to_string(),
                        source: journal.options.source.clone(),
                    };
                    // A new session holds the whole mosaic, not only what changes from now on.
                    TileBatch::mark_all_dirty(self.engine.canvas_mut());
                    journal.open = Some(OpenSession::spawn(
                        SessionStart::Create {
                            dir,
                            info,
                            options: journal.options.session,
                        },
                        &self.stats,
                    ));
                    journal.retry_at = None;
                }
                Err(e) => {
                    self.stats.session_errors.fetch_add(1, Ordering::Relaxed);
                    tracing::error!("scan session: cannot make its folder: {e}");
                    journal.retry_at =
                        Some(Instant::now() + journal.options.session.checkpoint_every);
                    return;
                }
            }
            self.publish_session_dir();
        }
        let Some(open) = self.journal.as_mut().and_then(|j| j.open.as_mut()) else {
            return;
        };
        open.rows += 1;
        let _ = open.tx.send(WriterMsg::Row(row));
    }

    /// Checkpoints the open session when one is due and something changed; notices a writer
    /// that failed or ended.
    fn journal_tick(&mut self, now: Instant) {
        let Some(journal) = self.journal.as_mut() else {
            return;
        };
        journal.finishing.retain(|t| !t.is_finished());
        let Some(open) = journal.open.as_mut() else {
            return;
        };
        if !open.alive() {
            // The writer could not open the session (the error is counted and logged): try a new
            // one after a period.
            journal.open = None;
            journal.retry_at = Some(now + journal.options.session.checkpoint_every);
            self.publish_session_dir();
            return;
        }
        if now.duration_since(open.last_checkpoint) < open.every
            || open.rows == open.rows_checkpointed
        {
            return;
        }
        if open.failed.swap(false, Ordering::AcqRel) {
            TileBatch::mark_all_dirty(self.engine.canvas_mut());
        }
        let batch = TileBatch::take_dirty(self.engine.canvas_mut());
        open.last_checkpoint = now;
        open.rows_checkpointed = open.rows;
        let _ = open.tx.send(WriterMsg::Checkpoint(batch));
    }

    /// Finishes the open session (last checkpoint, and the `finished` marker if `mark`) on its
    /// writer thread.
    fn finish_session(&mut self, mark: bool) {
        let Some(journal) = self.journal.as_mut() else {
            return;
        };
        let Some(mut open) = journal.open.take() else {
            return;
        };
        if open.failed.swap(false, Ordering::AcqRel) {
            TileBatch::mark_all_dirty(self.engine.canvas_mut());
        }
        let batch = TileBatch::take_dirty(self.engine.canvas_mut());
        let _ = open.tx.send(WriterMsg::Finish(batch, mark));
        if let Some(t) = open.thread.take() {
            journal.finishing.push(t);
        }
        self.publish_session_dir();
    }

    /// Finishes the open session and waits for every writer: on stop and when journalling is
    /// turned off, so that the last checkpoint is on disk when the engine is gone.
    fn close_journal(&mut self) {
        self.finish_session(true);
        if let Some(journal) = self.journal.take() {
            for t in journal.finishing {
                if t.join().is_err() {
                    tracing::error!("the session writer thread panicked");
                }
            }
        }
        self.publish_session_dir();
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

    fn journal(root: &std::path::Path, every: Duration) -> EngineCommand {
        EngineCommand::Journal(Some(Box::new(JournalOptions {
            root: root.to_path_buf(),
            px_per_mm: Some(5.6),
            source: "runner test".into(),
            session: SessionOptions {
                checkpoint_every: every,
                fsync_every: 4,
            },
            resume: None,
        })))
    }

    fn wait_reports(h: &EngineHandle, n: usize) {
        for _ in 0..n {
            h.reports
                .recv_timeout(Duration::from_secs(30))
                .expect("report");
        }
    }

    /// Polls (bounded) until the session's committed checkpoint covers `frames` frames.
    fn wait_checkpoint(dir: &std::path::Path, frames: u64) -> crate::session::Checkpoint {
        for _ in 0..3000 {
            if let Ok(Some(c)) = crate::session::Checkpoint::load(dir) {
                if c.frames >= frames {
                    return c;
                }
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        panic!(
            "no checkpoint of {frames} frames in {}: {:?}",
            dir.display(),
            std::fs::read_dir(dir).map(|d| d.flatten().map(|e| e.file_name()).collect::<Vec<_>>())
        );
    }

    #[test]
    fn journalled_scan_checkpoints_what_the_engine_holds_and_finishes_on_export() {
        let root = tempfile::tempdir().unwrap();
        let (tx, h) = handle(64);
        h.send(journal(root.path(), Duration::ZERO));
        // Commands are taken between frames: an export's reply says the ones before it are done.
        h.export(Duration::from_secs(30)).unwrap();
        let sent = frames(24, 3);
        for f in sent[..12].iter().cloned() {
            tx.send(f);
        }
        wait_reports(&h, 12);
        let dir = h
            .stats
            .session_dir
            .lock()
            .unwrap()
            .clone()
            .expect("a session opened with the first mosaicked frame");
        assert!(dir.starts_with(root.path()));
        // Mid-scan (nothing finished): the committed checkpoint is the engine's mosaic.
        let c = wait_checkpoint(&dir, 12);
        assert_eq!(c.frames, 12);
        let live = h.export(Duration::from_secs(30)).unwrap();
        assert_eq!(live.session.as_deref(), Some(dir.as_path()));
        let r = crate::session::recover(&dir).unwrap();
        assert!(!r.finished);
        assert!(r.canvas.to_image() == live.canvas.to_image());
        assert_eq!(r.poses.len(), 12);
        for (row, (seq, pose, status)) in r.poses.iter().zip(&live.poses) {
            assert_eq!((row.sequence, row.pose, row.status), (*seq, *pose, *status));
        }
        assert_eq!(r.last_pose(), Some(live.poses[11].1));

        // Saving finishes the session at that frame; later frames go into a new one that holds
        // the whole mosaic.
        for f in sent[12..18].iter().cloned() {
            tx.send(f);
        }
        wait_reports(&h, 6);
        let (etx, erx) = crossbeam_channel::bounded(1);
        assert!(h.send(EngineCommand::ExportFinishing(etx)));
        let saved = erx.recv_timeout(Duration::from_secs(30)).unwrap();
        assert_eq!(saved.session.as_deref(), Some(dir.as_path()));
        assert_eq!(saved.poses.len(), 18);
        for f in sent[18..].iter().cloned() {
            tx.send(f);
        }
        wait_reports(&h, 6);
        let end = h.export(Duration::from_secs(30)).unwrap();
        let second = end.session.clone().expect("a second session");
        assert_ne!(second, dir);
        drop(tx);
        h.stop();
        let first = crate::session::recover(&dir).unwrap();
        assert!(
            !first.finished,
            "closed by the export, finished only by a save that succeeded"
        );
        assert_eq!(first.poses.len(), 18);
        crate::session::mark_finished(&dir).unwrap();
        assert!(crate::session::recover(&dir).unwrap().finished);
        let second = crate::session::recover(&second).unwrap();
        assert!(
            second.finished,
            "stopping the engine finishes the open session"
        );
        assert_eq!(second.poses.len(), 6);
        assert!(second.canvas.to_image() == end.canvas.to_image());
    }

    #[test]
    fn reset_finishes_the_session_and_nothing_is_journalled_while_paused() {
        let root = tempfile::tempdir().unwrap();
        let (tx, h) = handle(64);
        h.send(journal(root.path(), Duration::from_secs(3600)));
        h.export(Duration::from_secs(30)).unwrap();
        let sent = frames(8, 2);
        for f in sent[..4].iter().cloned() {
            tx.send(f);
        }
        wait_reports(&h, 4);
        let before = h.export(Duration::from_secs(30)).unwrap();
        let dir = before.session.clone().unwrap();
        h.send(EngineCommand::Reset);
        h.send(EngineCommand::Pause);
        h.export(Duration::from_secs(30)).unwrap();
        for f in sent[4..].iter().cloned() {
            tx.send(f);
        }
        // With capture gone the engine drains the queue, then answers the export.
        drop(tx);
        let after = h.export(Duration::from_secs(30)).unwrap();
        assert!(after.session.is_none(), "paused: no new session");
        assert_eq!(after.canvas.tile_count(), 0);
        h.stop();
        // The long period never came due: the reset's own checkpoint holds the scan.
        let r = crate::session::recover(&dir).unwrap();
        assert!(r.finished);
        assert_eq!(r.checkpoint.unwrap().generation, 1);
        assert_eq!(r.canvas.tile_count(), before.canvas.tile_count());
        assert!(r.canvas.to_image() == before.canvas.to_image());
        let folders = std::fs::read_dir(root.path()).unwrap().count();
        assert_eq!(folders, 1);
    }

    #[test]
    fn slow_engine_drops_and_counts_frames() {
        // An engine that has fallen behind: 40 frames reach a queue of 2 before the engine takes
        // any (it starts after them). Capture never waits: the 38 oldest are dropped, and counted.
        let (tx, rx) = drop_oldest(2);
        let sent = frames(46, 1);
        for f in sent[..40].iter().cloned() {
            tx.send(f);
        }
        assert_eq!(tx.dropped(), 38);
        let engine = Engine::new(EngineConfig::default(), 160, 120).unwrap();
        let pipeline = FramePipeline::new(DemosaicMethod::Bilinear, None);
        let h = EngineHandle::spawn(engine, pipeline, rx);
        wait_reports(&h, 2);
        // Capture skips frames 40-44 (lost before the queue, say on the bus): the engine counts
        // the gap in the sequence numbers as missing.
        tx.send(sent[45].clone());
        wait_reports(&h, 1);
        let export = h.export(Duration::from_secs(30)).expect("export");
        let sequences: Vec<u64> = export.poses.iter().map(|p| p.0).collect();
        assert_eq!(
            sequences,
            [38, 39, 45],
            "the newest frames are the ones mosaicked"
        );
        let processed = h.stats.frames_processed.load(Ordering::Relaxed);
        let missing = h.stats.frames_missing.load(Ordering::Relaxed);
        assert_eq!((processed, missing), (3, 5));
        // Every frame capture numbered is accounted for: dropped, missing or mosaicked.
        assert_eq!(tx.dropped() + missing + processed, 46);
        assert_eq!(h.stats.frames_lost.load(Ordering::Relaxed), 0);
        drop(tx);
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
