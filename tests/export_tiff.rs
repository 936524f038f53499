//! The tiled pyramidal BigTIFF export, read back by an independent decoder (the `tiff` crate;
//! libtiff, OpenSlide and tifffile read it in tests/export_tiff_tools.rs): BigTIFF, 256 x 256 deflate tiles, RGBA with the
//! coverage as alpha, resolution in px/cm, each pyramid level the 2 x 2 coverage-weighted mean of
//! the one above, computed here a second, plain way (issue 13, point 2).

use std::fs::File;
use std::path::Path;

use brushcam::geometry::Pose;
use brushcam::mosaic::canvas::{Canvas, Tile, TileKey, TileStore, TileStoreError};
use brushcam::mosaic::config::BlendMode;
use brushcam::output::{save_mosaic, OutputError};
use brushcam::session::spill::SpillFile;
use rand::{Rng, SeedableRng};
use tiff::decoder::{Decoder, DecodingResult};
use tiff::tags::Tag;

/// A canvas of two rotated noise frames with a gap between them (transparent in the file),
/// spilled through a tiny budget so the export reads tiles back from the store.
fn canvas(dir: &Path) -> Canvas {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut c = Canvas::new(64);
    c.set_store(Box::new(SpillFile::create(dir, 64).unwrap()), 4)
        .unwrap();
    for (x, y, t) in [(0.0, 0.0, 0.1), (420.0, 130.0, -0.2), (150.0, 330.0, 0.0)] {
        let f: Vec<u8> = (0..300 * 220 * 3).map(|_| rng.gen()).collect();
        c.paste(&f, 300, 220, Pose::new(x, y, t), BlendMode::Overwrite, 0);
    }
    assert!(c.spilled_count() > 0);
    c
}

/// The whole mosaic as RGBA (alpha = coverage) the plain way, from the canvas' own image.
fn expected_rgba(c: &Canvas) -> (u32, u32, Vec<u8>) {
    let (rgb, mask, _) = c.to_image().unwrap();
    let mut v = Vec::new();
    for (p, m) in rgb.pixels().zip(mask.pixels()) {
        v.extend_from_slice(&[p[0], p[1], p[2], m[0]]);
    }
    (rgb.width(), rgb.height(), v)
}

/// The next pyramid level, written independently of the exporter: f64 sums per 2 x 2 block.
fn halve(w: u32, h: u32, v: &[u8]) -> (u32, u32, Vec<u8>) {
    let (nw, nh) = (w.div_ceil(2), h.div_ceil(2));
    let mut out = vec![0u8; (nw * nh * 4) as usize];
    for y in 0..nh {
        for x in 0..nw {
            let (mut rgb, mut a) = ([0f64; 3], 0f64);
            for (sx, sy) in [
                (2 * x, 2 * y),
                (2 * x + 1, 2 * y),
                (2 * x, 2 * y + 1),
                (2 * x + 1, 2 * y + 1),
            ] {
                if sx < w && sy < h {
                    let i = ((sy * w + sx) * 4) as usize;
                    let al = v[i + 3] as f64;
                    for c in 0..3 {
                        rgb[c] += v[i + c] as f64 * al;
                    }
                    a += al;
                }
            }
            let o = ((y * nw + x) * 4) as usize;
            if a > 0.0 {
                for c in 0..3 {
                    out[o + c] = (rgb[c] / a + 0.5).floor() as u8;
                }
                out[o + 3] = ((a + 2.0) / 4.0).floor() as u8;
            }
        }
    }
    (nw, nh, out)
}

#[test]
fn bigtiff_pyramid_reads_back_with_the_tiff_crate() {
    let dir = tempfile::tempdir().unwrap();
    let c = canvas(dir.path());
    let path = dir.path().join("mosaic.tif");
    let (w, h) = save_mosaic(&c, &path, Some(18.0)).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(&bytes[0..4], b"II\x2b\x00", "BigTIFF header");
    let (ew, eh, mut want) = expected_rgba(&c);
    assert_eq!((w, h), (ew, eh));
    assert!(w > 512 && h > 256, "{w}x{h}: the test needs a pyramid");

    let mut d = Decoder::new(File::open(&path).unwrap()).unwrap();
    let (mut lw, mut lh) = (w, h);
    let mut level = 0;
    loop {
        assert_eq!(d.dimensions().unwrap(), (lw, lh), "level {level}");
        assert_eq!(d.colortype().unwrap(), tiff::ColorType::RGBA(8));
        assert_eq!(d.chunk_dimensions(), (256, 256), "tiled");
        assert_eq!(d.get_tag_u32(Tag::Compression).unwrap(), 8, "deflate");
        assert_eq!(
            d.get_tag_u32(Tag::NewSubfileType).unwrap(),
            (level > 0) as u32
        );
        assert_eq!(
            d.get_tag_u32(Tag::ResolutionUnit).unwrap(),
            3,
            "centimetres"
        );
        let xres = match d.get_tag(Tag::XResolution).unwrap() {
            tiff::decoder::ifd::Value::Rational(n, den) => n as f64 / den as f64,
            other => panic!("XResolution is {other:?}, not a rational"),
        };
        assert!((xres - 180.0 / (1 << level) as f64).abs() < 1e-3, "{xres}");
        let DecodingResult::U8(got) = d.read_image().unwrap() else {
            panic!("8-bit samples");
        };
        assert!(got == want, "level {level} differs");
        if lw <= 256 && lh <= 256 {
            break;
        }
        assert!(d.more_images(), "level {level} is not the last");
        d.next_image().unwrap();
        (lw, lh, want) = halve(lw, lh, &want);
        level += 1;
    }
    assert!(!d.more_images());
    assert!(level >= 2, "{level}");
    let leftovers = std::fs::read_dir(dir.path())
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .ends_with(".partial")
        })
        .count();
    assert_eq!(leftovers, 0);
}

#[test]
fn format_follows_the_extension() {
    let dir = tempfile::tempdir().unwrap();
    let c = canvas(dir.path());
    let e = save_mosaic(&c, &dir.path().join("mosaic.jpg"), None).unwrap_err();
    assert!(matches!(e, OutputError::Format { .. }));
    assert!(e.to_string().contains("\"jpg\""), "{e}");
    save_mosaic(&c, &dir.path().join("UPPER.TIF"), None).unwrap();
    let b = std::fs::read(dir.path().join("UPPER.TIF")).unwrap();
    assert_eq!(&b[0..4], b"II\x2b\x00");
    // Without px/mm no resolution is claimed.
    let mut d = Decoder::new(File::open(dir.path().join("UPPER.TIF")).unwrap()).unwrap();
    assert!(d.find_tag(Tag::XResolution).unwrap().is_none());
    let empty = Canvas::new(64);
    assert!(matches!(
        save_mosaic(&empty, &dir.path().join("e.tif"), None),
        Err(OutputError::Empty)
    ));
    assert!(!dir.path().join("e.tif").exists());
}

/// A store that takes tiles and then cannot read them back (a spill file on a failing disk).
#[derive(Debug)]
struct Unreadable;

impl TileStore for Unreadable {
    fn put(&mut self, _: TileKey, _: &Tile) -> Result<(), TileStoreError> {
        Ok(())
    }
    fn read(&self, key: TileKey, _: &mut Tile) -> Result<bool, TileStoreError> {
        Err(TileStoreError::Damaged {
            x: key.0,
            y: key.1,
            message: "unreadable".into(),
        })
    }
    fn remove(&mut self, _: TileKey) {}
    fn clear(&mut self) {}
    fn duplicate(&self) -> Result<Box<dyn TileStore>, TileStoreError> {
        Ok(Box::new(Unreadable))
    }
}

#[test]
fn a_failed_export_keeps_the_old_file_and_leaves_no_temporary() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let mut c = Canvas::new(64);
    c.set_store(Box::new(Unreadable), 4).unwrap();
    for (x, y) in [(0.0, 0.0), (400.0, 0.0)] {
        let f: Vec<u8> = (0..300 * 220 * 3).map(|_| rng.gen()).collect();
        c.paste(&f, 300, 220, Pose::new(x, y, 0.0), BlendMode::Overwrite, 0);
    }
    assert!(c.spilled_count() > 0);
    for name in ["old.tif", "old.png"] {
        let path = dir.path().join(name);
        std::fs::write(&path, b"the previous mosaic").unwrap();
        let e = save_mosaic(&c, &path, Some(18.0)).unwrap_err();
        assert!(matches!(e, OutputError::Canvas { .. }), "{name}: {e}");
        assert!(e.to_string().contains("unreadable"), "{e}");
        assert_eq!(std::fs::read(&path).unwrap(), b"the previous mosaic");
    }
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(!names.iter().any(|n| n.ends_with(".partial")), "{names:?}");
}
