//! Crash-safe scan sessions: while a scan runs, its poses are journalled (appended, fsynced
//! periodically) and the covered mosaic tiles are checkpointed (written to a temporary file, then
//! renamed) every few seconds, so that a killed process loses at most the last few seconds.
//! [`recover`] rebuilds the mosaic of the last complete checkpoint; [`reacquire`] registers the
//! first frame after a reconnect against that mosaic, so scanning resumes onto it.
//!
//! A session folder:
//! ```text
//! DIR/session.toml        what was scanned (frame size, tile size, px/mm, source), written once
//! DIR/poses.journal       `sequence,x,y,theta,status` per processed frame, appended
//! DIR/tiles/X_Y.G.tile    tile (X, Y) as of checkpoint generation G (binary, checksummed)
//! DIR/checkpoint.toml     the last complete checkpoint: generation, frames, pose, tile list
//! DIR/finished            present once the scan was stopped cleanly
//! DIR/spill-P-N.tiles     canvas tiles spilled from memory while the scan runs (scratch, see [`spill`])
//! DIR/recovered/          what `brushcam recover` writes: mosaic.png, poses.csv
//! ```
//! A checkpoint writes its new tiles first and the manifest last; the manifest names the exact
//! tile generation to read, so a checkpoint interrupted half-way leaves the previous one whole.

pub mod checkpoint;
pub mod journal;
pub mod reacquire;
pub mod recover;
pub mod spill;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::geometry::Pose;
use crate::mosaic::{Canvas, FrameReport};

pub use checkpoint::{Checkpoint, CheckpointStats, TileBatch};
pub use journal::{status_word, JournalRow, PoseJournal};
pub use reacquire::{reacquire, Reacquired};
pub use recover::{
    recover, unfinished_sessions, write_recovered, Damage, Recovered, RecoveredFiles,
};

pub const INFO_FILE: &str = "session.toml";
pub const JOURNAL_FILE: &str = "poses.journal";
pub const TILES_DIR: &str = "tiles";
pub const CHECKPOINT_FILE: &str = "checkpoint.toml";
pub const FINISHED_FILE: &str = "finished";
pub const RECOVERED_DIR: &str = "recovered";

/// Errors of session folders; each names the file and, for text files, the line.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SessionError {
    /// A file or folder could not be read or written.
    #[error("{path}: {message}")]
    Io { path: PathBuf, message: String },
    /// The folder is not a session folder (no `session.toml`).
    #[error("{path}: not a scan session folder (no {INFO_FILE})")]
    NotASession { path: PathBuf },
    /// A new session was asked for in a folder that already holds one.
    #[error("{path}: already holds a scan session; refusing to overwrite it")]
    AlreadyExists { path: PathBuf },
    /// `session.toml` or `checkpoint.toml` is malformed.
    #[error("{path}: {message}")]
    BadManifest { path: PathBuf, message: String },
    /// A journal row is malformed (not the torn last row, which is dropped).
    #[error("{path}, line {line}: {message}")]
    Journal {
        path: PathBuf,
        line: usize,
        message: String,
    },
    /// A tile file is damaged or does not match the session's tile size.
    #[error("{path}: damaged tile: {message}")]
    BadTile { path: PathBuf, message: String },
}

impl From<crate::fsio::FsError> for SessionError {
    fn from(e: crate::fsio::FsError) -> Self {
        SessionError::io(&e.path, e.source)
    }
}

impl SessionError {
    pub(crate) fn io(path: &Path, e: impl std::fmt::Display) -> Self {
        SessionError::Io {
            path: path.to_path_buf(),
            message: e.to_string(),
        }
    }
}

/// Marks the session in `dir` finished (stopped cleanly, its work saved): recovery and the next
/// start leave it alone from now on.
pub fn mark_finished(dir: &Path) -> Result<(), SessionError> {
    crate::fsio::write_atomic(&dir.join(FINISHED_FILE), b"scan stopped cleanly\n")?;
    Ok(())
}

/// A new, empty folder under `root` for a session, named by the UTC time
/// (`2024-05-01T12-30-05Z`), with a `-2`, `-3`... suffix when two share a second.
pub fn new_session_dir(root: &Path, now: std::time::SystemTime) -> Result<PathBuf, SessionError> {
    let stamp = humantime::format_rfc3339_seconds(now)
        .to_string()
        .replace(':', "-");
    std::fs::create_dir_all(root).map_err(|e| SessionError::io(root, e))?;
    for k in 1..1000 {
        let name = if k == 1 {
            stamp.clone()
        } else {
            format!("{stamp}-{k}")
        };
        let dir = root.join(name);
        match std::fs::create_dir(&dir) {
            Ok(()) => return Ok(dir),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(SessionError::io(&dir, e)),
        }
    }
    Err(SessionError::io(root, "no free session folder name"))
}

/// What a session scanned, written once at its start.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SessionInfo {
    pub frame_width: u32,
    pub frame_height: u32,
    /// Canvas tile side, pixels.
    pub tile_size: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub px_per_mm: Option<f64>,
    /// RFC 3339 time the scan started.
    pub started: String,
    /// Devices or script that produced the scan, for people reading the folder.
    #[serde(default)]
    pub source: String,
}

/// How often a session makes its work durable.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SessionOptions {
    /// Time between checkpoints of the dirty tiles.
    pub checkpoint_every: Duration,
    /// Journal rows between fsyncs (a checkpoint always fsyncs the journal).
    pub fsync_every: u32,
}

impl Default for SessionOptions {
    fn default() -> Self {
        SessionOptions {
            checkpoint_every: Duration::from_secs(3),
            fsync_every: 30,
        }
    }
}

/// A scan in progress with its journal and checkpoints.
pub struct ScanSession {
    dir: PathBuf,
    info: SessionInfo,
    journal: PoseJournal,
    options: SessionOptions,
    checkpoint: Checkpoint,
    last_checkpoint: Instant,
    frames: u64,
    last: Option<(u64, Pose)>,
}

impl std::fmt::Debug for ScanSession {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ScanSession")
            .field("dir", &self.dir)
            .field("frames", &self.frames)
            .field("generation", &self.checkpoint.generation)
            .finish_non_exhaustive()
    }
}

impl ScanSession {
    /// Starts a new session in `dir` (created if needed; refused if it already holds one).
    pub fn create(
        dir: &Path,
        info: SessionInfo,
        options: SessionOptions,
    ) -> Result<Self, SessionError> {
        std::fs::create_dir_all(dir.join(TILES_DIR))
            .map_err(|e| SessionError::io(&dir.join(TILES_DIR), e))?;
        let info_path = dir.join(INFO_FILE);
        if info_path.exists() {
            return Err(SessionError::AlreadyExists {
                path: dir.to_path_buf(),
            });
        }
        let text = toml::to_string_pretty(&info).map_err(|e| SessionError::io(&info_path, e))?;
        crate::fsio::write_atomic(&info_path, text.as_bytes())?;
        let journal = PoseJournal::create(&dir.join(JOURNAL_FILE), options.fsync_every)?;
        Ok(ScanSession {
            dir: dir.to_path_buf(),
            info,
            journal,
            options,
            checkpoint: Checkpoint::default(),
            last_checkpoint: Instant::now(),
            frames: 0,
            last: None,
        })
    }

    /// Continues a recovered session: the journal is appended to and the next checkpoint builds
    /// on the recovered one. The caller puts `recovered.canvas` back into its engine.
    pub fn resume(
        dir: &Path,
        recovered: &Recovered,
        options: SessionOptions,
    ) -> Result<Self, SessionError> {
        let finished = dir.join(FINISHED_FILE);
        if finished.exists() {
            std::fs::remove_file(&finished).map_err(|e| SessionError::io(&finished, e))?;
        }
        let journal = PoseJournal::append(
            &dir.join(JOURNAL_FILE),
            options.fsync_every,
            recovered.journal_bytes,
        )?;
        let checkpoint = recovered.checkpoint.clone().unwrap_or_default();
        Ok(ScanSession {
            dir: dir.to_path_buf(),
            info: recovered.info.clone(),
            journal,
            options,
            last: recovered
                .poses
                .last()
                .map(|r| (r.sequence, r.pose))
                .or(checkpoint.last()),
            frames: recovered.journalled,
            checkpoint,
            last_checkpoint: Instant::now(),
        })
    }

    pub fn options(&self) -> &SessionOptions {
        &self.options
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn info(&self) -> &SessionInfo {
        &self.info
    }

    /// Frames journalled so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// The last complete checkpoint.
    pub fn last_checkpoint(&self) -> &Checkpoint {
        &self.checkpoint
    }

    /// Journals one processed frame.
    pub fn record(&mut self, sequence: u64, report: &FrameReport) -> Result<(), SessionError> {
        self.record_row(&JournalRow {
            sequence,
            pose: report.pose,
            status: report.status,
        })
    }

    /// Journals one processed frame's row.
    pub fn record_row(&mut self, row: &JournalRow) -> Result<(), SessionError> {
        self.journal.append_row(row)?;
        self.frames += 1;
        self.last = Some((row.sequence, row.pose));
        Ok(())
    }

    pub fn checkpoint_due(&self, now: Instant) -> bool {
        now.duration_since(self.last_checkpoint) >= self.options.checkpoint_every
    }

    /// Checkpoints if one is due.
    pub fn maybe_checkpoint(
        &mut self,
        canvas: &mut Canvas,
        now: Instant,
    ) -> Result<Option<CheckpointStats>, SessionError> {
        if !self.checkpoint_due(now) {
            return Ok(None);
        }
        self.checkpoint(canvas).map(Some)
    }

    /// Book-keeping after either kind of checkpoint.
    fn checkpointed(&mut self, stats: CheckpointStats) -> CheckpointStats {
        self.last_checkpoint = Instant::now();
        tracing::debug!(
            dir = %self.dir.display(),
            generation = stats.generation,
            tiles = stats.tiles_written,
            frames = self.frames,
            "checkpoint"
        );
        stats
    }

    /// Writes the dirty tiles and a new manifest now; clears the tiles' dirty flags.
    pub fn checkpoint(&mut self, canvas: &mut Canvas) -> Result<CheckpointStats, SessionError> {
        self.journal.sync()?;
        let stats = checkpoint::write_checkpoint(
            &self.dir,
            canvas,
            &mut self.checkpoint,
            self.frames,
            self.last,
        )?;
        Ok(self.checkpointed(stats))
    }

    /// Writes a checkpoint of tiles taken off the canvas by [`TileBatch::take_dirty`] (on
    /// another thread than the one that owns the canvas). The batch must cover every frame
    /// recorded so far.
    pub fn checkpoint_batch(&mut self, batch: &TileBatch) -> Result<CheckpointStats, SessionError> {
        self.journal.sync()?;
        let stats = checkpoint::write_batch(
            &self.dir,
            batch,
            &mut self.checkpoint,
            self.frames,
            self.last,
        )?;
        Ok(self.checkpointed(stats))
    }

    /// Ends the scan cleanly: a last checkpoint and the `finished` marker.
    pub fn finish(mut self, canvas: &mut Canvas) -> Result<CheckpointStats, SessionError> {
        let stats = self.checkpoint(canvas)?;
        self.mark_finished()?;
        Ok(stats)
    }

    /// As [`ScanSession::finish`], with the last tiles as a batch.
    pub fn finish_batch(mut self, batch: &TileBatch) -> Result<CheckpointStats, SessionError> {
        let stats = self.checkpoint_batch(batch)?;
        self.mark_finished()?;
        Ok(stats)
    }

    /// Ends the scan with a last checkpoint of `batch` but leaves it unfinished: the console's
    /// save calls [`mark_finished`] once the saved files are written, so that a save that failed
    /// leaves a session the next start restores.
    pub fn close_batch(mut self, batch: &TileBatch) -> Result<CheckpointStats, SessionError> {
        self.checkpoint_batch(batch)
    }

    fn mark_finished(&self) -> Result<(), SessionError> {
        mark_finished(&self.dir)
    }
}
