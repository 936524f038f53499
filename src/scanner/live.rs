//! The engine on its own thread (the console's): frames arrive through a drop-oldest queue
//! (capture never waits) and go through the one scan step ([`super::scan::ScanStep`]); per-frame
//! reports leave on a bounded channel (dropped, and counted, if nobody reads them), and a
//! downscaled mosaic snapshot is published for previews. Commands come back on their own channel.
//!
//! With journalling on ([`EngineCommand::Journal`]), every scan is a crash-safe session kept by
//! the session sink ([`super::journal::Journal`]): opened with the first mosaicked frame, closed
//! on [`EngineCommand::ExportFinishing`] (the save marks it finished once its files are written),
//! finished on [`EngineCommand::Reset`] and stop.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, TrySendError};

use crate::geometry::Pose;
use crate::imaging::histogram::RgbHistogram;
use crate::imaging::{FlatField, Frame, FramePipeline};
use crate::mosaic::{Canvas, Engine, FrameReport, Overview};
use crate::stream::{DropReceiver, Latest, RecvError, Recycler};

use super::journal::Journal;
pub use super::journal::JournalOptions;
use super::preview::PausedPreview;
pub use super::scan::PoseLog;
use super::scan::{ScanSink, ScanStep, Scanned, StepOutcome};
use super::ScannerError;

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
    /// Replace the lens correction (a profile's `[lens]`, its remap table built off this
    /// thread; None: no correction).
    SetLens(Option<crate::imaging::UndistortMap>),
    /// Continue onto the same mosaic from `pose` after a reconnect.
    ResumeAt(Pose),
    /// The camera was lost and is back: the next mosaicked frame is registered against the
    /// mosaic around the last pose first.
    CameraLost,
    /// A copy of the whole canvas and the pose log, for saving.
    Export(Sender<MosaicExport>),
    /// As `Export`, and the open scan session is finished at the same frame (its folder is in
    /// the export); the next mosaicked frame opens a new one.
    ExportFinishing(Sender<MosaicExport>),
    /// Crash-safe scan sessions on (`Some`) or off (`None`, finishing the open one).
    Journal(Option<Box<JournalOptions>>),
    /// Answered at once: every frame the engine took before it was done, its report sent.
    Sync(Sender<()>),
    /// End the thread (finishing the open session).
    Stop,
}

/// A copy of the engine's product, taken on request.
#[derive(Debug, Clone)]
pub struct MosaicExport {
    pub canvas: Canvas,
    /// One row per processed frame: (camera sequence number, pose, status).
    pub poses: PoseLog,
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
    /// Frames taken while paused with no preview due: counted, not converted.
    pub frames_passed: AtomicU64,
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
        Self::spawn_with(engine, pipeline, frames, None, PAUSED_SNAPSHOT_PERIOD)
    }

    /// [`EngineHandle::spawn`] giving every spent frame's buffer back through `recycler` (the
    /// camera's pool, [`crate::device::camera::FrameStream::recycler`]), so that the camera
    /// need not allocate a buffer per frame.
    pub fn spawn_recycling(
        engine: Engine,
        pipeline: FramePipeline,
        frames: DropReceiver<Frame>,
        recycler: Recycler,
    ) -> Self {
        Self::spawn_with(
            engine,
            pipeline,
            frames,
            Some(recycler),
            PAUSED_SNAPSHOT_PERIOD,
        )
    }

    /// [`EngineHandle::spawn`] with the paused snapshot period given (tests pin it, so that
    /// which paused frames are converted does not depend on the clock).
    pub(crate) fn spawn_with(
        engine: Engine,
        pipeline: FramePipeline,
        frames: DropReceiver<Frame>,
        recycler: Option<Recycler>,
        paused_period: Duration,
    ) -> Self {
        let (cmd_tx, cmd_rx) = crossbeam_channel::unbounded();
        let (rep_tx, rep_rx) = crossbeam_channel::bounded(1024);
        let snapshot = Arc::new(Latest::new());
        let stats = Arc::new(EngineStats::default());
        let worker = Worker {
            step: ScanStep::new(engine, pipeline),
            frames,
            commands: cmd_rx,
            reports: ReportSink {
                tx: rep_tx,
                stats: stats.clone(),
            },
            preview: PreviewSink {
                snapshot: snapshot.clone(),
                size: (160, 96),
                last: None,
                paused: false,
                paused_period,
            },
            stats: stats.clone(),
            paused: false,
            journal: None,
            recycler,
            paused_preview: PausedPreview::default(),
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

    /// Waits up to `timeout` until the engine has dealt with everything sent before (commands are
    /// taken in order, between frames): the reports of the frames it took are then all sent.
    /// False if it did not answer in time.
    pub fn sync(&self, timeout: Duration) -> bool {
        let (tx, rx) = crossbeam_channel::bounded(1);
        self.send(EngineCommand::Sync(tx)) && rx.recv_timeout(timeout).is_ok()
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
    step: ScanStep,
    frames: DropReceiver<Frame>,
    commands: Receiver<EngineCommand>,
    reports: ReportSink,
    preview: PreviewSink,
    stats: Arc<EngineStats>,
    paused: bool,
    journal: Option<Journal>,
    /// Where spent frames' buffers go back to the camera.
    recycler: Option<Recycler>,
    /// Paused, the live view and histogram come from a quarter of the frame's sites.
    paused_preview: PausedPreview,
}

/// Snapshots at most this often while mosaicking. Shorter than the 33 ms frame period on
/// purpose: at 33 ms a frame arriving 32.9 ms after the last snapshot was skipped and its paste
/// shown a frame later (the live bench's p99 of 142 ms); at 20 ms every frame of a 30 fr/s
/// camera makes one, and a faster camera is held to 50 Hz (previews redraw at ~30 Hz).
const SNAPSHOT_PERIOD: Duration = Duration::from_millis(20);

/// Paused, the live view and the histogram refresh at 10 Hz, and only the frames they take are
/// converted: demosaicing every frame of a console left idle cost 15 % of a core (issue 16's
/// budget for the whole idle console is 10 %). 100 ms still follows a shutter or light change
/// as the operator makes it.
const PAUSED_SNAPSHOT_PERIOD: Duration = Duration::from_millis(100);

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
            if let Some(j) = self.journal.as_mut() {
                j.tick(Instant::now(), self.step.engine_mut().canvas_mut());
            }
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

    fn session_dir(&self) -> Option<PathBuf> {
        self.journal.as_ref().and_then(Journal::dir)
    }

    fn export(&self, session: Option<PathBuf>) -> MosaicExport {
        MosaicExport {
            canvas: self.step.canvas().clone(),
            poses: self.step.poses().clone(),
            session,
        }
    }

    /// Finishes the open session (if `mark`, marked finished).
    fn finish_session(&mut self, mark: bool) {
        if let Some(j) = self.journal.as_mut() {
            j.finish_session(mark, self.step.engine_mut().canvas_mut());
        }
    }

    /// Finishes the open session and waits for its writer.
    fn close_journal(&mut self) {
        if let Some(j) = self.journal.take() {
            j.close(self.step.engine_mut().canvas_mut());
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
                self.step.reset();
            }
            EngineCommand::PreviewSize { width, height } => {
                self.preview.size = (width.clamp(1, 4096), height.clamp(1, 4096));
            }
            EngineCommand::SetFlatField(ff) => {
                self.step.set_flat_field(ff);
                self.paused_preview.invalidate();
            }
            EngineCommand::SetLens(map) => {
                self.step.pipeline_mut().set_undistort(map);
                self.paused_preview.invalidate();
            }
            EngineCommand::ResumeAt(pose) => self.step.resume_at(pose),
            EngineCommand::CameraLost => self.step.camera_lost(),
            EngineCommand::Export(reply) => {
                let _ = reply.send(self.export(self.session_dir()));
            }
            EngineCommand::ExportFinishing(reply) => {
                let session = self.session_dir();
                // The save marks it finished once the saved files are on disk.
                self.finish_session(false);
                let _ = reply.send(self.export(session));
            }
            EngineCommand::Journal(options) => {
                self.close_journal();
                if let Some(o) = options {
                    let (journal, poses) = Journal::start(*o, self.stats.clone());
                    self.step.prepend_poses(poses);
                    self.journal = Some(journal);
                }
            }
            EngineCommand::Sync(reply) => {
                let _ = reply.send(());
            }
            EngineCommand::Stop => return false,
        }
        self.stats.paused.store(self.paused, Ordering::Relaxed);
        self.preview.paused = self.paused;
        true
    }

    fn frame(&mut self, frame: Frame) {
        self.take_frame(&frame);
        if let Some(r) = &self.recycler {
            r.give(frame.data);
        }
    }

    fn take_frame(&mut self, frame: &Frame) {
        if self.paused && !self.preview.due() {
            self.step.pass(frame.sequence);
            self.stats.frames_passed.fetch_add(1, Ordering::Relaxed);
            return;
        }
        if self.paused
            && self.step.engine().frame_size() == (frame.width, frame.height)
            && self.preview.size.0 <= frame.width / 2
            && self.preview.size.1 <= frame.height / 2
        {
            let Worker {
                step,
                preview,
                paused_preview,
                ..
            } = self;
            if let Some(small) = paused_preview.convert(step.pipeline(), frame) {
                // Only the sequence number counts for the scan: nothing is mosaicked.
                step.pass(frame.sequence);
                preview.publish(
                    (small.rgb, small.width, small.height),
                    (frame.width, frame.height),
                    None,
                    step.engine_mut(),
                );
                return;
            }
        }
        let started = Instant::now();
        let mut sinks: Vec<&mut dyn ScanSink> = Vec::with_capacity(3);
        if let Some(j) = self.journal.as_mut() {
            sinks.push(j);
        }
        sinks.push(&mut self.reports);
        sinks.push(&mut self.preview);
        let outcome = self.step.process(frame, !self.paused, &mut sinks);
        let c = self.step.counters();
        let s = &self.stats;
        s.frames_processed.store(c.processed, Ordering::Relaxed);
        s.frames_lost.store(c.lost, Ordering::Relaxed);
        s.frames_missing.store(c.missing, Ordering::Relaxed);
        s.frames_rejected.store(c.rejected, Ordering::Relaxed);
        match outcome {
            Ok(StepOutcome::Processed(_)) => {
                s.last_frame_us
                    .store(started.elapsed().as_micros() as u64, Ordering::Relaxed);
            }
            Ok(_) => {}
            Err(e) => tracing::error!(sequence = frame.sequence, "{e}"),
        }
    }
}

/// The reports channel as a sink: every mosaicked frame's report, dropped (and counted) when
/// nobody reads them in time.
struct ReportSink {
    tx: Sender<FrameReport>,
    stats: Arc<EngineStats>,
}

impl ScanSink for ReportSink {
    fn scanned(&mut self, frame: &Scanned<'_>, _engine: &mut Engine) -> Result<(), ScannerError> {
        if let Some(report) = frame.report {
            if let Err(TrySendError::Full(_)) = self.tx.try_send(report.clone()) {
                self.stats.reports_dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
        Ok(())
    }
}

/// The preview snapshot as a sink: at most every [`SNAPSHOT_PERIOD`], the live view, the
/// histogram, the footprint and a downscaled mosaic.
struct PreviewSink {
    snapshot: Arc<Latest<Snapshot>>,
    size: (u32, u32),
    last: Option<Instant>,
    paused: bool,
    /// The snapshot period while paused ([`PAUSED_SNAPSHOT_PERIOD`]).
    paused_period: Duration,
}

impl PreviewSink {
    /// Whether the next frame makes a snapshot.
    fn due(&self) -> bool {
        let period = if self.paused {
            self.paused_period
        } else {
            SNAPSHOT_PERIOD
        };
        self.last.is_none_or(|t| t.elapsed() >= period)
    }
}

impl ScanSink for PreviewSink {
    fn scanned(&mut self, frame: &Scanned<'_>, engine: &mut Engine) -> Result<(), ScannerError> {
        // Live view and histogram only when a snapshot is due: they cost a pass over the frame.
        if !self.due() {
            return Ok(());
        }
        self.publish(
            (frame.rgb, frame.width, frame.height),
            (frame.width, frame.height),
            frame.report,
            engine,
        );
        Ok(())
    }
}

impl PreviewSink {
    /// Publishes a snapshot: the live view and histogram from `rgb` (the frame, or the quarter
    /// of it a paused engine converts), the footprint of the frame of size `(w, h)`.
    fn publish(
        &mut self,
        (rgb, rw, rh): (&[u8], u32, u32),
        (w, h): (u32, u32),
        report: Option<&FrameReport>,
        engine: &mut Engine,
    ) {
        self.last = Some(Instant::now());
        let live = downscale_rgb(rgb, rw, rh, self.size);
        // Every fourth pixel of the frame: as many samples from its quarter as it has pixels.
        let step = ((w as usize * h as usize) / (rw as usize * rh as usize).max(1)).max(1);
        let histogram = RgbHistogram::from_rgb(rgb, (4 / step).max(1));
        let pose = engine.pose();
        let corners = [
            (0.0, 0.0),
            (w as f64 - 1.0, 0.0),
            (w as f64 - 1.0, h as f64 - 1.0),
            (0.0, h as f64 - 1.0),
        ];
        let footprint = corners.map(|(x, y)| pose.pixel_to_world(x, y, w, h));
        let report = report
            .cloned()
            .unwrap_or_else(|| FrameReport::idle(engine.frames_processed(), pose));
        self.snapshot.publish(Snapshot {
            report,
            overview: engine.canvas().overview(self.size.0, self.size.1),
            footprint,
            trackers: engine.tracker_positions().collect(),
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
    use crate::imaging::DemosaicMethod;
    use crate::mosaic::EngineConfig;
    use crate::session::SessionOptions;
    use crate::stream::drop_oldest;

    use crate::scanner::test_frames as frames;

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

    /// Paused, frames no snapshot takes are passed, not converted; their sequence numbers are
    /// still noted, so a resumed scan sees no gap and nothing is counted missing. Every spent
    /// frame's buffer, passed or converted, goes back to the camera's pool.
    #[test]
    fn a_paused_engine_passes_frames_without_losing_their_sequence() {
        // A paused period no test outlasts: the first paused frame is converted for the live
        // view, every later one passed.
        let (tx, rx) = drop_oldest(64);
        let engine = Engine::new(EngineConfig::default(), 160, 120).unwrap();
        let pipeline = FramePipeline::new(DemosaicMethod::Bilinear, None);
        let pool = crate::stream::BufferPool::new(4);
        let h = EngineHandle::spawn_with(
            engine,
            pipeline,
            rx,
            Some(pool.recycler()),
            Duration::from_secs(3600),
        );
        h.send(EngineCommand::Pause);
        assert!(h.sync(Duration::from_secs(30)));
        let sent = frames(24, 2);
        for f in sent[..20].iter().cloned() {
            assert!(tx.send(f).is_none());
        }
        assert!(h.sync(Duration::from_secs(30)));
        // Some frame of the burst was converted for the live view (the first always is).
        let snap = h.snapshot.take().expect("a snapshot while paused");
        assert!(snap.paused && snap.live.is_some() && snap.histogram.is_some());
        let passed = h.stats.frames_passed.load(Ordering::Relaxed);
        assert_eq!(
            passed, 19,
            "the first paused frame converted, the 19 after it passed"
        );
        h.send(EngineCommand::Resume);
        for f in sent[20..].iter().cloned() {
            assert!(tx.send(f).is_none());
        }
        wait_reports(&h, 4);
        assert!(h.sync(Duration::from_secs(30)));
        assert_eq!(h.stats.frames_processed.load(Ordering::Relaxed), 4);
        assert_eq!(
            h.stats.frames_missing.load(Ordering::Relaxed),
            0,
            "{passed} passed frames counted as missing"
        );
        // 24 buffers given back to a pool of 4: it holds 4, the rest were dropped.
        assert_eq!(pool.len(), 4);
        h.stop();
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
