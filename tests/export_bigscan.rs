//! The reduced-size `bigscan` bench (benches/bigscan.rs, the same scan and exporters at
//! 3000 x 3000 px): with a 4 MiB tile budget the heap stays bounded through the scan and both
//! exports, far below the mosaic's own size (the 30000 x 30000 px sequence of issue 13 reached
//! 12 GB because `save_png` assembled the mosaic whole). Heap use is measured exactly by a
//! counting allocator, not by timing or the machine's RSS.

#[path = "../benches/support/bigscan.rs"]
mod bigscan;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use brushcam::mosaic::canvas::Canvas;
use brushcam::output::{png::save_png, tiff::save_tiff};
use brushcam::session::spill::SpillFile;

struct Counting;

static NOW: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let p = System.alloc(l);
        if !p.is_null() {
            let n = NOW.fetch_add(l.size(), Ordering::Relaxed) + l.size();
            PEAK.fetch_max(n, Ordering::Relaxed);
        }
        p
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        System.dealloc(p, l);
        NOW.fetch_sub(l.size(), Ordering::Relaxed);
    }
}

#[global_allocator]
static A: Counting = Counting;

/// Heap bytes above what was in use at the start of `f`, at its peak.
fn peak_during<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let base = NOW.load(Ordering::Relaxed);
    PEAK.store(base, Ordering::Relaxed);
    let r = f();
    (r, PEAK.load(Ordering::Relaxed) - base)
}

const MIB: usize = 1 << 20;

// One test in this binary: the allocator's counters are process-wide.
#[test]
fn scan_and_exports_stay_within_the_budget() {
    let side = 3000u32;
    let (fw, fh) = (1024u32, 768u32);
    let dir = tempfile::tempdir().unwrap();
    let mut canvas = Canvas::new(256);
    let budget = canvas.tiles_for_bytes(4 * MIB);
    assert_eq!(budget, 16);
    canvas
        .set_store(
            Box::new(SpillFile::create(dir.path(), 256).unwrap()),
            budget,
        )
        .unwrap();
    let poses = bigscan::raster(side, fw, fh);
    let ((), scan_peak) = peak_during(|| bigscan::scan(&mut canvas, &poses, fw, fh));
    let b = canvas.bounds().unwrap();
    let whole = (b.width() * b.height() * 4) as usize;
    assert!(
        b.width() >= side as u64 - 2 && b.height() >= side as u64 - 2,
        "{b:?}"
    );
    assert!(canvas.spilled_count() > canvas.resident_count());
    // Resident tiles (at most the budget, or the tiles one frame touches: 6 x 5 of 256 px)
    // plus one frame buffer and the spill file's record buffer.
    let tile = 256 * 256 * 4;
    let frame = (fw * fh * 3) as usize;
    assert!(canvas.resident_count() <= 30, "{}", canvas.resident_count());
    assert!(
        scan_peak <= 31 * tile + frame + 2 * MIB,
        "scan heap peak {:.1} MiB",
        scan_peak as f64 / MIB as f64
    );

    let png = dir.path().join("m.png");
    let (size, png_peak) = peak_during(|| save_png(&canvas, &png, Some(18.0)).unwrap());
    assert_eq!(size, (b.width() as u32, b.height() as u32));
    let tif = dir.path().join("m.tif");
    let (_, tif_peak) = peak_during(|| save_tiff(&canvas, &tif, Some(18.0)).unwrap());
    // One band of 256 rows (3 MiB at 3000 px) and the encoders' state; the PNG writer deflates a
    // band in two parts on both cores while the next is read (8.6 MiB measured: three bands); the
    // TIFF adds one band per pyramid level (under a band in all). The whole mosaic is 34 MiB.
    let band = 256 * b.width() as usize * 4;
    for (name, peak, bound) in [
        ("png", png_peak, 3 * band + 2 * MIB),
        ("tiff", tif_peak, 4 * band + 2 * MIB),
    ] {
        assert!(
            peak <= bound && peak < whole / 3,
            "{name} export heap peak {:.1} MiB (bound {:.1} MiB, whole mosaic {:.1} MiB)",
            peak as f64 / MIB as f64,
            bound as f64 / MIB as f64,
            whole as f64 / MIB as f64
        );
    }
    // The files hold the mosaic: spot-check pixels against the canvas through the image crate.
    let img = image::open(&png).unwrap().to_rgba8();
    for &(x, y) in &[
        (0u32, 0u32),
        (1499, 1499),
        (2999.min(size.0 - 1), 17),
        (777, 2222),
    ] {
        let p = img.get_pixel(x, y);
        let c = canvas.pixel(b.min_x + x as i64, b.min_y + y as i64);
        assert_eq!(
            c.map_or([0; 4], |c| [c[0], c[1], c[2], 255]),
            p.0,
            "at {x},{y}"
        );
    }
    let bytes = std::fs::read(&tif).unwrap();
    assert_eq!(&bytes[0..4], b"II\x2b\x00");
}
