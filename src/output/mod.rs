//! Mosaic files, written tile by tile so that memory stays bounded at any scan size: the mosaic is
//! read from the canvas one band of rows at a time ([`crate::mosaic::Canvas::read_rgba`], which
//! pages spilled tiles in) and never assembled whole.
//!
//! - [`png`]: a streaming RGBA PNG (alpha = coverage, pHYs from px/mm);
//! - [`tiff`]: a tiled, pyramidal BigTIFF (alpha = coverage, resolution in px/cm).
//!
//! [`save_mosaic`] picks the format from the file's extension. Every file goes through
//! [`crate::fsio::AtomicFile`] (temporary beside it, fsync, rename); [`encode_mosaic`] writes into
//! one the caller commits together with other files (the poses beside the mosaic).

pub mod linearity;
pub mod png;
pub mod relief;
pub mod tiff;

use std::path::{Path, PathBuf};

use crate::fsio::AtomicFile;
use crate::mosaic::canvas::{Bounds, CanvasError};
use crate::mosaic::Canvas;

/// Largest band of rows held while writing, in bytes of RGBA: bands get fewer rows on very wide
/// mosaics rather than more memory.
pub const MAX_BAND_BYTES: usize = 64 << 20;

/// Errors writing a mosaic file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OutputError {
    #[error("the mosaic is empty: nothing has been pasted")]
    Empty,
    #[error("{path}: unknown mosaic format {extension:?} (use .png, .tif or .tiff)")]
    Format { path: PathBuf, extension: String },
    #[error(
        "{path}: a {width}x{height} mosaic is larger than {format} allows here ({cap} px a side)"
    )]
    TooLarge {
        path: PathBuf,
        format: &'static str,
        width: u64,
        height: u64,
        cap: u64,
    },
    #[error(transparent)]
    Fs(#[from] crate::fsio::FsError),
    #[error("{path}: {message}")]
    Encode { path: PathBuf, message: String },
    #[error("{path}: reading the mosaic: {source}")]
    Canvas {
        path: PathBuf,
        #[source]
        source: CanvasError,
    },
}

/// The file formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MosaicFormat {
    Png,
    Tiff,
}

impl MosaicFormat {
    /// The format named by `path`'s extension (case-insensitive).
    pub fn from_path(path: &Path) -> Result<Self, OutputError> {
        let ext = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        match ext.as_str() {
            "png" => Ok(MosaicFormat::Png),
            "tif" | "tiff" => Ok(MosaicFormat::Tiff),
            _ => Err(OutputError::Format {
                path: path.to_path_buf(),
                extension: ext,
            }),
        }
    }
}

/// Writes `path` through a temporary beside it: `encode` fills the temporary, which replaces the
/// file only once it is complete (fsynced and renamed); on an error nothing is replaced.
pub(crate) fn write_through_temporary<T>(
    path: &Path,
    encode: impl FnOnce(&mut AtomicFile) -> Result<T, OutputError>,
) -> Result<T, OutputError> {
    let mut file = AtomicFile::create(path)?;
    let value = encode(&mut file)?;
    file.commit()?;
    Ok(value)
}

/// Writes the covered area of `canvas` to `path` in the format its extension names, with its
/// physical resolution from `px_per_mm`. Returns the image size.
pub fn save_mosaic(
    canvas: &Canvas,
    path: &Path,
    px_per_mm: Option<f64>,
) -> Result<(u32, u32), OutputError> {
    // The format is checked before the temporary is created, so a wrong name leaves nothing.
    MosaicFormat::from_path(path)?;
    write_through_temporary(path, |file| encode_mosaic(canvas, file, px_per_mm))
}

/// Encodes the covered area of `canvas` into `out` (not committed: the caller commits it, alone
/// or with other files) in the format that `out`'s final path names. Returns the image size.
pub fn encode_mosaic(
    canvas: &Canvas,
    out: &mut AtomicFile,
    px_per_mm: Option<f64>,
) -> Result<(u32, u32), OutputError> {
    let path = out.path().to_path_buf();
    match MosaicFormat::from_path(&path)? {
        MosaicFormat::Png => png::encode_png(canvas, out, &path, px_per_mm),
        MosaicFormat::Tiff => tiff::encode_tiff(canvas, out, &path, px_per_mm),
    }
}

/// `px_per_mm` when it is a usable resolution.
fn resolution(px_per_mm: Option<f64>) -> Option<f64> {
    px_per_mm.filter(|v| v.is_finite() && *v > 0.0 && *v < 1e6)
}

/// The covered bounds, checked against a format's side cap.
fn checked_bounds(
    canvas: &Canvas,
    path: &Path,
    format: &'static str,
    cap: u64,
) -> Result<Bounds, OutputError> {
    let b = canvas.bounds().ok_or(OutputError::Empty)?;
    if b.width() > cap || b.height() > cap {
        return Err(OutputError::TooLarge {
            path: path.to_path_buf(),
            format,
            width: b.width(),
            height: b.height(),
            cap,
        });
    }
    Ok(b)
}

/// Rows per band for a mosaic `width` px wide: `preferred`, fewer when that would pass
/// [`MAX_BAND_BYTES`].
fn band_rows(width: usize, preferred: usize) -> usize {
    (MAX_BAND_BYTES / (4 * width.max(1))).clamp(1, preferred.max(1))
}
