//! Recovery of a killed scan: the mosaic of the last complete checkpoint, rebuilt tile by tile
//! through the public canvas API, and every pose the journal kept (including frames after the
//! checkpoint, which the mosaic does not hold yet).

use std::path::{Path, PathBuf};

use crate::geometry::Pose;
use crate::mosaic::{Canvas, TrackStatus};

use super::checkpoint::{decode_tile, tile_path, toml_message, write_atomic, Checkpoint};
use super::journal::{self, JournalRow};
use super::{SessionError, SessionInfo, FINISHED_FILE, INFO_FILE, JOURNAL_FILE, RECOVERED_DIR};

/// A session as found on disk.
#[derive(Debug, Clone)]
pub struct Recovered {
    pub dir: PathBuf,
    pub info: SessionInfo,
    /// The last complete checkpoint, if one was made.
    pub checkpoint: Option<Checkpoint>,
    /// The checkpointed mosaic (empty without a checkpoint); tiles are clean.
    pub canvas: Canvas,
    /// Every whole journal row.
    pub poses: Vec<JournalRow>,
    /// Journal bytes up to the last whole row (appending resumes there).
    pub journal_bytes: u64,
    /// The journal's last row was torn by the crash and dropped.
    pub torn_tail: bool,
    /// The scan had been stopped cleanly.
    pub finished: bool,
}

impl Recovered {
    /// Frames processed after the last checkpoint: in the journal, not in the mosaic.
    pub fn frames_after_checkpoint(&self) -> u64 {
        let done = self.checkpoint.as_ref().map_or(0, |c| c.frames);
        (self.poses.len() as u64).saturating_sub(done)
    }

    /// Where the scanner was last known to be: the last journalled pose, else the checkpoint's.
    pub fn last_pose(&self) -> Option<Pose> {
        self.poses
            .last()
            .map(|r| r.pose)
            .or_else(|| self.checkpoint.as_ref().and_then(|c| c.last()).map(|l| l.1))
    }
}

/// Reads `session.toml`.
pub fn load_info(dir: &Path) -> Result<SessionInfo, SessionError> {
    let path = dir.join(INFO_FILE);
    let text = match std::fs::read_to_string(&path) {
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
    let cap = crate::mosaic::canvas::MAX_FRAME_SIDE;
    let valid_frame = (1..=cap).contains(&info.frame_width) && (1..=cap).contains(&info.frame_height);
    if !valid_tile || !valid_frame {
        return Err(SessionError::BadManifest {
            path,
            message: format!(
                "tile_size {} (a power of two in 16..=4096) or frame size {}x{} (1 to {cap} px a side) is invalid",
                info.tile_size, info.frame_width, info.frame_height
            ),
        });
    }
    Ok(info)
}

/// Rebuilds a session's mosaic and poses. Reads only; changes nothing on disk.
pub fn recover(dir: &Path) -> Result<Recovered, SessionError> {
    let info = load_info(dir)?;
    let checkpoint = Checkpoint::load(dir)?;
    let size = info.tile_size as usize;
    let mut canvas = Canvas::new(info.tile_size);
    if let Some(c) = &checkpoint {
        let mut tiles = Vec::with_capacity(c.tiles.len());
        for &[x, y, g] in &c.tiles {
            let path = tile_path(dir, (x, y), g.max(0) as u64);
            let bytes = std::fs::read(&path).map_err(|e| SessionError::io(&path, e))?;
            tiles.push(((x, y), decode_tile(&bytes, (x, y), size, &path)?));
        }
        for (key, tile) in tiles {
            // Sizes were checked by decode_tile, so the canvas accepts every tile.
            let _ = canvas.insert_tile(key, tile);
        }
    }
    let contents = journal::read(&dir.join(JOURNAL_FILE))?;
    Ok(Recovered {
        dir: dir.to_path_buf(),
        info,
        checkpoint,
        canvas,
        poses: contents.rows,
        journal_bytes: contents.valid_bytes,
        torn_tail: contents.torn_tail,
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
    for (k, row) in r.poses.iter().enumerate() {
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
    write_atomic(&poses, text.as_bytes())?;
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
