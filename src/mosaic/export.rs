//! Writing the mosaic: a PNG carrying its physical resolution (pHYs, from px/mm) and its coverage
//! as alpha, written through [`crate::fsio`] (temporary beside it, fsync, rename) so a crash, a full
//! disk or a signal never leaves half a file.

use std::path::Path;

use super::canvas::Canvas;
use crate::fsio::AtomicFile;

/// Errors writing a mosaic.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error("the mosaic is empty: nothing has been pasted")]
    Empty,
    #[error("{path}: {message}")]
    Io { path: String, message: String },
}

/// Saves the covered area as an RGBA PNG (alpha 0 where uncovered) with its resolution in pixels
/// per metre from `px_per_mm` (DPI = px_per_mm * 25.4). Returns the image size.
pub fn save_png(
    canvas: &Canvas,
    path: &Path,
    px_per_mm: Option<f64>,
) -> Result<(u32, u32), ExportError> {
    let mut file = AtomicFile::create(path).map_err(|e| io_error(path, &e))?;
    let size = encode_png(canvas, &mut file, px_per_mm)?;
    file.commit().map_err(|e| io_error(path, &e))?;
    Ok(size)
}

/// Encodes the covered area as [`save_png`] does into `out` (an [`AtomicFile`] its caller
/// commits together with other files). Returns the image size.
pub fn encode_png(
    canvas: &Canvas,
    out: &mut AtomicFile,
    px_per_mm: Option<f64>,
) -> Result<(u32, u32), ExportError> {
    let path = out.path().to_path_buf();
    let (rgb, mask, _) = canvas.to_image().ok_or(ExportError::Empty)?;
    let (w, h) = rgb.dimensions();
    let mut rgba = Vec::with_capacity((w * h * 4) as usize);
    for (p, m) in rgb.pixels().zip(mask.pixels()) {
        rgba.extend_from_slice(&[p[0], p[1], p[2], m[0]]);
    }
    encode_png_data(out, w, h, png::ColorType::Rgba, &rgba, px_per_mm)
        .map_err(|e| io_error(&path, &e))?;
    Ok((w, h))
}

fn io_error(path: &Path, e: &dyn std::fmt::Display) -> ExportError {
    ExportError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// Writes 8-bit PNG data through [`crate::fsio`]: a temporary beside `path`, fsynced and
/// renamed; removed on any error.
pub fn write_png_atomic(
    path: &Path,
    width: u32,
    height: u32,
    color: png::ColorType,
    data: &[u8],
    px_per_mm: Option<f64>,
) -> Result<(), ExportError> {
    let mut file = AtomicFile::create(path).map_err(|e| io_error(path, &e))?;
    encode_png_data(&mut file, width, height, color, data, px_per_mm)
        .map_err(|e| io_error(path, &e))?;
    file.commit().map_err(|e| io_error(path, &e))
}

fn encode_png_data(
    out: &mut AtomicFile,
    width: u32,
    height: u32,
    color: png::ColorType,
    data: &[u8],
    px_per_mm: Option<f64>,
) -> Result<(), png::EncodingError> {
    let mut enc = png::Encoder::new(out, width, height);
    enc.set_color(color);
    enc.set_depth(png::BitDepth::Eight);
    if let Some(ppmm) = px_per_mm.filter(|v| v.is_finite() && *v > 0.0) {
        let ppm = (ppmm * 1000.0).round() as u32;
        enc.set_pixel_dims(Some(png::PixelDimensions {
            xppu: ppm,
            yppu: ppm,
            unit: png::Unit::Meter,
        }));
    }
    let mut writer = enc.write_header()?;
    writer.write_image_data(data)?;
    writer.finish()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Pose;
    use crate::mosaic::config::BlendMode;

    #[test]
    fn png_carries_dpi_and_coverage() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.png");
        let mut c = Canvas::new(16);
        assert!(matches!(
            save_png(&c, &path, Some(18.0)),
            Err(ExportError::Empty)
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
