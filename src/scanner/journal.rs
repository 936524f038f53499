//! The session sink of the engine thread ([`super::live`]): every scan a crash-safe
//! [`ScanSession`], opened in a new folder when the first frame is mosaicked, each processed
//! frame's pose journalled, the changed tiles checkpointed every few seconds, finished on a reset
//! or a stop (and closed, for the save to mark finished, on an export that finishes it).
//!
//! The engine thread only copies the changed tiles ([`TileBatch::take_dirty`]); a writer thread
//! per session does the file work (journal appends, fsyncs, tile files, the manifest's rename), so
//! neither the console nor the engine waits for the disk. The engine (`crate::mosaic`) never sees
//! any of it: this is the session layer's side of the scan step's [`ScanSink`].

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender};

use crate::mosaic::{Canvas, Engine};
use crate::session::{JournalRow, ScanSession, SessionInfo, SessionOptions, TileBatch};

use super::live::EngineStats;
use super::scan::{PoseLog, ScanSink, Scanned};
use super::ScannerError;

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

/// Journalling state of the engine thread.
pub struct Journal {
    options: JournalOptions,
    open: Option<OpenSession>,
    /// Writers finishing their last checkpoint; joined on stop.
    finishing: Vec<JoinHandle<()>>,
    /// After a session could not be opened, no new attempt before this.
    retry_at: Option<Instant>,
    stats: Arc<EngineStats>,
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

impl Journal {
    /// Starts journalling; a recovered session in `options.resume` is continued at once, its
    /// poses handed back for the pose log.
    pub fn start(mut options: JournalOptions, stats: Arc<EngineStats>) -> (Journal, PoseLog) {
        let resume = options.resume.take();
        let mut journal = Journal {
            options,
            open: None,
            finishing: Vec::new(),
            retry_at: None,
            stats,
        };
        let mut poses = Vec::new();
        if let Some((session, p)) = resume {
            poses = p;
            journal.open = Some(OpenSession::spawn(
                SessionStart::Resume(Box::new(session)),
                &journal.stats,
            ));
        }
        journal.publish_dir();
        (journal, poses)
    }

    /// The open session's folder.
    pub fn dir(&self) -> Option<PathBuf> {
        self.open.as_ref().map(|o| o.dir.clone())
    }

    fn publish_dir(&self) {
        if let Ok(mut d) = self.stats.session_dir.lock() {
            *d = self.dir();
        }
    }

    /// Journals a processed frame, opening a session first if none is open.
    fn row(&mut self, row: JournalRow, canvas: &mut Canvas, frame_size: (u32, u32)) {
        if self.open.is_none() {
            if self.retry_at.is_some_and(|t| Instant::now() < t) {
                return;
            }
            match crate::session::new_session_dir(&self.options.root, std::time::SystemTime::now())
            {
                Ok(dir) => {
                    let info = SessionInfo {
                        frame_width: frame_size.0,
                        frame_height: frame_size.1,
                        tile_size: canvas.tile_size() as u32,
                        px_per_mm: self.options.px_per_mm,
                        started: humantime::format_rfc3339_seconds(std::time::SystemTime::now())
                            .to_string(),
                        source: self.options.source.clone(),
                    };
                    // Cold tiles go to the session folder, so memory stays bounded at any size.
                    let budget = crate::session::spill::DEFAULT_RESIDENT_BYTES;
                    if let Err(e) = crate::session::spill::spill_to(canvas, &dir, budget) {
                        tracing::warn!(error = %e, "no spill file: all tiles stay in memory");
                    }
                    // A new session holds the whole mosaic, not only what changes from now on.
                    TileBatch::mark_all_dirty(canvas);
                    self.open = Some(OpenSession::spawn(
                        SessionStart::Create {
                            dir,
                            info,
                            options: self.options.session,
                        },
                        &self.stats,
                    ));
                    self.retry_at = None;
                }
                Err(e) => {
                    self.stats.session_errors.fetch_add(1, Ordering::Relaxed);
                    tracing::error!("scan session: cannot make its folder: {e}");
                    self.retry_at = Some(Instant::now() + self.options.session.checkpoint_every);
                    return;
                }
            }
            self.publish_dir();
        }
        let Some(open) = self.open.as_mut() else {
            return;
        };
        open.rows += 1;
        let _ = open.tx.send(WriterMsg::Row(row));
    }

    /// Checkpoints the open session when one is due and something changed; notices a writer
    /// that failed or ended.
    pub fn tick(&mut self, now: Instant, canvas: &mut Canvas) {
        self.finishing.retain(|t| !t.is_finished());
        let Some(open) = self.open.as_mut() else {
            return;
        };
        if !open.alive() {
            // The writer could not open the session (the error is counted and logged): try a new
            // one after a period.
            self.open = None;
            self.retry_at = Some(now + self.options.session.checkpoint_every);
            self.publish_dir();
            return;
        }
        if now.duration_since(open.last_checkpoint) < open.every
            || open.rows == open.rows_checkpointed
        {
            return;
        }
        if open.failed.swap(false, Ordering::AcqRel) {
            TileBatch::mark_all_dirty(canvas);
        }
        let batch = TileBatch::take_dirty(canvas);
        open.last_checkpoint = now;
        open.rows_checkpointed = open.rows;
        let _ = open.tx.send(WriterMsg::Checkpoint(batch));
    }

    /// Finishes the open session (last checkpoint, and the `finished` marker if `mark`) on its
    /// writer thread.
    pub fn finish_session(&mut self, mark: bool, canvas: &mut Canvas) {
        let Some(mut open) = self.open.take() else {
            return;
        };
        if open.failed.swap(false, Ordering::AcqRel) {
            TileBatch::mark_all_dirty(canvas);
        }
        let batch = TileBatch::take_dirty(canvas);
        let _ = open.tx.send(WriterMsg::Finish(batch, mark));
        if let Some(t) = open.thread.take() {
            self.finishing.push(t);
        }
        self.publish_dir();
    }

    /// Finishes the open session and waits for every writer: on stop and when journalling is
    /// turned off, so that the last checkpoint is on disk when the engine is gone.
    pub fn close(mut self, canvas: &mut Canvas) {
        self.finish_session(true, canvas);
        for t in std::mem::take(&mut self.finishing) {
            if t.join().is_err() {
                tracing::error!("the session writer thread panicked");
            }
        }
        if let Ok(mut d) = self.stats.session_dir.lock() {
            *d = None;
        }
    }
}

impl ScanSink for Journal {
    fn scanned(&mut self, frame: &Scanned<'_>, engine: &mut Engine) -> Result<(), ScannerError> {
        if let Some(report) = frame.report {
            let row = JournalRow {
                sequence: frame.sequence,
                pose: report.pose,
                status: report.status,
            };
            self.row(row, engine.canvas_mut(), (frame.width, frame.height));
        }
        Ok(())
    }
}
