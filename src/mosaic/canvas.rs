//! The mosaic canvas: an unbounded plane of RGB tiles allocated only where the camera has been, so
//! memory follows the covered area, not its bounding box; and at most a budget of tiles stays in
//! memory, the least recently pasted ones going to a [`TileStore`] (the session's spill file), so
//! memory stays bounded however large the scan grows.
//!
//! Mosaic pixel `(X, Y)` is the world square `[X, X+1) x [Y, Y+1)`; world coordinates are those of
//! [`crate::geometry::Pose`]. Frames are pasted without blending (the thesis' rough mosaic, which
//! shows alignment errors) or feathered towards their border.
//!
//! The engine knows no disk: the store is a trait, with [`MemoryStore`] here and the file-backed
//! store in `crate::session::spill`. Every read path ([`Canvas::pixel`], the overview,
//! [`Canvas::read_rgba`], [`Canvas::for_each_tile`]) sees spilled tiles as if they were resident.

use std::collections::{HashMap, HashSet};

use crate::geometry::{frame_centre, Pose};

use super::config::BlendMode;

/// A tile's position: mosaic pixel `(X, Y)` is in tile `(X >> log2(size), Y >> log2(size))`.
pub type TileKey = (i64, i64);

/// Largest frame side the canvas pastes: larger frames are refused before any arithmetic on
/// their size (the biggest camera here is 1024 x 768).
pub const MAX_FRAME_SIDE: u32 = 16384;

/// Largest mosaic coordinate magnitude (pixels): 2^32 px is 238 km at 18 px/mm. Keeping every
/// footprint inside it keeps tile keys and `key * size` far from `i64` overflow.
pub const MAX_CANVAS_COORD: i64 = 1 << 32;

/// Errors of the canvas and its tile stores.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CanvasError {
    #[error("frame of {width}x{height} is larger than the canvas accepts ({cap} px a side) or its buffer of {len} bytes is short")]
    FrameSize {
        width: u32,
        height: u32,
        len: usize,
        cap: u32,
    },
    #[error("frame footprint reaches mosaic coordinate {coord}, beyond the canvas extent of +-{cap} px (pose {pose:?})")]
    OutOfExtent { coord: f64, cap: i64, pose: Pose },
    #[error("tile key ({x}, {y}) is outside the canvas extent of +-{cap} px for {size}-px tiles")]
    TileKey {
        x: i64,
        y: i64,
        size: usize,
        cap: i64,
    },
    #[error("tile store: {0}")]
    Store(#[from] TileStoreError),
}

/// Errors of a [`TileStore`].
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TileStoreError {
    #[error("{what}: {source}")]
    Io {
        what: String,
        #[source]
        source: std::io::Error,
    },
    #[error("tile ({x}, {y}): {message}")]
    Damaged { x: i64, y: i64, message: String },
    #[error("{0}")]
    Limit(String),
}

/// Where the canvas keeps the tiles it evicts from memory. Keys and tile sizes are the canvas'
/// own (already bounded); an implementation still checks what it reads back.
pub trait TileStore: Send + std::fmt::Debug {
    /// Stores `tile` under `key`, replacing any earlier copy.
    fn put(&mut self, key: TileKey, tile: &Tile) -> Result<(), TileStoreError>;
    /// Copies the tile stored under `key` into `into` (buffers of the canvas' tile size); false
    /// when the store has no such tile.
    fn read(&self, key: TileKey, into: &mut Tile) -> Result<bool, TileStoreError>;
    /// Copies row `ly` of the tile under `key` into `rgb` (`3 * size` bytes) and `covered`
    /// (`size` bytes); false when the store has no such tile. For sparse reads (the preview's
    /// overview); the default reads the whole tile.
    fn read_row(
        &self,
        key: TileKey,
        ly: usize,
        rgb: &mut [u8],
        covered: &mut [u8],
    ) -> Result<bool, TileStoreError> {
        let size = covered.len();
        let mut t = Tile::new(size);
        if ly >= size || rgb.len() != 3 * size || !self.read(key, &mut t)? {
            return Ok(false);
        }
        rgb.copy_from_slice(&t.rgb[3 * ly * size..3 * (ly + 1) * size]);
        covered.copy_from_slice(&t.covered[ly * size..(ly + 1) * size]);
        Ok(true)
    }
    /// Forgets `key` (its copy has been paged back in).
    fn remove(&mut self, key: TileKey);
    /// Forgets everything.
    fn clear(&mut self);
    /// An independent store with the same contents, for a copy of the canvas.
    fn duplicate(&self) -> Result<Box<dyn TileStore>, TileStoreError>;
}

/// The in-memory store: tiles "spilled" here stay in memory. The default of a canvas without a
/// budget (where it is never called), and a disk-free twin of the spill file for tests.
#[derive(Debug, Default, Clone)]
pub struct MemoryStore {
    tiles: HashMap<TileKey, Tile>,
}

impl TileStore for MemoryStore {
    fn put(&mut self, key: TileKey, tile: &Tile) -> Result<(), TileStoreError> {
        self.tiles.insert(key, tile.clone());
        Ok(())
    }

    fn read(&self, key: TileKey, into: &mut Tile) -> Result<bool, TileStoreError> {
        match self.tiles.get(&key) {
            Some(t) if t.rgb.len() == into.rgb.len() && t.covered.len() == into.covered.len() => {
                into.rgb.copy_from_slice(&t.rgb);
                into.covered.copy_from_slice(&t.covered);
                into.dirty = t.dirty;
                Ok(true)
            }
            Some(_) => Err(TileStoreError::Damaged {
                x: key.0,
                y: key.1,
                message: "stored with another tile size".into(),
            }),
            None => Ok(false),
        }
    }

    fn remove(&mut self, key: TileKey) {
        self.tiles.remove(&key);
    }

    fn clear(&mut self) {
        self.tiles.clear();
    }

    fn duplicate(&self) -> Result<Box<dyn TileStore>, TileStoreError> {
        Ok(Box::new(self.clone()))
    }
}

/// One square tile of the canvas.
#[derive(Debug, Clone, PartialEq)]
pub struct Tile {
    /// Packed RGB8, `size * size * 3`.
    pub rgb: Vec<u8>,
    /// 255 where a frame has been pasted, 0 elsewhere; `size * size`.
    pub covered: Vec<u8>,
    /// Set by every paste; cleared by whoever checkpoints the tile.
    pub dirty: bool,
}

impl Tile {
    /// A blank (uncovered, clean) tile of `size` x `size` pixels.
    pub fn new(size: usize) -> Self {
        Tile {
            rgb: vec![0; size * size * 3],
            covered: vec![0; size * size],
            dirty: false,
        }
    }

    fn blank(&mut self) {
        self.rgb.fill(0);
        self.covered.fill(0);
        self.dirty = false;
    }

    /// Bounds of the covered pixels of this tile at `key`, or `None` when nothing is covered.
    fn covered_bounds(&self, key: TileKey, size: usize) -> Option<Bounds> {
        let s = size as i64;
        let mut b: Option<Bounds> = None;
        for ly in 0..size {
            let row = &self.covered[ly * size..(ly + 1) * size];
            let (Some(first), Some(last)) = (
                row.iter().position(|&c| c != 0),
                row.iter().rposition(|&c| c != 0),
            ) else {
                continue;
            };
            let y = key.1 * s + ly as i64;
            let p = Bounds {
                min_x: key.0 * s + first as i64,
                min_y: y,
                max_x: key.0 * s + last as i64 + 1,
                max_y: y + 1,
            };
            b = Some(b.map_or(p, |b| b.union(p)));
        }
        b
    }
}

/// Integer bounds of covered mosaic pixels, inclusive min and exclusive max.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Bounds {
    pub min_x: i64,
    pub min_y: i64,
    pub max_x: i64,
    pub max_y: i64,
}

impl Bounds {
    pub fn width(&self) -> u64 {
        (self.max_x - self.min_x).max(0) as u64
    }
    pub fn height(&self) -> u64 {
        (self.max_y - self.min_y).max(0) as u64
    }
    fn union(self, o: Bounds) -> Bounds {
        Bounds {
            min_x: self.min_x.min(o.min_x),
            min_y: self.min_y.min(o.min_y),
            max_x: self.max_x.max(o.max_x),
            max_y: self.max_y.max(o.max_y),
        }
    }
}

/// A downscaled view of the whole canvas for previews.
#[derive(Debug, Clone, PartialEq)]
pub struct Overview {
    pub width: u32,
    pub height: u32,
    /// Packed RGB8.
    pub rgb: Vec<u8>,
    /// 255 where the sampled mosaic pixel is covered.
    pub covered: Vec<u8>,
    /// World coordinates of the overview's top-left corner.
    pub origin_x: f64,
    pub origin_y: f64,
    /// Mosaic pixels per overview pixel.
    pub scale: f64,
}

/// A tile in memory and when it was last pasted on (the eviction order).
#[derive(Debug, Clone)]
struct Resident {
    tile: Tile,
    used: u64,
}

/// The tiled mosaic.
#[derive(Debug)]
pub struct Canvas {
    size: usize,
    shift: u32,
    tiles: HashMap<TileKey, Resident>,
    /// Keys whose only copy is in `store`.
    spilled: HashSet<TileKey>,
    /// The spilled keys whose tile is dirty (changed since the last checkpoint took it), so that
    /// a checkpoint reads back only those, not every spilled tile.
    spilled_dirty: HashSet<TileKey>,
    store: Box<dyn TileStore>,
    /// Most tiles kept in memory; `usize::MAX` never spills.
    budget: usize,
    /// Paste counter: the `used` stamp of the tiles a paste touches.
    clock: u64,
    /// A tile buffer kept from the last eviction, so that paging in allocates nothing.
    spare: Option<Tile>,
    /// Set when the store failed: spilling stops (memory grows, nothing is lost).
    store_failed: bool,
    bounds: Option<Bounds>,
    pasted: u64,
}

impl Clone for Canvas {
    /// A copy with its own store. When the store cannot be duplicated (a full disk), the copy
    /// holds every tile in memory instead, so that it is never missing any.
    fn clone(&self) -> Self {
        let mut copy = Canvas {
            size: self.size,
            shift: self.shift,
            tiles: self.tiles.clone(),
            spilled: HashSet::new(),
            spilled_dirty: HashSet::new(),
            store: Box::new(MemoryStore::default()),
            budget: self.budget,
            clock: self.clock,
            spare: None,
            store_failed: self.store_failed,
            bounds: self.bounds,
            pasted: self.pasted,
        };
        if self.spilled.is_empty() {
            return copy;
        }
        match self.store.duplicate() {
            Ok(store) => {
                copy.store = store;
                copy.spilled = self.spilled.clone();
                copy.spilled_dirty = self.spilled_dirty.clone();
            }
            Err(e) => {
                tracing::warn!(error = %e, "cannot duplicate the tile store; the canvas copy keeps every tile in memory");
                copy.budget = usize::MAX;
                for &key in &self.spilled {
                    let mut t = Tile::new(self.size);
                    match self.store.read(key, &mut t) {
                        Ok(true) => {
                            copy.tiles.insert(key, Resident { tile: t, used: 0 });
                        }
                        Ok(false) => tracing::error!(?key, "spilled tile missing from its store"),
                        Err(e) => tracing::error!(?key, error = %e, "spilled tile unreadable"),
                    }
                }
            }
        }
        copy
    }
}

impl Canvas {
    /// `tile_size` must be a power of two (validated by the engine config).
    pub fn new(tile_size: u32) -> Self {
        let size = tile_size.clamp(16, 4096).next_power_of_two() as usize;
        Canvas {
            size,
            shift: size.trailing_zeros(),
            tiles: HashMap::new(),
            spilled: HashSet::new(),
            spilled_dirty: HashSet::new(),
            store: Box::new(MemoryStore::default()),
            budget: usize::MAX,
            clock: 0,
            spare: None,
            store_failed: false,
            bounds: None,
            pasted: 0,
        }
    }

    /// Keeps at most `max_resident` tiles (at least 4) in memory, spilling the least recently
    /// pasted ones to `store`. Tiles spilled to the previous store move to the new one, one at a
    /// time; on an error the canvas keeps its previous store.
    pub fn set_store(
        &mut self,
        mut store: Box<dyn TileStore>,
        max_resident: usize,
    ) -> Result<(), CanvasError> {
        if !self.spilled.is_empty() {
            let mut buf = self.spare.take().unwrap_or_else(|| Tile::new(self.size));
            for &key in &self.spilled {
                if self.store.read(key, &mut buf)? {
                    store.put(key, &buf)?;
                }
            }
            self.spare = Some(buf);
        }
        self.store = store;
        self.budget = max_resident.max(4);
        self.store_failed = false;
        self.evict_over_budget();
        Ok(())
    }

    /// The resident-tile budget for a memory budget in bytes (tile pixel data only).
    pub fn tiles_for_bytes(&self, bytes: usize) -> usize {
        (bytes / (self.size * self.size * 4)).max(4)
    }

    pub fn tile_size(&self) -> usize {
        self.size
    }

    /// Covered bounds, or `None` for an empty canvas.
    pub fn bounds(&self) -> Option<Bounds> {
        self.bounds
    }

    /// Tiles of the mosaic, in memory or spilled.
    pub fn tile_count(&self) -> usize {
        self.tiles.len() + self.spilled.len()
    }

    /// Tiles in memory now.
    pub fn resident_count(&self) -> usize {
        self.tiles.len()
    }

    /// Tiles whose only copy is in the store.
    pub fn spilled_count(&self) -> usize {
        self.spilled.len()
    }

    /// True once the store has failed and spilling stopped.
    pub fn store_failed(&self) -> bool {
        self.store_failed
    }

    /// Frames pasted so far.
    pub fn frames_pasted(&self) -> u64 {
        self.pasted
    }

    /// Bytes held in memory by tile pixel data.
    pub fn memory_bytes(&self) -> usize {
        (self.tiles.len() + self.spare.is_some() as usize) * self.size * self.size * 4
    }

    /// Every tile key, resident or spilled, sorted (row by row).
    pub fn tile_keys(&self) -> Vec<TileKey> {
        let mut keys: Vec<TileKey> = self
            .tiles
            .keys()
            .chain(self.spilled.iter())
            .copied()
            .collect();
        keys.sort_unstable_by_key(|&(x, y)| (y, x));
        keys
    }

    /// The tiles in memory. Without a budget that is every tile; with one, use
    /// [`Canvas::for_each_tile`] to see the spilled ones too.
    pub fn tiles(&self) -> impl Iterator<Item = (&(i64, i64), &Tile)> {
        self.tiles.iter().map(|(k, r)| (k, &r.tile))
    }

    /// The tiles in memory, mutably (see [`Canvas::tiles`]).
    pub fn tiles_mut(&mut self) -> impl Iterator<Item = (&(i64, i64), &mut Tile)> {
        self.tiles.iter_mut().map(|(k, r)| (k, &mut r.tile))
    }

    /// Calls `f` on every tile, resident or spilled (spilled ones read one at a time into one
    /// buffer), in no particular order.
    pub fn for_each_tile(&self, mut f: impl FnMut(TileKey, &Tile)) -> Result<(), CanvasError> {
        for (&k, r) in &self.tiles {
            f(k, &r.tile);
        }
        if self.spilled.is_empty() {
            return Ok(());
        }
        let mut buf = Tile::new(self.size);
        for &k in &self.spilled {
            if self.store.read(k, &mut buf)? {
                f(k, &buf);
            }
        }
        Ok(())
    }

    /// Calls `f` on every tile mutably; a spilled tile `f` changes is written back to the store.
    pub fn for_each_tile_mut(
        &mut self,
        mut f: impl FnMut(TileKey, &mut Tile),
    ) -> Result<(), CanvasError> {
        for (&k, r) in self.tiles.iter_mut() {
            f(k, &mut r.tile);
        }
        if self.spilled.is_empty() {
            return Ok(());
        }
        let mut buf = self.spare.take().unwrap_or_else(|| Tile::new(self.size));
        let mut before = Tile::new(self.size);
        let keys: Vec<TileKey> = self.spilled.iter().copied().collect();
        for k in keys {
            if !self.store.read(k, &mut buf)? {
                continue;
            }
            before.clone_from(&buf);
            f(k, &mut buf);
            if buf != before {
                self.store.put(k, &buf)?;
            }
            self.note_spilled_dirty(k, buf.dirty);
        }
        self.spare = Some(buf);
        Ok(())
    }

    /// Calls `f` on every dirty tile mutably (resident ones, and spilled ones read back one at a
    /// time); a spilled tile `f` changes is written back. Reads only the dirty spilled tiles: what
    /// a checkpoint needs, every few seconds, of a scan whose tiles are mostly on disk.
    pub fn for_each_dirty_tile_mut(
        &mut self,
        mut f: impl FnMut(TileKey, &mut Tile),
    ) -> Result<(), CanvasError> {
        for (&k, r) in self.tiles.iter_mut() {
            if r.tile.dirty {
                f(k, &mut r.tile);
            }
        }
        if self.spilled_dirty.is_empty() {
            return Ok(());
        }
        let mut buf = self.spare.take().unwrap_or_else(|| Tile::new(self.size));
        let mut before = Tile::new(self.size);
        let mut keys: Vec<TileKey> = self.spilled_dirty.iter().copied().collect();
        keys.sort_unstable();
        let mut result = Ok(());
        for k in keys {
            match self.store.read(k, &mut buf) {
                Ok(true) => {}
                Ok(false) => {
                    self.spilled_dirty.remove(&k);
                    continue;
                }
                Err(e) => {
                    result = Err(e.into());
                    break;
                }
            }
            before.clone_from(&buf);
            f(k, &mut buf);
            if buf != before {
                if let Err(e) = self.store.put(k, &buf) {
                    result = Err(e.into());
                    break;
                }
            }
            self.note_spilled_dirty(k, buf.dirty);
        }
        self.spare = Some(buf);
        result
    }

    fn note_spilled_dirty(&mut self, key: TileKey, dirty: bool) {
        if dirty {
            self.spilled_dirty.insert(key);
        } else {
            self.spilled_dirty.remove(&key);
        }
    }

    /// Puts a tile back (recovery from a checkpoint). The tile's buffers must match the tile size
    /// and its key the canvas extent.
    pub fn insert_tile(&mut self, key: (i64, i64), tile: Tile) -> bool {
        let n = self.size * self.size;
        if tile.rgb.len() != 3 * n || tile.covered.len() != n || self.check_key(key).is_err() {
            return false;
        }
        let replaced = self.tiles.contains_key(&key) || self.spilled.remove(&key);
        self.spilled_dirty.remove(&key);
        if replaced {
            self.store.remove(key);
        }
        let b = tile.covered_bounds(key, self.size);
        self.tiles.insert(
            key,
            Resident {
                tile,
                used: self.clock,
            },
        );
        if replaced {
            // The old tile may have covered more: recompute from every tile.
            self.recompute_bounds();
        } else if let Some(b) = b {
            self.bounds = Some(self.bounds.map_or(b, |a| a.union(b)));
        }
        self.evict_over_budget();
        self.clock += 1;
        true
    }

    /// Checks that `key` lies inside the canvas extent.
    pub fn check_key(&self, key: TileKey) -> Result<(), CanvasError> {
        let lim = MAX_CANVAS_COORD >> self.shift;
        if key.0.abs() > lim || key.1.abs() > lim {
            return Err(CanvasError::TileKey {
                x: key.0,
                y: key.1,
                size: self.size,
                cap: MAX_CANVAS_COORD,
            });
        }
        Ok(())
    }

    pub fn clear(&mut self) {
        self.tiles.clear();
        self.spilled.clear();
        self.spilled_dirty.clear();
        self.store.clear();
        self.bounds = None;
        self.pasted = 0;
    }

    /// Number of covered mosaic pixels.
    pub fn covered_pixels(&self) -> u64 {
        let mut n = 0u64;
        let counted = self.for_each_tile(|_, t| {
            n += t.covered.iter().filter(|&&c| c != 0).count() as u64;
        });
        if let Err(e) = counted {
            tracing::error!(error = %e, "covered pixel count misses unreadable spilled tiles");
        }
        n
    }

    /// Colour and coverage of one mosaic pixel (a spilled tile is read from the store).
    pub fn pixel(&self, x: i64, y: i64) -> Option<[u8; 3]> {
        let (key, lx, ly) = self.locate(x, y);
        let i = ly * self.size + lx;
        let at = |t: &Tile| {
            (t.covered[i] != 0).then(|| [t.rgb[3 * i], t.rgb[3 * i + 1], t.rgb[3 * i + 2]])
        };
        if let Some(r) = self.tiles.get(&key) {
            return at(&r.tile);
        }
        if !self.spilled.contains(&key) {
            return None;
        }
        let mut t = Tile::new(self.size);
        match self.store.read(key, &mut t) {
            Ok(true) => at(&t),
            Ok(false) => None,
            Err(e) => {
                tracing::error!(?key, error = %e, "spilled tile unreadable");
                None
            }
        }
    }

    /// Copies the mosaic rectangle `width` x `rows` at `(x0, y0)` into `out` as RGBA (alpha is
    /// the coverage; uncovered pixels are zero), reading spilled tiles through `scratch`. Each
    /// tile under the rectangle is read once; memory is the caller's buffers only.
    pub fn read_rgba(
        &self,
        (x0, y0): (i64, i64),
        width: usize,
        rows: usize,
        out: &mut [u8],
        scratch: &mut Option<Tile>,
    ) -> Result<(), CanvasError> {
        let need = width
            .checked_mul(rows)
            .and_then(|n| n.checked_mul(4))
            .filter(|&n| n <= out.len())
            .ok_or_else(|| {
                TileStoreError::Limit(format!(
                    "region {width}x{rows} does not fit a buffer of {} bytes",
                    out.len()
                ))
            })?;
        let out = &mut out[..need];
        out.fill(0);
        if width == 0 || rows == 0 {
            return Ok(());
        }
        let s = self.size as i64;
        let (x1, y1) = (x0 + width as i64, y0 + rows as i64);
        for ty in y0.div_euclid(s)..=(y1 - 1).div_euclid(s) {
            for tx in x0.div_euclid(s)..=(x1 - 1).div_euclid(s) {
                let key = (tx, ty);
                let tile = if let Some(r) = self.tiles.get(&key) {
                    &r.tile
                } else if self.spilled.contains(&key) {
                    let buf = scratch.get_or_insert_with(|| Tile::new(self.size));
                    if buf.covered.len() != self.size * self.size {
                        *buf = Tile::new(self.size);
                    }
                    if !self.store.read(key, buf)? {
                        continue;
                    }
                    &*buf
                } else {
                    continue;
                };
                let (ox, oy) = (tx * s, ty * s);
                let (gx0, gx1) = (x0.max(ox), x1.min(ox + s));
                let (gy0, gy1) = (y0.max(oy), y1.min(oy + s));
                let n = (gx1 - gx0) as usize;
                for gy in gy0..gy1 {
                    let src = ((gy - oy) as usize) * self.size + (gx0 - ox) as usize;
                    let dst = ((gy - y0) as usize * width + (gx0 - x0) as usize) * 4;
                    let cov = &tile.covered[src..src + n];
                    let rgb = &tile.rgb[3 * src..3 * (src + n)];
                    for (k, (px, &c)) in out[dst..dst + 4 * n]
                        .chunks_exact_mut(4)
                        .zip(cov)
                        .enumerate()
                    {
                        if c != 0 {
                            px[..3].copy_from_slice(&rgb[3 * k..3 * k + 3]);
                            px[3] = 255;
                        }
                    }
                }
            }
        }
        Ok(())
    }

    fn locate(&self, x: i64, y: i64) -> ((i64, i64), usize, usize) {
        let mask = (self.size - 1) as i64;
        (
            (x >> self.shift, y >> self.shift),
            (x & mask) as usize,
            (y & mask) as usize,
        )
    }

    fn recompute_bounds(&mut self) {
        self.bounds = None;
        let size = self.size;
        let mut all: Option<Bounds> = None;
        let done = self.for_each_tile(|key, tile| {
            if let Some(b) = tile.covered_bounds(key, size) {
                all = Some(all.map_or(b, |a| a.union(b)));
            }
        });
        if let Err(e) = done {
            tracing::error!(error = %e, "bounds miss unreadable spilled tiles");
        }
        self.bounds = all;
    }

    /// The resident tile at `key`, paged in from the store or created blank, stamped as used now.
    fn resident_mut(&mut self, key: TileKey) -> &mut Tile {
        let clock = self.clock;
        if !self.tiles.contains_key(&key) {
            let mut t = match self.spare.take() {
                Some(mut t) => {
                    t.blank();
                    t
                }
                None => Tile::new(self.size),
            };
            if self.spilled.remove(&key) {
                // The record's dirty flag comes back with the tile.
                self.spilled_dirty.remove(&key);
                match self.store.read(key, &mut t) {
                    Ok(true) => self.store.remove(key),
                    Ok(false) => tracing::error!(?key, "spilled tile missing from its store"),
                    Err(e) => {
                        // Keep the stored copy: the tile starts blank here, and is written
                        // back (over the copy) only if it is evicted again.
                        tracing::error!(?key, error = %e, "spilled tile unreadable; it restarts blank");
                        t.blank();
                    }
                }
            }
            self.tiles.insert(
                key,
                Resident {
                    tile: t,
                    used: clock,
                },
            );
        }
        let r = self.tiles.get_mut(&key).expect("inserted above");
        r.used = clock;
        &mut r.tile
    }

    /// Spills least recently pasted tiles until the resident set fits the budget; tiles of the
    /// paste in progress (stamped with the current clock) stay.
    fn evict_over_budget(&mut self) {
        while self.tiles.len() > self.budget && !self.store_failed {
            let Some((&key, _)) = self
                .tiles
                .iter()
                .filter(|(_, r)| r.used < self.clock)
                .min_by_key(|(_, r)| r.used)
            else {
                return;
            };
            let r = self.tiles.remove(&key).expect("found above");
            match self.store.put(key, &r.tile) {
                Ok(()) => {
                    self.spilled.insert(key);
                    self.note_spilled_dirty(key, r.tile.dirty);
                    self.spare = Some(r.tile);
                }
                Err(e) => {
                    tracing::error!(error = %e, "tile store failed; spilling stops and tiles stay in memory");
                    self.store_failed = true;
                    self.tiles.insert(key, r);
                }
            }
        }
    }

    /// Pastes an RGB frame (`width` x `height`, packed) at `pose` with nearest-neighbour sampling.
    /// A frame the canvas cannot take (see [`Canvas::try_paste`]) is logged and left out.
    pub fn paste(
        &mut self,
        rgb: &[u8],
        width: u32,
        height: u32,
        pose: Pose,
        blend: BlendMode,
        feather: u32,
    ) {
        if let Err(e) = self.try_paste(rgb, width, height, pose, blend, feather) {
            tracing::warn!(error = %e, "frame not pasted");
        }
    }

    /// [`Canvas::paste`], or an error naming why the frame cannot be pasted: a frame side over
    /// [`MAX_FRAME_SIDE`], a short buffer, or a footprint beyond [`MAX_CANVAS_COORD`] (all checked
    /// before anything is allocated).
    pub fn try_paste(
        &mut self,
        rgb: &[u8],
        width: u32,
        height: u32,
        pose: Pose,
        blend: BlendMode,
        feather: u32,
    ) -> Result<(), CanvasError> {
        let size_error = || CanvasError::FrameSize {
            width,
            height,
            len: rgb.len(),
            cap: MAX_FRAME_SIDE,
        };
        if width == 0 || height == 0 || width > MAX_FRAME_SIDE || height > MAX_FRAME_SIDE {
            return Err(size_error());
        }
        let (w, h) = (width as usize, height as usize);
        // Sides are at most 2^14, so the product cannot overflow; still checked, for 32-bit targets.
        let need = w.checked_mul(h).and_then(|n| n.checked_mul(3));
        if !matches!(need, Some(n) if n <= rgb.len()) {
            return Err(size_error());
        }
        let c = frame_centre(width, height);
        let (s, co) = pose.theta.sin_cos();
        // Footprint bounding box in world coordinates.
        let corners = [
            (0.0, 0.0),
            (w as f64, 0.0),
            (0.0, h as f64),
            (w as f64, h as f64),
        ];
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for (px, py) in corners {
            let (dx, dy) = (px - 0.5 - c.x, py - 0.5 - c.y);
            let wx = co * dx - s * dy + pose.x;
            let wy = s * dx + co * dy + pose.y;
            x0 = x0.min(wx);
            y0 = y0.min(wy);
            x1 = x1.max(wx);
            y1 = y1.max(wy);
        }
        let lim = MAX_CANVAS_COORD as f64;
        for coord in [x0, y0, x1, y1] {
            if coord.is_nan() || coord.abs() >= lim {
                return Err(CanvasError::OutOfExtent {
                    coord,
                    cap: MAX_CANVAS_COORD,
                    pose,
                });
            }
        }
        let (bx0, by0, bx1, by1) = (
            x0.floor() as i64,
            y0.floor() as i64,
            x1.ceil() as i64,
            y1.ceil() as i64,
        );
        let size = self.size as i64;
        let mut painted: Option<Bounds> = None;
        for ty in by0.div_euclid(size)..=by1.div_euclid(size) {
            for tx in bx0.div_euclid(size)..=bx1.div_euclid(size) {
                let b = self.paste_tile(
                    rgb,
                    w,
                    h,
                    &pose,
                    (s, co),
                    c.x,
                    c.y,
                    (tx, ty),
                    (bx0, by0, bx1, by1),
                    blend,
                    feather,
                );
                if let Some(b) = b {
                    painted = Some(painted.map_or(b, |p| p.union(b)));
                }
            }
        }
        if let Some(p) = painted {
            self.bounds = Some(self.bounds.map_or(p, |b| b.union(p)));
        }
        self.pasted += 1;
        if self.tiles.len() > self.budget {
            self.evict_over_budget();
        }
        self.clock += 1;
        Ok(())
    }

    #[allow(clippy::too_many_arguments)]
    fn paste_tile(
        &mut self,
        rgb: &[u8],
        w: usize,
        h: usize,
        pose: &Pose,
        (s, co): (f64, f64),
        cx: f64,
        cy: f64,
        (tx, ty): (i64, i64),
        (bx0, by0, bx1, by1): (i64, i64, i64, i64),
        blend: BlendMode,
        feather: u32,
    ) -> Option<Bounds> {
        let size = self.size as i64;
        let (ox, oy) = (tx * size, ty * size);
        let (lx0, lx1) = ((bx0 - ox).max(0), (bx1 - ox + 1).min(size));
        let (ly0, ly1) = ((by0 - oy).max(0), (by1 - oy + 1).min(size));
        if lx0 >= lx1 || ly0 >= ly1 {
            return None;
        }
        // Frame pixel of world point q: p = R^T (q - t) + c. Along a mosaic row, p moves by
        // R^T (1, 0) = (cos, -sin) per pixel.
        let (stepx, stepy) = (co, -s);
        let tile_size = self.size;
        let mut tile: Option<&mut Tile> = None;
        let mut painted: Option<Bounds> = None;
        let (wf, hf) = (w as f64, h as f64);
        for ly in ly0..ly1 {
            let wy = (oy + ly) as f64 + 0.5 - pose.y;
            let wx = (ox + lx0) as f64 + 0.5 - pose.x;
            let sx0 = co * wx + s * wy + cx;
            let sy0 = -s * wx + co * wy + cy;
            // Range of k where the nearest source pixel is inside: -0.5 <= sx0 + k*stepx < w - 0.5.
            let (mut k0, mut k1) = (0.0f64, (lx1 - lx0) as f64);
            for (start, step, limit) in [(sx0, stepx, wf), (sy0, stepy, hf)] {
                if step.abs() < 1e-12 {
                    if !(-0.5..limit - 0.5).contains(&start) {
                        k1 = k0;
                    }
                } else {
                    let a = (-0.5 - start) / step;
                    let b = (limit - 0.5 - start) / step;
                    let (lo, hi) = if a < b { (a, b) } else { (b, a) };
                    k0 = k0.max(lo.ceil());
                    k1 = k1.min(hi.ceil());
                }
            }
            if k0 >= k1 {
                continue;
            }
            let (ka, kb) = (k0 as i64, k1 as i64);
            if tile.is_none() {
                let t = self.resident_mut((tx, ty));
                t.dirty = true;
                tile = Some(t);
            }
            let Some(tile) = tile.as_deref_mut() else {
                continue;
            };
            let row = (ly as usize) * tile_size;
            // Fixed point 16.16 stepping; the clamps guard the last pixel against rounding.
            const ONE: f64 = 65536.0;
            let mut fx = ((sx0 + ka as f64 * stepx + 0.5) * ONE) as i64;
            let mut fy = ((sy0 + ka as f64 * stepy + 0.5) * ONE) as i64;
            let (dfx, dfy) = ((stepx * ONE) as i64, (stepy * ONE) as i64);
            let (wmax, hmax) = (w as i64 - 1, h as i64 - 1);
            let row_start = row + (lx0 + ka) as usize;
            let count = (kb - ka) as usize;
            let dst_rgb = &mut tile.rgb[3 * row_start..3 * (row_start + count)];
            let dst_cov = &mut tile.covered[row_start..row_start + count];
            match blend {
                BlendMode::Overwrite => {
                    copy_row_nearest(dst_rgb, rgb, w, (fx, fy), (dfx, dfy), (wmax, hmax));
                    dst_cov.fill(255);
                }
                BlendMode::Feather => {
                    for (dst, cov) in dst_rgb.chunks_exact_mut(3).zip(dst_cov.iter_mut()) {
                        let px = (fx >> 16).clamp(0, wmax) as usize;
                        let py = (fy >> 16).clamp(0, hmax) as usize;
                        fx += dfx;
                        fy += dfy;
                        let src = 3 * (py * w + px);
                        let edge = px.min(py).min(w - 1 - px).min(h - 1 - py) as u32;
                        let a = if *cov == 0 || feather == 0 {
                            256
                        } else {
                            ((edge + 1) * 256 / feather.max(1)).min(256)
                        };
                        for ch in 0..3 {
                            let old = dst[ch] as u32;
                            let new = rgb[src + ch] as u32;
                            dst[ch] = ((old * (256 - a) + new * a + 128) >> 8) as u8;
                        }
                        *cov = 255;
                    }
                }
            }
            let (x_start, x_end) = (ox + lx0 + ka, ox + lx0 + kb);
            let y = oy + ly;
            let b = Bounds {
                min_x: x_start,
                min_y: y,
                max_x: x_end,
                max_y: y + 1,
            };
            painted = Some(painted.map_or(b, |p| p.union(b)));
        }
        painted
    }

    /// The covered area as one image (uncovered pixels black) with its coverage mask and the world
    /// coordinates of its top-left pixel. Assembles the whole mosaic in memory: for tests and
    /// small mosaics; files are written band by band by `crate::output`.
    pub fn to_image(&self) -> Option<(image::RgbImage, image::GrayImage, (i64, i64))> {
        let b = self.bounds?;
        let (bw, bh) = (b.width() as u32, b.height() as u32);
        let mut img = image::RgbImage::new(bw, bh);
        let mut mask = image::GrayImage::new(bw, bh);
        let s = self.size as i64;
        let done = self.for_each_tile(|(tx, ty), tile| {
            for ly in 0..self.size {
                let y = ty * s + ly as i64 - b.min_y;
                if y < 0 || y >= bh as i64 {
                    continue;
                }
                for lx in 0..self.size {
                    let x = tx * s + lx as i64 - b.min_x;
                    let i = ly * self.size + lx;
                    if x < 0 || x >= bw as i64 || tile.covered[i] == 0 {
                        continue;
                    }
                    img.put_pixel(
                        x as u32,
                        y as u32,
                        image::Rgb([tile.rgb[3 * i], tile.rgb[3 * i + 1], tile.rgb[3 * i + 2]]),
                    );
                    mask.put_pixel(x as u32, y as u32, image::Luma([255]));
                }
            }
        });
        if let Err(e) = done {
            tracing::error!(error = %e, "image misses unreadable spilled tiles");
        }
        Some((img, mask, (b.min_x, b.min_y)))
    }

    /// Point-sampled overview that fits the covered bounds into `max_w` x `max_h`, keeping the
    /// aspect ratio; `None` for an empty canvas.
    pub fn overview(&self, max_w: u32, max_h: u32) -> Option<Overview> {
        let b = self.bounds?;
        let scale = (b.width() as f64 / max_w.max(1) as f64)
            .max(b.height() as f64 / max_h.max(1) as f64)
            .max(1e-9);
        let ow = ((b.width() as f64 / scale).round() as u32).clamp(1, max_w.max(1));
        let oh = ((b.height() as f64 / scale).round() as u32).clamp(1, max_h.max(1));
        self.overview_region(b.min_x as f64, b.min_y as f64, scale, ow, oh)
    }

    /// Point-sampled view of any world region: `width` x `height` pixels from world `(x0, y0)`, each
    /// covering `scale` mosaic pixels. Sampled tile by tile, so that each tile (spilled ones
    /// included) is looked up or read once.
    pub fn overview_region(
        &self,
        x0: f64,
        y0: f64,
        scale: f64,
        width: u32,
        height: u32,
    ) -> Option<Overview> {
        let (ow, oh) = (width as usize, height as usize);
        let mut rgb = vec![0u8; ow * oh * 3];
        let mut covered = vec![0u8; ow * oh];
        // Mosaic column / row sampled by each overview column / row: monotonic, so each tile
        // column / row is a contiguous run of overview columns / rows.
        let xs: Vec<i64> = (0..ow)
            .map(|ox| (x0 + (ox as f64 + 0.5) * scale).floor() as i64)
            .collect();
        let ys: Vec<i64> = (0..oh)
            .map(|oy| (y0 + (oy as f64 + 0.5) * scale).floor() as i64)
            .collect();
        let runs = |v: &[i64]| -> Vec<(i64, usize, usize)> {
            let mut out: Vec<(i64, usize, usize)> = Vec::new();
            for (i, &m) in v.iter().enumerate() {
                let t = m >> self.shift;
                match out.last_mut() {
                    Some(last) if last.0 == t => last.2 = i + 1,
                    _ => out.push((t, i, i + 1)),
                }
            }
            out
        };
        let (col_runs, row_runs) = (runs(&xs), runs(&ys));
        let mask = (self.size - 1) as i64;
        let mut buf: Option<Tile> = None;
        let mut rows: Option<(Vec<u8>, Vec<u8>)> = None;
        for &(ty, r0, r1) in &row_runs {
            for &(tx, c0, c1) in &col_runs {
                let key = (tx, ty);
                let tile = if let Some(r) = self.tiles.get(&key) {
                    &r.tile
                } else if self.spilled.contains(&key) && (r1 - r0) * 8 < self.size {
                    // A few rows of a spilled tile (a zoomed-out view): read just those rows.
                    let (row_rgb, row_cov) = rows
                        .get_or_insert_with(|| (vec![0u8; 3 * self.size], vec![0u8; self.size]));
                    let mut loaded = None;
                    for (oy, &sy) in ys.iter().enumerate().take(r1).skip(r0) {
                        let ly = (sy & mask) as usize;
                        if loaded != Some(ly) {
                            match self.store.read_row(key, ly, row_rgb, row_cov) {
                                Ok(true) => loaded = Some(ly),
                                Ok(false) => break,
                                Err(e) => {
                                    tracing::error!(?key, error = %e, "spilled tile unreadable");
                                    break;
                                }
                            }
                        }
                        for (ox, &sx) in xs.iter().enumerate().take(c1).skip(c0) {
                            let i = (sx & mask) as usize;
                            if row_cov[i] != 0 {
                                let o = oy * ow + ox;
                                rgb[3 * o..3 * o + 3].copy_from_slice(&row_rgb[3 * i..3 * i + 3]);
                                covered[o] = 255;
                            }
                        }
                    }
                    continue;
                } else if self.spilled.contains(&key) {
                    let b = buf.get_or_insert_with(|| Tile::new(self.size));
                    match self.store.read(key, b) {
                        Ok(true) => &*b,
                        Ok(false) => continue,
                        Err(e) => {
                            tracing::error!(?key, error = %e, "spilled tile unreadable");
                            continue;
                        }
                    }
                } else {
                    continue;
                };
                for (oy, &sy) in ys.iter().enumerate().take(r1).skip(r0) {
                    let ly = (sy & mask) as usize;
                    for (ox, &sx) in xs.iter().enumerate().take(c1).skip(c0) {
                        let i = ly * self.size + (sx & mask) as usize;
                        if tile.covered[i] != 0 {
                            let o = oy * ow + ox;
                            rgb[3 * o..3 * o + 3].copy_from_slice(&tile.rgb[3 * i..3 * i + 3]);
                            covered[o] = 255;
                        }
                    }
                }
            }
        }
        Some(Overview {
            width,
            height,
            rgb,
            covered,
            origin_x: x0,
            origin_y: y0,
            scale,
        })
    }
}

/// Nearest-neighbour copy of one mosaic row from the frame: destination pixel `k` takes source
/// pixel `((fx + k dfx) >> 16, (fy + k dfy) >> 16)`, clamped into the frame (16.16 fixed point).
///
/// The hot loop of the rough mosaic. For the usual small rotations the source positions form runs
/// of consecutive pixels on one source row, so whole runs are copied at once (a memcpy of up to a
/// few hundred bytes) instead of pixel by pixel: the run ends where the source row changes or
/// where `dfx < 1.0` makes a source pixel repeat, both found in closed form. The result is
/// exactly that of [`copy_row_nearest_per_pixel`] (a test compares them over random poses); per
/// pixel it was 43 % of a whole `brushcam mosaic` run.
#[inline]
fn copy_row_nearest(
    dst: &mut [u8],
    rgb: &[u8],
    w: usize,
    (mut fx, mut fy): (i64, i64),
    (dfx, dfy): (i64, i64),
    (wmax, hmax): (i64, i64),
) {
    const ONE: i64 = 1 << 16;
    // Runs need the source x to advance by at most one pixel a step and never go back.
    if dfx <= 0 || dfx > ONE {
        copy_row_nearest_per_pixel(dst, rgb, w, (fx, fy), (dfx, dfy), (wmax, hmax));
        return;
    }
    let e = ONE - dfx;
    let total = dst.len() / 3;
    let mut k = 0usize;
    while k < total {
        let (px, py) = (fx >> 16, fy >> 16);
        if px < 0 || px > wmax || py < 0 || py > hmax {
            // Rounding at the very ends of the row: the clamped pixel, one at a time.
            let (cx, cy) = (px.clamp(0, wmax) as usize, py.clamp(0, hmax) as usize);
            let src = 3 * (cy * w + cx);
            dst[3 * k..3 * k + 3].copy_from_slice(&rgb[src..src + 3]);
            fx += dfx;
            fy += dfy;
            k += 1;
            continue;
        }
        // Steps (from this one) that stay on source row `py`.
        let ny = match dfy.cmp(&0) {
            std::cmp::Ordering::Equal => i64::MAX,
            std::cmp::Ordering::Greater => ((py + 1) * ONE - fy + dfy - 1) / dfy,
            std::cmp::Ordering::Less => (fy - py * ONE) / (-dfy) + 1,
        };
        // Steps whose source x is exactly `px + j`: while `frac - j e >= 0`.
        let nx = if e == 0 {
            i64::MAX
        } else {
            (fx - px * ONE) / e + 1
        };
        let n = ny.min(nx).min(wmax - px + 1).min((total - k) as i64).max(1) as usize;
        let src = 3 * (py as usize * w + px as usize);
        dst[3 * k..3 * (k + n)].copy_from_slice(&rgb[src..src + 3 * n]);
        fx += n as i64 * dfx;
        fy += n as i64 * dfy;
        k += n;
    }
}

/// The plain per-pixel form of [`copy_row_nearest`]: used for large rotations, and the reference
/// the run form is tested against.
fn copy_row_nearest_per_pixel(
    dst: &mut [u8],
    rgb: &[u8],
    w: usize,
    (mut fx, mut fy): (i64, i64),
    (dfx, dfy): (i64, i64),
    (wmax, hmax): (i64, i64),
) {
    for d in dst.chunks_exact_mut(3) {
        let px = (fx >> 16).clamp(0, wmax) as usize;
        let py = (fy >> 16).clamp(0, hmax) as usize;
        fx += dfx;
        fy += dfy;
        let src = 3 * (py * w + px);
        let s = &rgb[src..src + 3];
        d[0] = s[0];
        d[1] = s[1];
        d[2] = s[2];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_copy_equals_per_pixel_copy() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let (w, h) = (97usize, 61usize);
        let rgb: Vec<u8> = (0..w * h * 3).map(|_| rng.gen()).collect();
        let (wmax, hmax) = (w as i64 - 1, h as i64 - 1);
        for case in 0..20_000 {
            let theta: f64 = match case % 4 {
                0 => 0.0,
                1 => rng.gen_range(-0.05..0.05),
                2 => rng.gen_range(-3.2..3.2),
                _ => rng.gen_range(-0.000_1..0.000_1),
            };
            let (s, c) = theta.sin_cos();
            let (dfx, dfy) = ((c * 65536.0) as i64, (-s * 65536.0) as i64);
            // Starts a little outside too, where the clamps act.
            let fx = (rng.gen_range(-1.0..w as f64) * 65536.0) as i64;
            let fy = (rng.gen_range(-1.0..h as f64) * 65536.0) as i64;
            let n = rng.gen_range(1..3 * w);
            let mut a = vec![0u8; 3 * n];
            let mut b = vec![0u8; 3 * n];
            copy_row_nearest(&mut a, &rgb, w, (fx, fy), (dfx, dfy), (wmax, hmax));
            copy_row_nearest_per_pixel(&mut b, &rgb, w, (fx, fy), (dfx, dfy), (wmax, hmax));
            assert_eq!(
                a, b,
                "case {case}: theta {theta}, start ({fx}, {fy}), {n} px"
            );
        }
    }

    fn gradient_frame(w: usize, h: usize) -> Vec<u8> {
        let mut v = Vec::with_capacity(w * h * 3);
        for y in 0..h {
            for x in 0..w {
                v.extend_from_slice(&[(x % 256) as u8, (y % 256) as u8, ((x + y) % 256) as u8]);
            }
        }
        v
    }

    #[test]
    fn identity_paste_reproduces_frame() {
        let (w, h) = (40usize, 30usize);
        let f = gradient_frame(w, h);
        let mut c = Canvas::new(16);
        c.paste(
            &f,
            w as u32,
            h as u32,
            Pose::ORIGIN,
            BlendMode::Overwrite,
            0,
        );
        let b = c.bounds().unwrap();
        assert_eq!((b.width(), b.height()), (40, 30));
        // Frame pixel (x, y) lands on mosaic pixel (x - 20, y - 15): centre (19.5, 14.5) -> world 0.
        assert_eq!((b.min_x, b.min_y), (-20, -15));
        for y in 0..h {
            for x in 0..w {
                let got = c.pixel(x as i64 - 20, y as i64 - 15).unwrap();
                assert_eq!(&got[..], &f[3 * (y * w + x)..3 * (y * w + x) + 3]);
            }
        }
        assert_eq!(c.covered_pixels(), 1200);
        assert!(c.pixel(25, 0).is_none());
    }

    #[test]
    fn translated_and_rotated_paste_matches_pose_mapping() {
        let (w, h) = (64u32, 48u32);
        let f = gradient_frame(w as usize, h as usize);
        let pose = Pose::new(300.3, -77.8, 0.4);
        let mut c = Canvas::new(32);
        c.paste(&f, w, h, pose, BlendMode::Overwrite, 0);
        // Every covered mosaic pixel holds the frame pixel nearest to the world point it covers.
        let b = c.bounds().unwrap();
        let mut checked = 0;
        for y in b.min_y..b.max_y {
            for x in b.min_x..b.max_x {
                let (px, py) = pose.world_to_pixel(x as f64 + 0.5, y as f64 + 0.5, w, h);
                let (rx, ry) = (px.round(), py.round());
                let inside = rx >= 0.0 && ry >= 0.0 && rx < w as f64 && ry < h as f64;
                // Skip pixels within rounding distance of the footprint edge or a rounding tie.
                let tie =
                    (px - px.floor() - 0.5).abs() < 1e-3 || (py - py.floor() - 0.5).abs() < 1e-3;
                let edge = px < -0.49 || py < -0.49 || px > w as f64 - 0.51 || py > h as f64 - 0.51;
                if tie || (edge && !inside) {
                    continue;
                }
                match c.pixel(x, y) {
                    Some(got) if inside => {
                        let i = 3 * (ry as usize * w as usize + rx as usize);
                        assert_eq!(&got[..], &f[i..i + 3], "at {x},{y}");
                        checked += 1;
                    }
                    None if !inside => {}
                    other => panic!("at {x},{y}: inside={inside} got {other:?} (p={px},{py})"),
                }
            }
        }
        assert!(checked > 2800, "{checked}");
    }

    #[test]
    fn memory_follows_covered_area() {
        let (w, h) = (32u32, 32u32);
        let f = gradient_frame(32, 32);
        let mut c = Canvas::new(64);
        // Two frames far apart: tiles only around each, not the box between.
        c.paste(&f, w, h, Pose::new(0.0, 0.0, 0.0), BlendMode::Overwrite, 0);
        c.paste(
            &f,
            w,
            h,
            Pose::new(100_000.0, -50_000.0, 0.0),
            BlendMode::Overwrite,
            0,
        );
        assert!(c.tile_count() <= 8, "{}", c.tile_count());
        assert!(c.bounds().unwrap().width() > 100_000);
    }

    #[test]
    fn feather_blends_only_overlap() {
        let (w, h) = (32u32, 32u32);
        let white = vec![200u8; 32 * 32 * 3];
        let black = vec![0u8; 32 * 32 * 3];
        let mut c = Canvas::new(64);
        c.paste(&white, w, h, Pose::ORIGIN, BlendMode::Feather, 8);
        c.paste(
            &black,
            w,
            h,
            Pose::new(8.0, 0.0, 0.0),
            BlendMode::Feather,
            8,
        );
        // New area: pure new frame; deep overlap: mostly new; new frame's edge in overlap: mostly old.
        assert_eq!(c.pixel(23, 0).unwrap(), [0, 0, 0]);
        let edge = c.pixel(-8, 0).unwrap()[0];
        assert!(edge > 150, "{edge}");
        assert_eq!(c.pixel(0, 0).unwrap(), [0, 0, 0]);
    }

    #[test]
    fn overview_samples_and_marks_holes() {
        let f = gradient_frame(16, 16);
        let mut c = Canvas::new(16);
        c.paste(
            &f,
            16,
            16,
            Pose::new(0.0, 0.0, 0.0),
            BlendMode::Overwrite,
            0,
        );
        c.paste(
            &f,
            16,
            16,
            Pose::new(32.0, 0.0, 0.0),
            BlendMode::Overwrite,
            0,
        );
        let o = c.overview(12, 12).unwrap();
        assert_eq!((o.width, o.height), (12, 4));
        // The 16-px gap between the two frames is uncovered in the overview.
        assert_eq!(o.covered[4], 0);
        assert_eq!(o.covered[0], 255);
        assert_eq!(o.covered[11], 255);
    }
}
