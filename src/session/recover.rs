//! Recovery of a killed scan: the mosaic of the last complete checkpoint, rebuilt tile by tile
//! through the public canvas API, and every pose the journal kept (including frames after the
//! checkpoint, which the mosaic does not hold yet).
//!
//! Recovery is best-effort: a damaged or missing tile, a damaged journal row, a missing journal
//! or an unreadable manifest costs only what it holds; everything intact is recovered and each
//! loss is listed in [`Recovered::damaged`] with its file. Sizes read from files are bounded
//! before anything is allocated: tile files must have the exact size of the session's tiles, and
//! a tile key beyond [`MAX_EXTENT_PX`] from the scan's origin is refused as damage (the mosaic
//! image spans the tiles' bounding box).

use std::path::{Path, PathBuf};

use crate::geometry::Pose;
use crate::mosaic::{Canvas, TrackStatus};

use super::checkpoint::{decode_tile, tile_path, toml_message, Checkpoint};
use super::journal::{self, JournalRow};
use super::{
    SessionError, SessionInfo, CHECKPOINT_FILE, FINISHED_FILE, INFO_FILE, JOURNAL_FILE,
    RECOVERED_DIR, TILES_DIR,
};

/// Farthest a recovered tile may reach from the scan's origin, pixels, on each axis (0.9 m at
/// the scanner's 18 px/mm): the mosaic image of the tiles' bounding box is then at most
/// 32768 x 32768 pixels, whatever a damaged manifest names.
pub const MAX_EXTENT_PX: i64 = 1 << 14;

/// Largest `session.toml` or `checkpoint.toml` read (a manifest lists about 20 bytes a tile).
pub(crate) const MAX_MANIFEST_BYTES: u64 = 64 << 20;

/// Something recovery could not read, and what it cost.
#[derive(Debug, Clone, PartialEq)]
pub struct Damage {
    pub path: PathBuf,
    pub message: String,
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.path.display(), self.message)
    }
}

/// A session as found on disk.
#[derive(Debug, Clone)]
pub struct Recovered {
    pub dir: PathBuf,
    pub info: SessionInfo,
    /// The last complete checkpoint, if one was made.
    pub checkpoint: Option<Checkpoint>,
    /// The checkpointed mosaic (empty without a checkpoint); tiles are clean.
    pub canvas: Canvas,
    /// Every intact journal row.
    pub poses: Vec<JournalRow>,
    /// The frame number of each of `poses` (a damaged row leaves a gap).
    pub pose_frames: Vec<u64>,
    /// Rows in the journal, intact or damaged: the frames journalled.
    pub journalled: u64,
    /// Journal bytes up to the last whole row (appending resumes there).
    pub journal_bytes: u64,
    /// The journal's last row was torn by the crash and dropped (the frame being written when
    /// the process died; not counted as damage).
    pub torn_tail: bool,
    /// Every tile, journal row or file that could not be recovered.
    pub damaged: Vec<Damage>,
    /// The scan had been stopped cleanly.
    pub finished: bool,
}

impl Recovered {
    /// Frames processed after the last checkpoint: in the journal, not in the mosaic.
    pub fn frames_after_checkpoint(&self) -> u64 {
        let done = self.checkpoint.as_ref().map_or(0, |c| c.frames);
        self.journalled.saturating_sub(done)
    }

    /// True when nothing was lost: every tile and journal row read back intact.
    pub fn is_complete(&self) -> bool {
        self.damaged.is_empty()
    }

    /// Where the scanner was last known to be: the last journalled pose, else the checkpoint's.
    pub fn last_pose(&self) -> Option<Pose> {
        self.poses
            .last()
            .map(|r| r.pose)
            .or_else(|| self.checkpoint.as_ref().and_then(|c| c.last()).map(|l| l.1))
    }
}

/// Reads a text file of at most `max` bytes (checked before reading).
pub(crate) fn read_bounded(path: &Path, max: u64) -> Result<String, std::io::Error> {
    let len = std::fs::metadata(path)?.len();
    if len > max {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("{len} bytes, more than the {max} a manifest may have"),
        ));
    }
    std::fs::read_to_string(path)
}

/// Reads `session.toml`.
pub fn load_info(dir: &Path) -> Result<SessionInfo, SessionError> {
    let path = dir.join(INFO_FILE);
    let text = match read_bounded(&path, MAX_MANIFEST_BYTES) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(SessionError::NotASession {
                path: dir.to_path_buf(),
            })
        }
        Err(e) => return Err(SessionError::io(&path, e)),
    };
    let info: SessionInfo = toml::from_str(&text).map_err(|e| SessionError::BadManifest {
        message: toml_message(&text, &e),
        path: path.clone(),
    })?;
    let valid_tile = info.tile_size.is_power_of_two() && (16..=4096).contains(&info.tile_size);
    if !valid_tile || info.frame_width == 0 || info.frame_height == 0 {
        return Err(SessionError::BadManifest {
            path,
            message: format!(
                "tile_size {} (a power of two in 16..=4096) or frame size {}x{} is invalid",
                info.tile_size, info.frame_width, info.frame_height
            ),
        });
    }
    Ok(info)
}

/// The newest file of each tile in `tiles/`, by its name `X_Y.G.tile`: what a damaged manifest
/// is replaced with (a checkpoint cut short may have left newer tiles than the last manifest
/// named; they are the newer picture all the same).
fn tiles_on_disk(dir: &Path) -> Vec<[i64; 3]> {
    let mut newest: std::collections::BTreeMap<(i64, i64), i64> = Default::default();
    let entries = std::fs::read_dir(dir.join(TILES_DIR)).into_iter().flatten();
    for e in entries.flatten() {
        let name = e.file_name();
        let Some(stem) = name.to_str().and_then(|n| n.strip_suffix(".tile")) else {
            continue;
        };
        let parsed = stem.split_once('.').and_then(|(key, g)| {
            let (x, y) = key.split_once('_')?;
            Some((x.parse().ok()?, y.parse().ok()?, g.parse::<i64>().ok()?))
        });
        if let Some((x, y, g)) = parsed {
            let e = newest.entry((x, y)).or_insert(g);
            *e = (*e).max(g);
        }
    }
    newest.into_iter().map(|((x, y), g)| [x, y, g]).collect()
}

/// Reads one tile file, its size checked against the session's before it is read.
fn read_tile(
    path: &Path,
    key: (i64, i64),
    size: usize,
) -> Result<crate::mosaic::canvas::Tile, String> {
    let s = size as i64;
    let reach = |k: i64| {
        k.saturating_mul(s)
            .abs()
            .max(k.saturating_add(1).saturating_mul(s).abs())
    };
    if reach(key.0) > MAX_EXTENT_PX || reach(key.1) > MAX_EXTENT_PX {
        return Err(format!(
            "tile ({}, {}) lies beyond the {MAX_EXTENT_PX} px from the origin a scan can reach: the manifest is damaged",
            key.0, key.1
        ));
    }
    let expected = super::checkpoint::tile_file_len(size) as u64;
    let len = std::fs::metadata(path).map_err(|e| e.to_string())?.len();
    if len != expected {
        return Err(format!(
            "{len} bytes, a {size}x{size} tile file has {expected}"
        ));
    }
    let bytes = std::fs::read(path).map_err(|e| e.to_string())?;
    decode_tile(&bytes, key, size, path).map_err(|e| match e {
        SessionError::BadTile { message, .. } => message,
        other => other.to_string(),
    })
}

/// Rebuilds a session's mosaic and poses, best-effort (see the module doc). Reads only; changes
/// nothing on disk. Fails only when the folder is no session or its `session.toml` is
/// unreadable (without it the tiles cannot be read).
pub fn recover(dir: &Path) -> Result<Recovered, SessionError> {
    let info = load_info(dir)?;
    let mut damaged = Vec::new();
    let (checkpoint, tiles) = match Checkpoint::load(dir) {
        Ok(c) => {
            let tiles = c.as_ref().map(|c| c.tiles.clone()).unwrap_or_default();
            (c, tiles)
        }
        Err(e) => {
            let tiles = tiles_on_disk(dir);
            damaged.push(Damage {
                path: dir.join(CHECKPOINT_FILE),
                message: format!(
                    "{e}; the newest of the {} tile files in {TILES_DIR}/ are used instead",
                    tiles.len()
                ),
            });
            (None, tiles)
        }
    };
    let size = info.tile_size as usize;
    let mut canvas = Canvas::new(info.tile_size);
    for &[x, y, g] in &tiles {
        let path = tile_path(dir, (x, y), g.max(0) as u64);
        match read_tile(&path, (x, y), size) {
            // Sizes were checked by decode_tile, so the canvas accepts every tile.
            Ok(tile) => {
                let _ = canvas.insert_tile((x, y), tile);
            }
            Err(message) => damaged.push(Damage {
                path,
                message: format!("damaged tile, left out of the mosaic: {message}"),
            }),
        }
    }
    let journal_path = dir.join(JOURNAL_FILE);
    let contents = match journal::read(&journal_path) {
        Ok(c) => c,
        Err(e) => {
            damaged.push(Damage {
                path: journal_path.clone(),
                message: format!("no poses recovered: {e}"),
            });
            Default::default()
        }
    };
    for (line, message) in &contents.damaged {
        damaged.push(Damage {
            path: journal_path.clone(),
            message: format!(
                "line {line}: damaged row, pose of frame {} lost: {message}",
                line - 1
            ),
        });
    }
    Ok(Recovered {
        dir: dir.to_path_buf(),
        info,
        checkpoint,
        canvas,
        journalled: contents.journalled(),
        poses: contents.rows,
        pose_frames: contents.frames,
        journal_bytes: contents.valid_bytes,
        torn_tail: contents.torn_tail,
        damaged,
        finished: dir.join(FINISHED_FILE).exists(),
    })
}

/// What [`write_recovered`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct RecoveredFiles {
    /// `None` when nothing had been checkpointed.
    pub mosaic: Option<PathBuf>,
    pub poses: PathBuf,
    /// Mosaic size in pixels.
    pub size: Option<(u32, u32)>,
}

/// Writes `DIR/recovered/mosaic.png` (with its DPI) and `DIR/recovered/poses.csv`
/// (`frame,sequence,x,y,theta,status`, the console's session format).
pub fn write_recovered(r: &Recovered) -> Result<RecoveredFiles, SessionError> {
    let out = r.dir.join(RECOVERED_DIR);
    std::fs::create_dir_all(&out).map_err(|e| SessionError::io(&out, e))?;
    let mosaic = out.join("mosaic.png");
    let size = if r.canvas.bounds().is_some() {
        Some(
            crate::mosaic::export::save_png(&r.canvas, &mosaic, r.info.px_per_mm)
                .map_err(|e| SessionError::io(&mosaic, e))?,
        )
    } else {
        None
    };
    let mut text = String::with_capacity(64 * r.poses.len() + 40);
    text.push_str("frame,sequence,x,y,theta,status\n");
    for (&k, row) in r.pose_frames.iter().zip(&r.poses) {
        let word = match row.status {
            TrackStatus::Ok => "ok",
            TrackStatus::Weak => "weak",
            TrackStatus::Lost => "lost",
        };
        text.push_str(&format!(
            "{k},{},{},{},{},{word}\n",
            row.sequence, row.pose.x, row.pose.y, row.pose.theta
        ));
    }
    let poses = out.join("poses.csv");
    crate::fsio::write_atomic(&poses, text.as_bytes())?;
    Ok(RecoveredFiles {
        mosaic: size.map(|_| mosaic),
        poses,
        size,
    })
}

/// Session folders directly under `root` (or `root` itself) that were not stopped cleanly:
/// scans killed mid-way, newest name last.
pub fn unfinished_sessions(root: &Path) -> Vec<PathBuf> {
    let is_unfinished = |d: &Path| d.join(INFO_FILE).is_file() && !d.join(FINISHED_FILE).exists();
    if is_unfinished(root) {
        return vec![root.to_path_buf()];
    }
    let mut out: Vec<PathBuf> = std::fs::read_dir(root)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_dir() && is_unfinished(p))
        .collect();
    out.sort();
    out
}
