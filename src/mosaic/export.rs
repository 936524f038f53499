//! Writing small whole images (gain maps, previews) as PNG carrying a physical resolution (pHYs,
//! from px/mm), through [`crate::fsio`] (temporary beside it, fsync, rename) so a crash, a full
//! disk or a signal never leaves half a file. The mosaic itself is streamed tile by tile by
//! `crate::output`, never assembled whole.

use std::path::Path;

use crate::fsio::AtomicFile;

/// Errors writing a mosaic.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error("the mosaic is empty: nothing has been pasted")]
    Empty,
    #[error("{path}: {message}")]
    Io { path: String, message: String },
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
