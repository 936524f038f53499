//! The streaming PNG writer: RGBA8 (alpha 0 where nothing was pasted) with pHYs in pixels per
//! metre from px/mm, written one band of rows at a time through the `png` crate's `StreamWriter`,
//! so that memory is one band (at most [`super::MAX_BAND_BYTES`]) whatever the mosaic's size.

use std::io::Write;
use std::path::Path;

use super::{band_rows, checked_bounds, resolution, OutputError};
use crate::fsio::AtomicFile;
use crate::mosaic::Canvas;

/// PNG's own limit on a side (2^31 - 1).
pub const MAX_PNG_SIDE: u64 = (1 << 31) - 1;

/// Writes the covered area of `canvas` to `path` as an RGBA PNG carrying `px_per_mm` (as pixels
/// per metre; DPI = px/mm x 25.4). Returns the image size.
pub fn save_png(
    canvas: &Canvas,
    path: &Path,
    px_per_mm: Option<f64>,
) -> Result<(u32, u32), OutputError> {
    let mut file = AtomicFile::create(path)?;
    let size = encode_png(canvas, &mut file, path, px_per_mm)?;
    file.commit()?;
    Ok(size)
}

/// Streams the PNG of [`save_png`] into `out` (named `path` in errors); any `Write` will do, an
/// [`AtomicFile`] for a file.
pub fn encode_png<W: Write>(
    canvas: &Canvas,
    out: &mut W,
    path: &Path,
    px_per_mm: Option<f64>,
) -> Result<(u32, u32), OutputError> {
    let b = checked_bounds(canvas, path, "PNG", MAX_PNG_SIDE)?;
    let (w, h) = (b.width() as usize, b.height() as usize);
    let encode = |e: ::png::EncodingError| OutputError::Encode {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    {
        let mut enc = ::png::Encoder::new(out, w as u32, h as u32);
        enc.set_color(::png::ColorType::Rgba);
        enc.set_depth(::png::BitDepth::Eight);
        if let Some(ppmm) = resolution(px_per_mm) {
            let ppm = (ppmm * 1000.0).round() as u32;
            enc.set_pixel_dims(Some(::png::PixelDimensions {
                xppu: ppm,
                yppu: ppm,
                unit: ::png::Unit::Meter,
            }));
        }
        let mut writer = enc.write_header().map_err(encode)?;
        let rows = band_rows(w, canvas.tile_size());
        let mut band = vec![0u8; rows * w * 4];
        let mut scratch = None;
        let mut stream = writer
            .stream_writer_with_size(band.len().min(1 << 20))
            .map_err(encode)?;
        let mut y = 0usize;
        while y < h {
            // Bands follow the canvas' tile rows, so that each tile is read once.
            let gy = b.min_y + y as i64;
            let to_edge =
                (canvas.tile_size() as i64 - gy.rem_euclid(canvas.tile_size() as i64)) as usize;
            let n = rows.min(h - y).min(to_edge);
            canvas
                .read_rgba((b.min_x, gy), w, n, &mut band, &mut scratch)
                .map_err(|source| OutputError::Canvas {
                    path: path.to_path_buf(),
                    source,
                })?;
            stream
                .write_all(&band[..n * w * 4])
                .map_err(|e| OutputError::Encode {
                    path: path.to_path_buf(),
                    message: e.to_string(),
                })?;
            y += n;
        }
        stream.finish().map_err(encode)?;
        writer.finish().map_err(encode)?;
    }
    Ok((w as u32, h as u32))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Pose;
    use crate::mosaic::config::BlendMode;
    use crate::output::OutputError;

    #[test]
    fn png_carries_dpi_and_coverage() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.png");
        let mut c = Canvas::new(16);
        assert!(matches!(
            save_png(&c, &path, Some(18.0)),
            Err(OutputError::Empty)
        ));
        let frame = vec![100u8; 20 * 10 * 3];
        c.paste(&frame, 20, 10, Pose::ORIGIN, BlendMode::Overwrite, 0);
        c.paste(
            &frame,
            20,
            10,
            Pose::new(30.0, 0.0, 0.0),
            BlendMode::Overwrite,
            0,
        );
        let (w, h) = save_png(&c, &path, Some(18.0)).unwrap();
        assert_eq!((w, h), (50, 10));
        let decoder = png::Decoder::new(std::fs::File::open(&path).unwrap());
        let reader = decoder.read_info().unwrap();
        let dims = reader.info().pixel_dims.unwrap();
        assert_eq!(dims.xppu, 18000);
        assert!(matches!(dims.unit, png::Unit::Meter));
        // 18 px/mm is 457.2 DPI.
        assert!((dims.xppu as f64 * 0.0254 - 457.2).abs() < 0.01);
        let img = image::open(&path).unwrap().to_rgba8();
        assert_eq!(img.get_pixel(0, 0)[3], 255);
        assert_eq!(
            img.get_pixel(25, 5)[3],
            0,
            "gap between frames is transparent"
        );
        let left: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().ends_with(".partial"))
            .collect();
        assert!(left.is_empty(), "{left:?}");
    }
}
