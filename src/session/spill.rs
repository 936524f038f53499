//! The canvas' spill file: a [`TileStore`] that keeps the tiles evicted from memory in one file of
//! fixed-size records in the session folder, so that a scan of any size runs in bounded memory.
//!
//! A record is a 24-byte header (tile key x and y as little-endian `i64`, a dirty flag, a magic
//! byte, padding) followed by the tile's RGB and coverage planes. Slots are reused after a tile is
//! paged back in. The file is scratch, not an output: it is only ever read by the process that
//! wrote it (checkpoints are what survives a crash), so it is written in place rather than through
//! a temporary, and removed when the store is dropped or, through [`crate::fsio`]'s list of
//! temporaries, by the SIGINT/SIGTERM handler. Its size is bounded before it grows: slot
//! numbers and byte offsets are checked arithmetic against [`MAX_SPILL_BYTES`].

use std::collections::HashMap;
use std::fs::{File, OpenOptions};
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use crate::mosaic::canvas::{Canvas, CanvasError, Tile, TileKey, TileStore, TileStoreError};

/// Largest spill file: 256 GiB (a 14 m x 14 m scan at 18 px/mm).
pub const MAX_SPILL_BYTES: u64 = 256 << 30;

const HEADER: usize = 24;
const MAGIC: u8 = 0xB5;

static NEXT: AtomicU64 = AtomicU64::new(0);

/// Memory a scan's canvas keeps for resident tiles by default: 256 MiB (1024 tiles of 256 px).
pub const DEFAULT_RESIDENT_BYTES: usize = 256 << 20;

/// Gives `canvas` a spill file in `dir` (a session folder) and a budget of `resident_bytes` of
/// tiles in memory; tiles already spilled elsewhere move to it.
pub fn spill_to(canvas: &mut Canvas, dir: &Path, resident_bytes: usize) -> Result<(), CanvasError> {
    let store = SpillFile::create(dir, canvas.tile_size())?;
    let max_resident = canvas.tiles_for_bytes(resident_bytes);
    canvas.set_store(Box::new(store), max_resident)
}

/// A file-backed tile store (see the module doc).
#[derive(Debug)]
pub struct SpillFile {
    path: PathBuf,
    file: File,
    tile_size: usize,
    record: u64,
    slots: HashMap<TileKey, u64>,
    free: Vec<u64>,
    next_slot: u64,
    /// Scratch for one record, so that a put or a read allocates nothing.
    buf: Vec<u8>,
}

impl SpillFile {
    /// Creates a new spill file in `dir` for tiles of `tile_size` (a power of two in 16..=4096).
    pub fn create(dir: &Path, tile_size: usize) -> Result<Self, TileStoreError> {
        if !tile_size.is_power_of_two() || !(16..=4096).contains(&tile_size) {
            return Err(TileStoreError::Limit(format!(
                "spill tile size {tile_size} is not a power of two in 16..=4096"
            )));
        }
        let path = dir.join(format!(
            "spill-{}-{}.tiles",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        ));
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .open(&path)
            .map_err(|e| io(&path, "creating", e))?;
        // Removed on drop; listed so that a SIGINT/SIGTERM handler removes it as well.
        crate::fsio::register_scratch(&path);
        let record = (HEADER + 4 * tile_size * tile_size) as u64;
        Ok(SpillFile {
            path,
            file,
            tile_size,
            record,
            slots: HashMap::new(),
            free: Vec::new(),
            next_slot: 0,
            buf: vec![0; record as usize],
        })
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Tiles stored.
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// Bytes the file spans (slots ever used, including free ones).
    pub fn file_bytes(&self) -> u64 {
        self.next_slot * self.record
    }

    fn offset(&self, slot: u64) -> Result<u64, TileStoreError> {
        slot.checked_mul(self.record)
            .filter(|&o| o.saturating_add(self.record) <= MAX_SPILL_BYTES)
            .ok_or_else(|| {
                TileStoreError::Limit(format!(
                    "{}: spill slot {slot} would pass the {MAX_SPILL_BYTES}-byte cap",
                    self.path.display()
                ))
            })
    }

    fn check_tile(&self, key: TileKey, tile: &Tile) -> Result<(), TileStoreError> {
        let n = self.tile_size * self.tile_size;
        if tile.rgb.len() != 3 * n || tile.covered.len() != n {
            return Err(TileStoreError::Damaged {
                x: key.0,
                y: key.1,
                message: format!(
                    "buffers of {} + {} bytes for a {}-px tile",
                    tile.rgb.len(),
                    tile.covered.len(),
                    self.tile_size
                ),
            });
        }
        Ok(())
    }
}

impl SpillFile {
    /// Checks that the record in `slot` (at `off`) holds `key`; returns its dirty flag.
    fn check_header(&self, key: TileKey, slot: u64, off: u64) -> Result<bool, TileStoreError> {
        let mut header = [0u8; HEADER];
        self.file
            .read_exact_at(&mut header, off)
            .map_err(|e| io(&self.path, "reading", e))?;
        let x = i64::from_le_bytes(header[0..8].try_into().expect("8 bytes"));
        let y = i64::from_le_bytes(header[8..16].try_into().expect("8 bytes"));
        if (x, y) != key || header[17] != MAGIC || header[16] > 1 {
            return Err(TileStoreError::Damaged {
                x: key.0,
                y: key.1,
                message: format!(
                    "spill record {slot} of {} holds ({x}, {y})",
                    self.path.display()
                ),
            });
        }
        Ok(header[16] == 1)
    }
}

fn io(path: &Path, doing: &str, source: std::io::Error) -> TileStoreError {
    TileStoreError::Io {
        what: format!("{doing} spill file {}", path.display()),
        source,
    }
}

impl TileStore for SpillFile {
    fn put(&mut self, key: TileKey, tile: &Tile) -> Result<(), TileStoreError> {
        self.check_tile(key, tile)?;
        let slot = match self.slots.get(&key) {
            Some(&s) => s,
            None => match self.free.last() {
                Some(&s) => s,
                None => self.next_slot,
            },
        };
        let off = self.offset(slot)?;
        let n = self.tile_size * self.tile_size;
        self.buf[0..8].copy_from_slice(&key.0.to_le_bytes());
        self.buf[8..16].copy_from_slice(&key.1.to_le_bytes());
        self.buf[16] = tile.dirty as u8;
        self.buf[17] = MAGIC;
        self.buf[HEADER..HEADER + 3 * n].copy_from_slice(&tile.rgb);
        self.buf[HEADER + 3 * n..].copy_from_slice(&tile.covered);
        self.file
            .write_all_at(&self.buf, off)
            .map_err(|e| io(&self.path, "writing", e))?;
        // Book-keeping only once the record is on file.
        if !self.slots.contains_key(&key) {
            if self.free.last() == Some(&slot) {
                self.free.pop();
            } else {
                self.next_slot += 1;
            }
            self.slots.insert(key, slot);
        }
        Ok(())
    }

    fn read(&self, key: TileKey, into: &mut Tile) -> Result<bool, TileStoreError> {
        let Some(&slot) = self.slots.get(&key) else {
            return Ok(false);
        };
        self.check_tile(key, into)?;
        let off = self.offset(slot)?;
        let n = self.tile_size * self.tile_size;
        let dirty = self.check_header(key, slot, off)?;
        let body = off + HEADER as u64;
        self.file
            .read_exact_at(&mut into.rgb, body)
            .and_then(|()| {
                self.file
                    .read_exact_at(&mut into.covered, body + 3 * n as u64)
            })
            .map_err(|e| io(&self.path, "reading", e))?;
        into.dirty = dirty;
        Ok(true)
    }

    fn read_row(
        &self,
        key: TileKey,
        ly: usize,
        rgb: &mut [u8],
        covered: &mut [u8],
    ) -> Result<bool, TileStoreError> {
        let size = self.tile_size;
        let Some(&slot) = self.slots.get(&key) else {
            return Ok(false);
        };
        if ly >= size || rgb.len() != 3 * size || covered.len() != size {
            return Err(TileStoreError::Damaged {
                x: key.0,
                y: key.1,
                message: format!(
                    "row {ly} into buffers of {} + {} bytes",
                    rgb.len(),
                    covered.len()
                ),
            });
        }
        let off = self.offset(slot)?;
        self.check_header(key, slot, off)?;
        let body = off + HEADER as u64;
        self.file
            .read_exact_at(rgb, body + (3 * ly * size) as u64)
            .and_then(|()| {
                self.file
                    .read_exact_at(covered, body + (3 * size * size + ly * size) as u64)
            })
            .map_err(|e| io(&self.path, "reading", e))?;
        Ok(true)
    }

    fn remove(&mut self, key: TileKey) {
        if let Some(slot) = self.slots.remove(&key) {
            self.free.push(slot);
        }
    }

    fn clear(&mut self) {
        self.slots.clear();
        self.free.clear();
        self.next_slot = 0;
        if let Err(e) = self.file.set_len(0) {
            tracing::warn!(path = %self.path.display(), error = %e, "cannot truncate the spill file");
        }
    }

    fn duplicate(&self) -> Result<Box<dyn TileStore>, TileStoreError> {
        let dir = self.path.parent().unwrap_or_else(|| Path::new("."));
        let mut copy = SpillFile::create(dir, self.tile_size)?;
        let mut t = Tile::new(self.tile_size);
        for &key in self.slots.keys() {
            if self.read(key, &mut t)? {
                copy.put(key, &t)?;
            }
        }
        Ok(Box::new(copy))
    }
}

impl Drop for SpillFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
        crate::fsio::forget_scratch(&self.path);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tile(size: usize, seed: u8) -> Tile {
        let mut t = Tile::new(size);
        for (i, v) in t.rgb.iter_mut().enumerate() {
            *v = (i as u8).wrapping_mul(31).wrapping_add(seed);
        }
        for (i, v) in t.covered.iter_mut().enumerate() {
            *v = if (i + seed as usize).is_multiple_of(3) {
                255
            } else {
                0
            };
        }
        t.dirty = seed % 2 == 1;
        t
    }

    #[test]
    fn records_round_trip_and_slots_are_reused() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = SpillFile::create(dir.path(), 16).unwrap();
        let (a, b) = (tile(16, 1), tile(16, 2));
        s.put((-3, 7), &a).unwrap();
        s.put((4, -1), &b).unwrap();
        let mut got = Tile::new(16);
        assert!(s.read((-3, 7), &mut got).unwrap());
        assert_eq!(got, a);
        assert!(s.read((4, -1), &mut got).unwrap());
        assert_eq!(got, b);
        assert!(!s.read((0, 0), &mut got).unwrap());
        let span = s.file_bytes();
        s.remove((-3, 7));
        s.put((9, 9), &a).unwrap();
        assert_eq!(s.file_bytes(), span, "the freed slot is reused");
        // Overwriting a key keeps its slot.
        s.put((9, 9), &b).unwrap();
        assert_eq!(s.file_bytes(), span);
        assert!(s.read((9, 9), &mut got).unwrap());
        assert_eq!(got, b);
        let (mut row_rgb, mut row_cov) = (vec![0u8; 48], vec![0u8; 16]);
        assert!(s.read_row((4, -1), 5, &mut row_rgb, &mut row_cov).unwrap());
        assert_eq!(row_rgb, b.rgb[5 * 48..6 * 48]);
        assert_eq!(row_cov, b.covered[5 * 16..6 * 16]);
        assert!(s.read_row((4, -1), 16, &mut row_rgb, &mut row_cov).is_err());
        let path = s.path().to_path_buf();
        let copy = s.duplicate().unwrap();
        drop(s);
        assert!(!path.exists(), "the spill file goes with its store");
        assert!(copy.read((4, -1), &mut got).unwrap());
        assert_eq!(got, b);
    }

    #[test]
    fn a_damaged_record_is_an_error_naming_the_tile() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = SpillFile::create(dir.path(), 16).unwrap();
        s.put((1, 2), &tile(16, 3)).unwrap();
        s.file.write_all_at(&5i64.to_le_bytes(), 0).unwrap();
        let e = s.read((1, 2), &mut Tile::new(16)).unwrap_err();
        assert!(e.to_string().contains("(1, 2)"), "{e}");
        let e = s.read((1, 2), &mut Tile::new(32)).unwrap_err();
        assert!(e.to_string().contains("16-px"), "{e}");
        assert!(SpillFile::create(dir.path(), 24).is_err());
    }
}
