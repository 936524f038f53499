//! The canvas' bounded resident set: with a budget, cold tiles go to a store (the session's spill
//! file, or the in-memory store) and every read path sees them as if they had stayed, so that a
//! spilled canvas is indistinguishable from one that kept everything (issue 13, point 2).

use brushcam::geometry::Pose;
use brushcam::mosaic::canvas::{
    Canvas, CanvasError, MemoryStore, Tile, TileKey, TileStore, TileStoreError, MAX_FRAME_SIDE,
};
use brushcam::mosaic::config::BlendMode;
use brushcam::session::spill::SpillFile;
use brushcam::session::TileBatch;
use rand::{Rng, SeedableRng};

/// A deterministic frame of noise (every pixel differs, so a misplaced tile shows).
fn frame(w: u32, h: u32, seed: u64) -> Vec<u8> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..w * h * 3).map(|_| rng.gen()).collect()
}

/// A wandering path of poses over a 1200 x 900 area, with rotations, that comes back over old
/// ground (so spilled tiles are paged back in and pasted over).
fn path(n: usize) -> Vec<Pose> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    (0..n)
        .map(|i| {
            let t = i as f64 / n as f64 * std::f64::consts::TAU * 2.0;
            Pose::new(
                600.0 * t.cos() + rng.gen_range(-20.0..20.0),
                450.0 * (2.0 * t).sin() + rng.gen_range(-20.0..20.0),
                rng.gen_range(-0.3..0.3),
            )
        })
        .collect()
}

fn scan(canvas: &mut Canvas, blend: BlendMode, max_resident: Option<usize>) -> usize {
    let mut peak = 0;
    for (i, p) in path(120).into_iter().enumerate() {
        let f = frame(96, 72, i as u64);
        canvas.paste(&f, 96, 72, p, blend, 6);
        peak = peak.max(canvas.resident_count());
        if let Some(m) = max_resident {
            // A 96 x 72 frame at any angle touches at most 4 x 4 tiles of 32.
            assert!(
                canvas.resident_count() <= m.max(16),
                "{}",
                canvas.resident_count()
            );
        }
    }
    peak
}

fn reference(blend: BlendMode) -> Canvas {
    let mut c = Canvas::new(32);
    scan(&mut c, blend, None);
    c
}

fn assert_same(spilled: &Canvas, reference: &Canvas) {
    assert!(
        spilled.spilled_count() > 0,
        "the test must make tiles spill"
    );
    assert_eq!(spilled.bounds(), reference.bounds());
    assert_eq!(spilled.tile_keys(), reference.tile_keys());
    assert_eq!(spilled.tile_count(), reference.tile_count());
    assert_eq!(spilled.covered_pixels(), reference.covered_pixels());
    assert!(spilled.to_image() == reference.to_image());
    assert_eq!(spilled.overview(300, 200), reference.overview(300, 200));
    // Zoomed out, a spilled tile is read a row at a time.
    assert_eq!(spilled.overview(40, 30), reference.overview(40, 30));
    assert_eq!(
        spilled.overview_region(-700.0, -500.0, 9.3, 160, 120),
        reference.overview_region(-700.0, -500.0, 9.3, 160, 120)
    );
    // A zoomed view crosses tile borders at a non-integer scale.
    assert_eq!(
        spilled.overview_region(-500.3, -300.7, 0.77, 333, 211),
        reference.overview_region(-500.3, -300.7, 0.77, 333, 211)
    );
    let b = reference.bounds().unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    for _ in 0..2000 {
        let (x, y) = (
            rng.gen_range(b.min_x..b.max_x),
            rng.gen_range(b.min_y..b.max_y),
        );
        assert_eq!(spilled.pixel(x, y), reference.pixel(x, y), "at {x},{y}");
    }
    let (w, h) = (b.width() as usize, b.height() as usize);
    let (mut a, mut r) = (vec![0u8; w * h * 4], vec![0u8; w * h * 4]);
    spilled
        .read_rgba((b.min_x, b.min_y), w, h, &mut a, &mut None)
        .unwrap();
    reference
        .read_rgba((b.min_x, b.min_y), w, h, &mut r, &mut None)
        .unwrap();
    assert!(a == r);
}

#[test]
fn a_spilled_canvas_equals_one_that_kept_every_tile() {
    for blend in [BlendMode::Overwrite, BlendMode::Feather] {
        let reference = reference(blend);
        let dir = tempfile::tempdir().unwrap();
        let mut c = Canvas::new(32);
        let store = SpillFile::create(dir.path(), 32).unwrap();
        c.set_store(Box::new(store), 12).unwrap();
        let peak = scan(&mut c, blend, Some(12));
        assert!(peak <= 16, "{peak}");
        assert!(reference.tile_count() > 100, "{}", reference.tile_count());
        assert_same(&c, &reference);
        // A copy (the console's export) has its own store and the same mosaic.
        let copy = c.clone();
        drop(c);
        assert_same(&copy, &reference);
    }
}

#[test]
fn the_in_memory_store_gives_the_same_mosaic() {
    let reference = reference(BlendMode::Overwrite);
    let mut c = Canvas::new(32);
    c.set_store(Box::new(MemoryStore::default()), 5).unwrap();
    scan(&mut c, BlendMode::Overwrite, Some(5));
    assert_same(&c, &reference);
}

#[test]
fn moving_to_a_new_store_keeps_every_tile() {
    let reference = reference(BlendMode::Overwrite);
    let dir = tempfile::tempdir().unwrap();
    let mut c = Canvas::new(32);
    c.set_store(Box::new(MemoryStore::default()), 8).unwrap();
    scan(&mut c, BlendMode::Overwrite, Some(8));
    c.set_store(Box::new(SpillFile::create(dir.path(), 32).unwrap()), 20)
        .unwrap();
    assert!(c.resident_count() <= 20);
    assert_same(&c, &reference);
}

#[test]
fn checkpoint_batches_hold_spilled_tiles() {
    // A tile spilled while dirty must still be in the next checkpoint, and every key must be
    // listed (a key left out drops its tile from the manifest).
    let mut reference = reference(BlendMode::Overwrite);
    let dir = tempfile::tempdir().unwrap();
    let mut c = Canvas::new(32);
    c.set_store(Box::new(SpillFile::create(dir.path(), 32).unwrap()), 10)
        .unwrap();
    scan(&mut c, BlendMode::Overwrite, Some(10));
    let (a, r) = (
        TileBatch::take_dirty(&mut c),
        TileBatch::take_dirty(&mut reference),
    );
    let mut keys = r.keys.clone();
    keys.sort_unstable_by_key(|&(x, y)| (y, x));
    assert_eq!(a.keys, keys);
    assert_eq!(a.changed, r.changed);
    assert_eq!(a.changed.len(), r.keys.len(), "every tile was dirty");
    // Taking marked them clean, spilled ones included; marking dirty reaches them too.
    assert!(TileBatch::take_dirty(&mut c).changed.is_empty());
    TileBatch::mark_all_dirty(&mut c);
    assert_eq!(TileBatch::take_dirty(&mut c).changed.len(), r.keys.len());
}

/// A store that fails every write, like a full disk.
#[derive(Debug)]
struct FullDisk;

impl TileStore for FullDisk {
    fn put(&mut self, _: TileKey, _: &Tile) -> Result<(), TileStoreError> {
        Err(TileStoreError::Io {
            what: "writing spill file".into(),
            source: std::io::Error::new(std::io::ErrorKind::StorageFull, "no space left"),
        })
    }
    fn read(&self, _: TileKey, _: &mut Tile) -> Result<bool, TileStoreError> {
        Ok(false)
    }
    fn remove(&mut self, _: TileKey) {}
    fn clear(&mut self) {}
    fn duplicate(&self) -> Result<Box<dyn TileStore>, TileStoreError> {
        Ok(Box::new(FullDisk))
    }
}

#[test]
fn a_failing_store_keeps_tiles_in_memory_and_loses_nothing() {
    let reference = reference(BlendMode::Overwrite);
    let mut c = Canvas::new(32);
    c.set_store(Box::new(FullDisk), 6).unwrap();
    scan(&mut c, BlendMode::Overwrite, None);
    assert!(c.store_failed());
    assert_eq!(c.spilled_count(), 0);
    assert!(c.to_image() == reference.to_image());
}

#[test]
fn oversized_frames_and_far_poses_are_refused_by_name() {
    let mut c = Canvas::new(32);
    let small = frame(8, 8, 1);
    let e = c
        .try_paste(
            &small,
            MAX_FRAME_SIDE + 1,
            8,
            Pose::ORIGIN,
            BlendMode::Overwrite,
            0,
        )
        .unwrap_err();
    assert!(matches!(e, CanvasError::FrameSize { .. }), "{e}");
    assert!(
        e.to_string().contains("16385x8") && e.to_string().contains("16384"),
        "{e}"
    );
    // A buffer shorter than its stated size.
    let e = c
        .try_paste(&small, 9, 8, Pose::ORIGIN, BlendMode::Overwrite, 0)
        .unwrap_err();
    assert!(e.to_string().contains("192 bytes"), "{e}");
    let far = Pose::new(1e13, 0.0, 0.0);
    let e = c
        .try_paste(&small, 8, 8, far, BlendMode::Overwrite, 0)
        .unwrap_err();
    assert!(matches!(e, CanvasError::OutOfExtent { .. }), "{e}");
    let nan = Pose::new(f64::NAN, 0.0, 0.0);
    assert!(c
        .try_paste(&small, 8, 8, nan, BlendMode::Overwrite, 0)
        .is_err());
    assert_eq!(c.tile_count(), 0, "nothing allocated for refused frames");
    // Tile keys from a damaged checkpoint: refused, not allocated.
    assert!(!c.insert_tile((1 << 40, 0), Tile::new(32)));
    assert!(c
        .check_key((1 << 40, 0))
        .unwrap_err()
        .to_string()
        .contains("1099511627776"));
    assert!(c.insert_tile((3, -2), Tile::new(32)));
    // The engine refuses such a frame size before sizing any buffer from it.
    let Err(e) = brushcam::mosaic::Engine::new(Default::default(), MAX_FRAME_SIDE + 1, 480) else {
        panic!("a {}x480 engine was made", MAX_FRAME_SIDE + 1);
    };
    assert!(
        matches!(e, brushcam::mosaic::EngineError::FrameTooLarge { .. }),
        "{e}"
    );
    assert!(e.to_string().contains("16385x480"), "{e}");
}

/// The in-memory store, counting the tiles read back.
#[derive(Debug, Default)]
struct Counting {
    inner: MemoryStore,
    reads: std::sync::Arc<std::sync::atomic::AtomicUsize>,
}

impl TileStore for Counting {
    fn put(&mut self, key: TileKey, tile: &Tile) -> Result<(), TileStoreError> {
        self.inner.put(key, tile)
    }
    fn read(&self, key: TileKey, into: &mut Tile) -> Result<bool, TileStoreError> {
        self.reads
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        self.inner.read(key, into)
    }
    fn remove(&mut self, key: TileKey) {
        self.inner.remove(key)
    }
    fn clear(&mut self) {
        self.inner.clear()
    }
    fn duplicate(&self) -> Result<Box<dyn TileStore>, TileStoreError> {
        Ok(Box::new(Counting {
            inner: self.inner.clone(),
            reads: self.reads.clone(),
        }))
    }
}

#[test]
fn checkpoints_read_back_only_dirty_spilled_tiles_a_bounded_batch_at_a_time() {
    let mut reference = reference(BlendMode::Overwrite);
    let all = TileBatch::take_dirty(&mut reference);
    let store = Counting::default();
    let reads = store.reads.clone();
    let mut c = Canvas::new(32);
    c.set_store(Box::new(store), 10).unwrap();
    scan(&mut c, BlendMode::Overwrite, Some(10));
    // Batches of at most 7 tiles of 32 px until nothing is dirty: together, every tile once.
    let cap = 7 * 4 * 32 * 32;
    let mut taken = std::collections::BTreeMap::new();
    let mut batches = 0;
    loop {
        let b = TileBatch::take_dirty_at_most(&mut c, cap);
        assert!(b.changed.len() <= 7, "{}", b.changed.len());
        assert_eq!(
            b.keys.len(),
            all.keys.len(),
            "every key is listed in every batch"
        );
        if b.changed.is_empty() {
            break;
        }
        for (k, t) in b.changed {
            assert!(taken.insert(k, t).is_none(), "tile {k:?} taken twice");
        }
        batches += 1;
    }
    assert_eq!(taken, all.changed);
    assert!(batches >= all.changed.len() / 7, "{batches}");
    // Clean now: a checkpoint reads no spilled tile back.
    let before = reads.load(std::sync::atomic::Ordering::Relaxed);
    assert!(TileBatch::take_dirty(&mut c).changed.is_empty());
    assert_eq!(reads.load(std::sync::atomic::Ordering::Relaxed), before);
    // One frame over old ground: only the tiles it touched are dirty and read back (it pages
    // them in, so they are resident, not spilled).
    let f = frame(96, 72, 500);
    c.paste(
        &f,
        96,
        72,
        Pose::new(0.0, 0.0, 0.0),
        BlendMode::Overwrite,
        0,
    );
    let b = TileBatch::take_dirty(&mut c);
    assert!((1..=16).contains(&b.changed.len()), "{}", b.changed.len());
}
