//! The tiled pyramidal BigTIFF export, read back by an independent decoder (the `tiff` crate,
//! always) and by tifffile (when python3 has it): BigTIFF, 256 x 256 deflate tiles, RGBA with the
//! coverage as alpha, resolution in px/cm, each pyramid level the 2 x 2 coverage-weighted mean of
//! the one above, computed here a second, plain way (issue 13, point 2).

use std::fs::File;
use std::path::Path;

use brushcam::geometry::Pose;
use brushcam::mosaic::canvas::Canvas;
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
            for (sx, sy) in [(2 * x, 2 * y), (2 * x + 1, 2 * y), (2 * x, 2 * y + 1), (2 * x + 1, 2 * y + 1)] {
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
        assert_eq!(d.get_tag_u32(Tag::NewSubfileType).unwrap(), (level > 0) as u32);
        assert_eq!(d.get_tag_u32(Tag::ResolutionUnit).unwrap(), 3, "centimetres");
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
        .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().ends_with(".partial"))
        .count();
    assert_eq!(leftovers, 0);
}

#[test]
fn tifffile_opens_the_pyramid() {
    let probe = std::process::Command::new("python3")
        .args(["-c", "import tifffile, numpy"])
        .output();
    if !probe.is_ok_and(|o| o.status.success()) {
        eprintln!("python3 with tifffile and numpy not found: skipping the tifffile read-back");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let c = canvas(dir.path());
    let path = dir.path().join("mosaic.tiff");
    save_mosaic(&c, &path, Some(18.0)).unwrap();
    let (w, h, want) = expected_rgba(&c);
    let raw = dir.path().join("expected.rgba");
    std::fs::write(&raw, &want).unwrap();
    let script = r#"
import sys, tifffile, numpy
path, raw, w, h = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
want = numpy.fromfile(raw, dtype=numpy.uint8).reshape(h, w, 4)
with tifffile.TiffFile(path) as t:
    assert t.is_bigtiff, "not BigTIFF"
    p = t.pages[0]
    assert p.is_tiled and p.tilewidth == 256 and p.tilelength == 256, "not tiled"
    assert p.shape == (h, w, 4), p.shape
    assert p.compression == 8, p.compression
    assert int(p.tags["ResolutionUnit"].value) == 3
    xr = p.tags["XResolution"].value
    assert abs(xr[0] / xr[1] - 180.0) < 1e-3, xr
    assert (p.asarray() == want).all(), "level 0 pixels differ"
    shapes = [q.shape for q in t.pages]
    assert len(shapes) >= 3, shapes
    for a, b in zip(shapes, shapes[1:]):
        assert b[0] == (a[0] + 1) // 2 and b[1] == (a[1] + 1) // 2, shapes
    levels = len(t.series[0].levels)
    print("pages", shapes, "series levels", levels)
    assert levels == len(shapes), "tifffile sees %d levels of %d pages" % (levels, len(shapes))
"#;
    let out = std::process::Command::new("python3")
        .arg("-c")
        .arg(script)
        .arg(&path)
        .arg(&raw)
        .arg(w.to_string())
        .arg(h.to_string())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "tifffile: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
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

/// Runs a tool if it is installed; `None` when it is not.
fn tool(name: &str, args: &[&std::ffi::OsStr]) -> Option<std::process::Output> {
    std::process::Command::new(name).args(args).output().ok()
}

#[test]
fn libvips_and_openslide_open_the_pyramid() {
    let dir = tempfile::tempdir().unwrap();
    let c = canvas(dir.path());
    let path = dir.path().join("mosaic.tif");
    let (w, h) = save_mosaic(&c, &path, Some(18.0)).unwrap();
    let p = path.as_os_str();
    let field = |f: &str| {
        tool("vipsheader", &["-f".as_ref(), f.as_ref(), p]).map(|o| {
            assert!(o.status.success(), "vipsheader: {}", String::from_utf8_lossy(&o.stderr));
            String::from_utf8_lossy(&o.stdout).trim().to_string()
        })
    };
    match field("width") {
        None => eprintln!("vipsheader not found: skipping the libvips read-back"),
        Some(width) => {
            assert_eq!(width, w.to_string());
            assert_eq!(field("height").unwrap(), h.to_string());
            assert_eq!(field("bands").unwrap(), "4");
            // libvips keeps resolution in px/mm.
            let xres: f64 = field("xres").unwrap().parse().unwrap();
            assert!((xres - 18.0).abs() < 1e-3, "{xres}");
            let pages: usize = field("n-pages").unwrap().parse().unwrap();
            assert!(pages >= 3, "{pages}");
            // The mean over every pixel and band, against the mosaic's own.
            let (_, _, want) = expected_rgba(&c);
            let mean = want.iter().map(|&v| v as f64).sum::<f64>() / want.len() as f64;
            let o = tool("vips", &["avg".as_ref(), p]).unwrap();
            assert!(o.status.success(), "vips avg: {}", String::from_utf8_lossy(&o.stderr));
            let avg: f64 = String::from_utf8_lossy(&o.stdout).trim().parse().unwrap();
            assert!((avg - mean).abs() < 1e-6, "vips {avg} vs {mean}");
        }
    }
    match tool("openslide-show-properties", &[p]) {
        None => eprintln!("openslide-show-properties not found: skipping the OpenSlide read-back"),
        Some(o) => {
            let text = String::from_utf8_lossy(&o.stdout);
            assert!(o.status.success(), "openslide: {}", String::from_utf8_lossy(&o.stderr));
            assert!(text.contains("openslide.vendor: 'generic-tiff'"), "{text}");
            let levels: usize = text
                .lines()
                .find_map(|l| l.strip_prefix("openslide.level-count: '"))
                .and_then(|v| v.trim_end_matches('\'').parse().ok())
                .unwrap_or(0);
            assert!(levels >= 3, "{text}");
            assert!(text.contains(&format!("openslide.level[0].width: '{w}'")), "{text}");
        }
    }
}
