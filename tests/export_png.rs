//! The streaming PNG export: band by band from a spilled canvas, the same pixels as the whole
//! mosaic (RGBA, alpha = coverage), pHYs from px/mm, written through a temporary.

use brushcam::geometry::Pose;
use brushcam::mosaic::canvas::Canvas;
use brushcam::mosaic::config::BlendMode;
use brushcam::output::{png::save_png, save_mosaic, OutputError};
use brushcam::session::spill::SpillFile;
use rand::{Rng, SeedableRng};

#[test]
fn streamed_png_equals_the_whole_mosaic() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
    let mut c = Canvas::new(16);
    c.set_store(Box::new(SpillFile::create(dir.path(), 16).unwrap()), 6)
        .unwrap();
    // Bounds that start off the tile grid, so bands are cut at tile rows inside the image.
    for (x, y, t) in [(3.3, -7.1, 0.05), (140.0, 60.0, 0.6), (-50.0, 90.0, -0.1)] {
        let f: Vec<u8> = (0..90 * 70 * 3).map(|_| rng.gen()).collect();
        c.paste(&f, 90, 70, Pose::new(x, y, t), BlendMode::Overwrite, 0);
    }
    assert!(c.spilled_count() > 10);
    let path = dir.path().join("m.png");
    std::fs::write(&path, b"an older mosaic").unwrap();
    let (w, h) = save_mosaic(&c, &path, Some(18.0)).unwrap();
    let (rgb, mask, _) = c.to_image().unwrap();
    assert_eq!((w, h), rgb.dimensions());

    let decoder = png::Decoder::new(std::fs::File::open(&path).unwrap());
    let mut reader = decoder.read_info().unwrap();
    let dims = reader.info().pixel_dims.unwrap();
    assert_eq!((dims.xppu, dims.yppu), (18000, 18000));
    assert!(matches!(dims.unit, png::Unit::Meter));
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgba);
    let mut want = Vec::new();
    for (p, m) in rgb.pixels().zip(mask.pixels()) {
        want.extend_from_slice(&[p[0], p[1], p[2], m[0]]);
    }
    assert!(buf[..info.buffer_size()] == want[..]);
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(!names.iter().any(|n| n.ends_with(".partial")), "{names:?}");
}

#[test]
fn an_empty_mosaic_writes_nothing_and_keeps_the_old_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.png");
    std::fs::write(&path, b"old").unwrap();
    assert!(matches!(
        save_png(&Canvas::new(16), &path, Some(18.0)),
        Err(OutputError::Empty)
    ));
    assert_eq!(std::fs::read(&path).unwrap(), b"old");
}
