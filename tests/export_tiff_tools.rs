//! The BigTIFF export opened by the readers the issue names, through their own libraries:
//! libtiff (`tiffinfo`, what libvips and OpenSlide read TIFF with), OpenSlide
//! (`openslide-show-properties`, `openslide-write-png`: the generic-tiff pyramid QuPath opens
//! through it) and tifffile (`python3`). scripts/test.sh installs them (libtiff-tools,
//! openslide-tools, python3-tifffile); a missing tool fails the test, it is never skipped.

use std::path::Path;
use std::process::Command;

use brushcam::geometry::Pose;
use brushcam::mosaic::canvas::Canvas;
use brushcam::mosaic::config::BlendMode;
use brushcam::output::save_mosaic;
use brushcam::session::spill::SpillFile;
use rand::{Rng, SeedableRng};

/// Debian's python3-tifffile is installed for the system interpreter, whatever `python3` is first
/// on the PATH.
const PYTHON: &str = "/usr/bin/python3";

/// A spilled canvas of three rotated noise frames with gaps (transparent in the file), exported
/// at 18 px/mm.
fn export(dir: &Path, name: &str) -> (Canvas, std::path::PathBuf, u32, u32) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut c = Canvas::new(64);
    c.set_store(Box::new(SpillFile::create(dir, 64).unwrap()), 4)
        .unwrap();
    for (x, y, t) in [(0.0, 0.0, 0.1), (520.0, 130.0, -0.2), (150.0, 430.0, 0.0)] {
        let f: Vec<u8> = (0..300 * 220 * 3).map(|_| rng.gen()).collect();
        c.paste(&f, 300, 220, Pose::new(x, y, t), BlendMode::Overwrite, 0);
    }
    let path = dir.join(name);
    let (w, h) = save_mosaic(&c, &path, Some(18.0)).unwrap();
    assert!(
        w > 512 && h > 512,
        "{w}x{h}: the test needs three pyramid levels"
    );
    (c, path, w, h)
}

/// Runs `program`, failing the test (with how to install it) when it is missing or fails.
fn run(program: &str, args: &[&std::ffi::OsStr], package: &str) -> String {
    let out = Command::new(program)
        .args(args)
        .output()
        .unwrap_or_else(|e| {
            panic!("{program} ({package}, installed by scripts/test.sh) cannot run: {e}")
        });
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{program} failed: {text}");
    text
}

/// The value of OpenSlide property `key` in `openslide-show-properties` output.
fn property<'a>(text: &'a str, key: &str) -> &'a str {
    let prefix = format!("{key}: '");
    text.lines()
        .find_map(|l| l.strip_prefix(prefix.as_str()))
        .and_then(|v| v.strip_suffix('\''))
        .unwrap_or_else(|| panic!("no {key} in {text}"))
}

#[test]
fn libtiff_reads_every_level_and_tile() {
    let dir = tempfile::tempdir().unwrap();
    let (_, path, w, _) = export(dir.path(), "mosaic.tif");
    // -D reads and decodes every tile of every directory; errors go to the output.
    let text = run(
        "tiffinfo",
        &["-D".as_ref(), path.as_os_str()],
        "libtiff-tools",
    );
    assert!(!text.to_lowercase().contains("error"), "{text}");
    let dirs = text.matches("TIFF Directory at offset").count();
    assert!(dirs >= 3, "{dirs} directories: {text}");
    assert_eq!(
        text.matches("Tile Width: 256 Tile Length: 256").count(),
        dirs,
        "{text}"
    );
    assert_eq!(
        text.matches("reduced-resolution image").count(),
        dirs - 1,
        "{text}"
    );
    assert_eq!(text.matches("AdobeDeflate").count(), dirs, "{text}");
    assert!(text.contains(&format!("Image Width: {w} ")), "{text}");
    assert!(text.contains("Resolution: 180, 180 pixels/cm"), "{text}");
    assert!(text.contains("Extra Samples: 1<unassoc-alpha>"), "{text}");
}

#[test]
fn openslide_opens_the_pyramid_and_its_pixels_match() {
    let dir = tempfile::tempdir().unwrap();
    let (c, path, w, h) = export(dir.path(), "mosaic.tiff");
    let p = path.as_os_str();
    let text = run("openslide-show-properties", &[p], "openslide-tools");
    assert_eq!(property(&text, "openslide.vendor"), "generic-tiff");
    let levels: usize = property(&text, "openslide.level-count").parse().unwrap();
    assert!(levels >= 3, "{text}");
    assert_eq!(property(&text, "openslide.level[0].width"), w.to_string());
    assert_eq!(property(&text, "openslide.level[0].height"), h.to_string());
    assert_eq!(
        property(&text, "openslide.level[1].width"),
        w.div_ceil(2).to_string()
    );
    // 18 px/mm as OpenSlide reports it (3.4 gives the TIFF tags; 4.0 derives openslide.mpp-x,
    // 55.56 µm a pixel, from them).
    assert_eq!(property(&text, "tiff.ResolutionUnit"), "centimeter");
    let xres: f64 = property(&text, "tiff.XResolution").parse().unwrap();
    assert!((xres - 180.0).abs() < 1e-3, "{xres}");

    // A region of level 0 across tile borders and a gap, read by OpenSlide, against the canvas.
    let (x, y, rw, rh) = (200u32, 150u32, 300u32, 260u32);
    let png = dir.path().join("region.png");
    let args = [x, y, 0, rw, rh].map(|v| v.to_string());
    let mut argv: Vec<&std::ffi::OsStr> = vec![p];
    argv.extend(args.iter().map(|a| std::ffi::OsStr::new(a.as_str())));
    argv.push(png.as_os_str());
    run("openslide-write-png", &argv, "openslide-tools");
    let img = image::open(&png).unwrap().to_rgba8();
    assert_eq!(img.dimensions(), (rw, rh));
    let b = c.bounds().unwrap();
    let (mut covered, mut gaps) = (0, 0);
    for (px, py, got) in img.enumerate_pixels() {
        let want = c.pixel(b.min_x + (x + px) as i64, b.min_y + (y + py) as i64);
        match want {
            Some(rgb) => {
                covered += 1;
                assert_eq!(
                    got.0,
                    [rgb[0], rgb[1], rgb[2], 255],
                    "at {},{}",
                    x + px,
                    y + py
                );
            }
            None => {
                gaps += 1;
                assert_eq!(
                    got.0[3],
                    0,
                    "uncovered {},{} is transparent",
                    x + px,
                    y + py
                );
            }
        }
    }
    assert!(
        covered > 1000 && gaps > 1000,
        "{covered} covered, {gaps} gaps"
    );
}

#[test]
fn tifffile_sees_one_series_with_every_level() {
    let dir = tempfile::tempdir().unwrap();
    let (c, path, w, h) = export(dir.path(), "mosaic.tif");
    let (rgb, mask, _) = c.to_image().unwrap();
    let mut want = Vec::new();
    for (p, m) in rgb.pixels().zip(mask.pixels()) {
        want.extend_from_slice(&[p[0], p[1], p[2], m[0]]);
    }
    let raw = dir.path().join("expected.rgba");
    std::fs::write(&raw, &want).unwrap();
    let script = r#"
import sys, tifffile, numpy
path, raw, w, h = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
want = numpy.fromfile(raw, dtype=numpy.uint8).reshape(h, w, 4)
with tifffile.TiffFile(path) as t:
    assert t.is_bigtiff, "not BigTIFF"
    assert len(t.series) == 1, "%d series" % len(t.series)
    s = t.series[0]
    p = t.pages[0]
    assert p.is_tiled and p.tilewidth == 256 and p.tilelength == 256, "not tiled"
    assert p.shape == (h, w, 4), p.shape
    assert int(p.compression) == 8, p.compression
    assert int(p.tags["ResolutionUnit"].value) == 3
    xr = p.tags["XResolution"].value
    assert abs(xr[0] / xr[1] - 180.0) < 1e-3, xr
    assert (s.levels[0].asarray() == want).all(), "level 0 pixels differ"
    shapes = [l.shape for l in s.levels]
    assert len(shapes) == len(t.pages) >= 3, (shapes, len(t.pages))
    for a, b in zip(shapes, shapes[1:]):
        assert b[0] == (a[0] + 1) // 2 and b[1] == (a[1] + 1) // 2, shapes
    for l in s.levels[1:]:
        assert l.keyframe.is_reduced, "level not marked reduced"
        l.asarray()
    print("levels", shapes)
"#;
    let args: Vec<std::ffi::OsString> = vec![
        "-c".into(),
        script.into(),
        path.into(),
        raw.into(),
        w.to_string().into(),
        h.to_string().into(),
    ];
    let argv: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
    let text = run(PYTHON, &argv, "python3-tifffile");
    assert!(text.starts_with("levels"), "{text}");
}
