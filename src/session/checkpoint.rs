//! Checkpoints of the covered mosaic: each dirty tile is written to its own file through a
//! temporary file and a rename, then the manifest (`checkpoint.toml`) naming every tile's file is
//! replaced the same way. The manifest is the commit point: a process killed before it leaves the
//! previous checkpoint whole, since superseded tile files are removed only after it.
//!
//! Tile files are a small binary format (header, RGB, coverage, FNV-1a checksum): no image crate
//! stores the coverage mask and the tile key together, and PNG encoding would cost more time per
//! checkpoint than the write itself.

use std::collections::{BTreeMap, BTreeSet};
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::fsio::AtomicFile;
use crate::geometry::Pose;
use crate::mosaic::canvas::Tile;
use crate::mosaic::Canvas;

use super::{SessionError, CHECKPOINT_FILE, TILES_DIR};

const TILE_MAGIC: &[u8; 8] = b"BCTILE1\n";
const HEADER_LEN: usize = 8 + 4 + 8 + 8 + 8 + 8;

/// The manifest of one complete checkpoint.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Checkpoint {
    /// Increases by one per checkpoint; 0 means none yet.
    pub generation: u64,
    /// Journal rows (processed frames) the mosaic of this checkpoint includes.
    pub frames: u64,
    /// Camera sequence number of the last of them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sequence: Option<u64>,
    /// Camera pose after the last of them: `[x, y, theta]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pose: Option<[f64; 3]>,
    /// Every tile of the mosaic: `[tile x, tile y, generation of its file]`.
    #[serde(default)]
    pub tiles: Vec<[i64; 3]>,
}

impl Checkpoint {
    /// Sequence number and pose of the last checkpointed frame.
    pub fn last(&self) -> Option<(u64, Pose)> {
        match (self.sequence, self.pose) {
            (Some(s), Some([x, y, t])) => Some((s, Pose::new(x, y, t))),
            _ => None,
        }
    }

    /// Reads `checkpoint.toml`; `None` when the session has none yet.
    pub fn load(dir: &Path) -> Result<Option<Self>, SessionError> {
        let path = dir.join(CHECKPOINT_FILE);
        let text = match super::recover::read_bounded(&path, super::recover::MAX_MANIFEST_BYTES) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(SessionError::io(&path, e)),
        };
        toml::from_str(&text)
            .map(Some)
            .map_err(|e| SessionError::BadManifest {
                message: toml_message(&text, &e),
                path,
            })
    }
}

/// A TOML error as `line N: message`.
pub(crate) fn toml_message(text: &str, e: &toml::de::Error) -> String {
    match e.span() {
        Some(s) => format!(
            "line {}: {}",
            text[..s.start.min(text.len())].matches('\n').count() + 1,
            e.message()
        ),
        None => e.message().to_string(),
    }
}

/// What one checkpoint wrote.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CheckpointStats {
    pub generation: u64,
    pub tiles_written: usize,
    pub tiles_total: usize,
    pub bytes_written: u64,
}

/// FNV-1a, 64 bit: a checksum that catches a torn or damaged tile file, not an adversary.
fn fnv1a(parts: &[&[u8]]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for p in parts {
        for &b in *p {
            h ^= b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

pub(crate) fn tile_path(dir: &Path, key: (i64, i64), generation: u64) -> PathBuf {
    dir.join(TILES_DIR)
        .join(format!("{}_{}.{generation}.tile", key.0, key.1))
}

/// Encodes a tile file.
pub fn encode_tile(key: (i64, i64), generation: u64, size: usize, tile: &Tile) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER_LEN + tile.rgb.len() + tile.covered.len());
    out.extend_from_slice(TILE_MAGIC);
    out.extend_from_slice(&(size as u32).to_le_bytes());
    out.extend_from_slice(&key.0.to_le_bytes());
    out.extend_from_slice(&key.1.to_le_bytes());
    out.extend_from_slice(&generation.to_le_bytes());
    out.extend_from_slice(&fnv1a(&[&tile.rgb, &tile.covered]).to_le_bytes());
    out.extend_from_slice(&tile.rgb);
    out.extend_from_slice(&tile.covered);
    out
}

/// Bytes of the file of a tile of side `size`.
pub fn tile_file_len(size: usize) -> usize {
    HEADER_LEN + 4 * size * size
}

/// Decodes a tile file written for tile `key` of side `size`.
pub fn decode_tile(
    bytes: &[u8],
    key: (i64, i64),
    size: usize,
    path: &Path,
) -> Result<Tile, SessionError> {
    let bad = |message: String| SessionError::BadTile {
        path: path.to_path_buf(),
        message,
    };
    let n = size * size;
    let expected = HEADER_LEN + 4 * n;
    if bytes.len() < HEADER_LEN || &bytes[..8] != TILE_MAGIC {
        return Err(bad("not a brushcam tile file".into()));
    }
    let u32_at = |o: usize| u32::from_le_bytes(bytes[o..o + 4].try_into().unwrap_or([0; 4]));
    let u64_at = |o: usize| u64::from_le_bytes(bytes[o..o + 8].try_into().unwrap_or([0; 8]));
    let file_size = u32_at(8) as usize;
    if file_size != size {
        return Err(bad(format!(
            "tile side {file_size}, the session uses {size}"
        )));
    }
    let (x, y) = (u64_at(12) as i64, u64_at(20) as i64);
    if (x, y) != key {
        return Err(bad(format!(
            "holds tile ({x}, {y}), the manifest expects ({}, {})",
            key.0, key.1
        )));
    }
    if bytes.len() != expected {
        return Err(bad(format!(
            "{} bytes, a {size}x{size} tile has {expected}",
            bytes.len()
        )));
    }
    let rgb = &bytes[HEADER_LEN..HEADER_LEN + 3 * n];
    let covered = &bytes[HEADER_LEN + 3 * n..];
    if fnv1a(&[rgb, covered]) != u64_at(36) {
        return Err(bad("checksum mismatch".into()));
    }
    Ok(Tile {
        rgb: rgb.to_vec(),
        covered: covered.to_vec(),
        dirty: false,
    })
}

fn sync_dir(dir: &Path) {
    // Directory fsync is how POSIX makes a rename durable; where it is refused it is not needed.
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
}

/// The tiles of a checkpoint taken off a canvas, so that another thread can write them while the
/// engine goes on: every tile's key, and copies of the tiles changed since the last batch.
#[derive(Debug, Clone, Default)]
pub struct TileBatch {
    pub tile_size: usize,
    /// Every tile of the mosaic, in canvas order.
    pub keys: Vec<(i64, i64)>,
    /// Copies of the tiles that changed, by key.
    pub changed: BTreeMap<(i64, i64), Tile>,
}

impl TileBatch {
    /// Copies the dirty tiles of `canvas` and marks them clean: the copy is what the next
    /// checkpoint writes. A memory copy of the changed tiles only, so the engine thread is held
    /// up for microseconds, not for the disk.
    pub fn take_dirty(canvas: &mut Canvas) -> TileBatch {
        let tile_size = canvas.tile_size();
        let mut keys = Vec::with_capacity(canvas.tile_count());
        let mut changed = BTreeMap::new();
        for (&key, tile) in canvas.tiles_mut() {
            keys.push(key);
            if tile.dirty {
                tile.dirty = false;
                changed.insert(key, tile.clone());
            }
        }
        TileBatch {
            tile_size,
            keys,
            changed,
        }
    }

    /// Marks every tile of `canvas` dirty, so that the next batch copies all of them (a new
    /// session, or a checkpoint that failed to be written).
    pub fn mark_all_dirty(canvas: &mut Canvas) {
        for (_, tile) in canvas.tiles_mut() {
            tile.dirty = true;
        }
    }
}

/// Writes the dirty tiles of `canvas` and a new manifest after `checkpoint`, which it updates.
pub(crate) fn write_checkpoint(
    dir: &Path,
    canvas: &mut Canvas,
    checkpoint: &mut Checkpoint,
    frames: u64,
    last: Option<(u64, Pose)>,
) -> Result<CheckpointStats, SessionError> {
    let old: BTreeSet<(i64, i64)> = checkpoint.tiles.iter().map(|&[x, y, _]| (x, y)).collect();
    let tiles = canvas
        .tiles()
        .map(|(&key, tile)| (key, (tile.dirty || !old.contains(&key)).then_some(tile)));
    let (stats, written) = write_tiles(dir, canvas.tile_size(), tiles, checkpoint, frames, last)?;
    // Committed: the written tiles are clean.
    for (key, tile) in canvas.tiles_mut() {
        if written.contains(key) {
            tile.dirty = false;
        }
    }
    Ok(stats)
}

/// Writes a [`TileBatch`] as the checkpoint after `checkpoint`, which it updates. A tile in the
/// batch's keys with neither a copy nor a file in the previous checkpoint cannot be written and
/// is left out (with a warning): the caller marks tiles dirty whenever that could happen.
pub(crate) fn write_batch(
    dir: &Path,
    batch: &TileBatch,
    checkpoint: &mut Checkpoint,
    frames: u64,
    last: Option<(u64, Pose)>,
) -> Result<CheckpointStats, SessionError> {
    let tiles = batch.keys.iter().map(|key| (*key, batch.changed.get(key)));
    write_tiles(dir, batch.tile_size, tiles, checkpoint, frames, last).map(|(s, _)| s)
}

/// The checkpoint proper: each tile given a copy is written to a new file of the next
/// generation, each other tile keeps its previous file; the manifest is replaced last; the
/// files it no longer names are removed. Returns the keys written.
fn write_tiles<'a>(
    dir: &Path,
    size: usize,
    tiles: impl Iterator<Item = ((i64, i64), Option<&'a Tile>)>,
    checkpoint: &mut Checkpoint,
    frames: u64,
    last: Option<(u64, Pose)>,
) -> Result<(CheckpointStats, BTreeSet<(i64, i64)>), SessionError> {
    let generation = checkpoint.generation + 1;
    let old: BTreeMap<(i64, i64), u64> = checkpoint
        .tiles
        .iter()
        .map(|&[x, y, g]| ((x, y), g.max(0) as u64))
        .collect();
    let mut files = BTreeMap::new();
    let mut written = BTreeSet::new();
    let mut bytes_written = 0u64;
    for (key, tile) in tiles {
        match (tile, old.get(&key)) {
            (Some(tile), _) => {
                let bytes = encode_tile(key, generation, size, tile);
                let path = tile_path(dir, key, generation);
                write_atomic_nosync_dir(&path, &bytes)?;
                bytes_written += bytes.len() as u64;
                files.insert(key, generation);
                written.insert(key);
            }
            (None, Some(&g)) => {
                files.insert(key, g);
            }
            (None, None) => tracing::warn!(
                dir = %dir.display(),
                "tile ({}, {}) has no copy and no earlier file: left out of the checkpoint",
                key.0,
                key.1
            ),
        }
    }
    sync_dir(&dir.join(TILES_DIR));
    let manifest = Checkpoint {
        generation,
        frames,
        sequence: last.map(|l| l.0),
        pose: last.map(|(_, p)| [p.x, p.y, p.theta]),
        tiles: files.iter().map(|(&(x, y), &g)| [x, y, g as i64]).collect(),
    };
    let path = dir.join(CHECKPOINT_FILE);
    let text = toml::to_string(&manifest).map_err(|e| SessionError::io(&path, e))?;
    crate::fsio::write_atomic(&path, text.as_bytes())?;
    // Committed: the files the manifest no longer names are garbage.
    for (key, g) in &old {
        if files.get(key) != Some(g) {
            let _ = std::fs::remove_file(tile_path(dir, *key, *g));
        }
    }
    *checkpoint = manifest;
    Ok((
        CheckpointStats {
            generation,
            tiles_written: written.len(),
            tiles_total: files.len(),
            bytes_written,
        },
        written,
    ))
}

/// A tile file through [`crate::fsio`], leaving the folder fsync to the caller (once for many
/// tiles).
fn write_atomic_nosync_dir(path: &Path, bytes: &[u8]) -> Result<(), SessionError> {
    let mut f = AtomicFile::create(path)?;
    f.write_all(bytes).map_err(|e| SessionError::io(path, e))?;
    f.commit_no_dir_sync()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mosaic::config::BlendMode;

    #[test]
    fn tile_files_round_trip_and_damage_is_named() {
        let mut c = Canvas::new(16);
        let frame: Vec<u8> = (0..20 * 10 * 3).map(|i| (i % 251) as u8).collect();
        c.paste(&frame, 20, 10, Pose::ORIGIN, BlendMode::Overwrite, 0);
        let (&key, tile) = c.tiles().next().unwrap();
        let bytes = encode_tile(key, 7, 16, tile);
        let p = Path::new("t.tile");
        let back = decode_tile(&bytes, key, 16, p).unwrap();
        assert_eq!(
            (back.rgb.clone(), back.covered.clone()),
            (tile.rgb.clone(), tile.covered.clone())
        );
        let mut damaged = bytes.clone();
        damaged[HEADER_LEN + 5] ^= 1;
        let e = decode_tile(&damaged, key, 16, p).unwrap_err();
        assert!(e.to_string().contains("checksum"), "{e}");
        let e = decode_tile(&bytes[..bytes.len() - 1], key, 16, p).unwrap_err();
        assert!(e.to_string().contains("bytes"), "{e}");
        let e = decode_tile(&bytes, (key.0 + 1, key.1), 16, p).unwrap_err();
        assert!(e.to_string().contains("manifest expects"), "{e}");
        let e = decode_tile(&bytes, key, 32, p).unwrap_err();
        assert!(e.to_string().contains("tile side"), "{e}");
        assert!(decode_tile(b"garbage", key, 16, p).is_err());
    }

    fn sample_tile() -> ((i64, i64), Vec<u8>, Tile) {
        let mut c = Canvas::new(16);
        let frame: Vec<u8> = (0..20 * 10 * 3).map(|i| (i * 7 % 253) as u8).collect();
        c.paste(
            &frame,
            20,
            10,
            Pose::new(3.0, 2.0, 0.0),
            BlendMode::Overwrite,
            0,
        );
        let (&key, tile) = c.tiles().next().unwrap();
        (key, encode_tile(key, 3, 16, tile), tile.clone())
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig {
            cases: 256,
            rng_algorithm: proptest::test_runner::RngAlgorithm::ChaCha,
            ..Default::default()
        })]

        /// Any bytes: an error or a tile of the right size, never a panic.
        #[test]
        fn any_bytes_decode_or_are_refused(bytes in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..2000)) {
            if let Ok(t) = decode_tile(&bytes, (0, 0), 16, Path::new("t")) {
                proptest::prop_assert_eq!((t.rgb.len(), t.covered.len()), (768, 256));
            }
        }

        /// A valid tile file with one flipped bit is refused, or (a bit of the generation
        /// field, which names the file and is not checked) decodes to the same pixels.
        #[test]
        fn a_flipped_bit_is_caught(at in 0usize..(HEADER_LEN + 4 * 256), bit in 0u8..8) {
            let (key, mut bytes, tile) = sample_tile();
            bytes[at] ^= 1 << bit;
            match decode_tile(&bytes, key, 16, Path::new("t")) {
                Err(_) => {}
                Ok(t) => {
                    proptest::prop_assert!((28..36).contains(&at), "flip at {} accepted", at);
                    proptest::prop_assert_eq!(t.rgb, tile.rgb);
                    proptest::prop_assert_eq!(t.covered, tile.covered);
                }
            }
        }
    }
}
