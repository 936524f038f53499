//! The tiled, pyramidal BigTIFF writer: RGBA8 tiles of 256 x 256 (alpha = coverage, as
//! unassociated alpha), deflate-compressed, with XResolution / YResolution in pixels per
//! centimetre (ResolutionUnit 3) from px/mm; full resolution in the first IFD and each halving in
//! the next (NewSubfileType 1), down to one tile: the layout libvips writes with
//! `tiffsave --tile --pyramid --bigtiff`, and which OpenSlide, QuPath and tifffile read.
//!
//! The `tiff` crate's encoder writes strips only, not tiles, so the IFDs are written here by hand.
//! Rows stream in one band at a time; every pyramid level keeps one band of 256 rows, filled by
//! 2 x 2 averaging of the level above as its rows arrive, and writes that band's tiles as soon
//! as it is full. Tile data goes to the file as it is made; the tile tables and IFDs follow at
//! the end, and the header is patched to point at them. Memory is the level bands (under twice
//! the full-resolution band) and the tile tables (16 bytes a tile).

use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use super::{band_rows, checked_bounds, resolution, OutputError};
use crate::fsio::FsError;
use crate::mosaic::Canvas;

/// Side of a TIFF tile.
pub const TIFF_TILE: usize = 256;

/// Largest side written (262144 px, 14.5 m at 18 px/mm): keeps the tile tables (16 bytes a tile)
/// under 22 MB.
pub const MAX_TIFF_SIDE: u64 = 1 << 18;

const SHORT: u16 = 3;
const LONG: u16 = 4;
const RATIONAL: u16 = 5;
const ASCII: u16 = 2;
const LONG8: u16 = 16;

/// Writes the covered area of `canvas` to `path` as a tiled pyramidal BigTIFF (see the module
/// doc). Returns the full-resolution image size.
pub fn save_tiff(
    canvas: &Canvas,
    path: &Path,
    px_per_mm: Option<f64>,
) -> Result<(u32, u32), OutputError> {
    super::write_through_temporary(path, |file| encode_tiff(canvas, file, path, px_per_mm))
}

/// Writes the BigTIFF of [`save_tiff`] into `out` (named `path` in errors), from its start.
pub fn encode_tiff<W: Write + Seek>(
    canvas: &Canvas,
    out: &mut W,
    path: &Path,
    px_per_mm: Option<f64>,
) -> Result<(u32, u32), OutputError> {
    let b = checked_bounds(canvas, path, "this BigTIFF writer", MAX_TIFF_SIDE)?;
    let (w, h) = (b.width() as usize, b.height() as usize);
    let mut writer = TiffWriter::new(out, path, w, h)?;
    let rows = band_rows(w, canvas.tile_size());
    let mut band = vec![0u8; rows * w * 4];
    let mut scratch = None;
    let mut y = 0usize;
    let ts = canvas.tile_size() as i64;
    while y < h {
        // Bands follow the canvas' tile rows, so that each tile is read once.
        let gy = b.min_y + y as i64;
        let n = rows.min(h - y).min((ts - gy.rem_euclid(ts)) as usize);
        canvas
            .read_rgba((b.min_x, gy), w, n, &mut band, &mut scratch)
            .map_err(|source| OutputError::Canvas {
                path: path.to_path_buf(),
                source,
            })?;
        for row in band[..n * w * 4].chunks_exact(w * 4) {
            writer.push_row(0, row)?;
        }
        y += n;
    }
    writer.finish(resolution(px_per_mm))?;
    Ok((w as u32, h as u32))
}

/// One pyramid level being written.
struct Level {
    width: usize,
    height: usize,
    across: usize,
    /// `TIFF_TILE` rows of RGBA, the band of tiles being filled.
    band: Vec<u8>,
    band_rows: usize,
    rows_done: usize,
    offsets: Vec<u64>,
    counts: Vec<u64>,
    /// A row waiting for its partner, to make one row of the next level.
    pending: Vec<u8>,
    has_pending: bool,
    /// The next level's row being made.
    down: Vec<u8>,
}

/// A BigTIFF being written tile by tile into `W` (from its start; the caller commits the file).
pub struct TiffWriter<'a, W: Write + Seek> {
    path: PathBuf,
    file: &'a mut W,
    pos: u64,
    levels: Vec<Level>,
    tile: Vec<u8>,
    /// Where the (shared) all-transparent tile was written.
    empty: Option<(u64, u64)>,
}

fn level_sizes(width: usize, height: usize) -> Vec<(usize, usize)> {
    let mut v = vec![(width, height)];
    while let Some(&(w, h)) = v.last() {
        if w <= TIFF_TILE && h <= TIFF_TILE {
            break;
        }
        v.push((w.div_ceil(2), h.div_ceil(2)));
    }
    v
}

impl<'a, W: Write + Seek> TiffWriter<'a, W> {
    /// Starts a `width` x `height` image in `file` (named `path` in errors; sides checked by the
    /// caller).
    pub fn new(
        file: &'a mut W,
        path: &Path,
        width: usize,
        height: usize,
    ) -> Result<Self, OutputError> {
        if width == 0 || height == 0 {
            return Err(OutputError::Encode {
                path: path.to_path_buf(),
                message: format!("a {width}x{height} image"),
            });
        }
        // BigTIFF header: byte order, version 43, offset size 8, 0, first IFD (patched at the end).
        let mut header = [0u8; 16];
        header[0..2].copy_from_slice(b"II");
        header[2..4].copy_from_slice(&43u16.to_le_bytes());
        header[4..6].copy_from_slice(&8u16.to_le_bytes());
        file.write_all(&header).map_err(|e| FsError::new(path, e))?;
        let levels = level_sizes(width, height)
            .iter()
            .enumerate()
            .map(|(k, &(w, h))| {
                let (across, down) = (w.div_ceil(TIFF_TILE), h.div_ceil(TIFF_TILE));
                let next_w = level_sizes(width, height)
                    .get(k + 1)
                    .map_or(0, |&(nw, _)| nw);
                Level {
                    width: w,
                    height: h,
                    across,
                    band: vec![0; TIFF_TILE * w * 4],
                    band_rows: 0,
                    rows_done: 0,
                    offsets: vec![0; across * down],
                    counts: vec![0; across * down],
                    pending: vec![0; if next_w > 0 { w * 4 } else { 0 }],
                    has_pending: false,
                    down: vec![0; next_w * 4],
                }
            })
            .collect();
        Ok(TiffWriter {
            path: path.to_path_buf(),
            file,
            pos: 16,
            levels,
            tile: vec![0; TIFF_TILE * TIFF_TILE * 4],
            empty: None,
        })
    }

    fn write(&mut self, bytes: &[u8]) -> Result<u64, OutputError> {
        let at = self.pos;
        self.file
            .write_all(bytes)
            .map_err(|e| FsError::new(&self.path, e))?;
        self.pos += bytes.len() as u64;
        Ok(at)
    }

    fn align(&mut self) -> Result<(), OutputError> {
        let pad = (8 - self.pos % 8) % 8;
        self.write(&[0u8; 8][..pad as usize]).map(|_| ())
    }

    /// Adds the next row (RGBA, the level's width) of level `k`.
    pub fn push_row(&mut self, k: usize, row: &[u8]) -> Result<(), OutputError> {
        let lv = &mut self.levels[k];
        if lv.rows_done >= lv.height || row.len() != lv.width * 4 {
            return Err(OutputError::Encode {
                path: self.path.clone(),
                message: format!(
                    "pyramid level {k}: row {} of {} bytes for a {}x{} level",
                    lv.rows_done,
                    row.len(),
                    lv.width,
                    lv.height
                ),
            });
        }
        let stride = lv.width * 4;
        lv.band[lv.band_rows * stride..(lv.band_rows + 1) * stride].copy_from_slice(row);
        lv.band_rows += 1;
        lv.rows_done += 1;
        let last = lv.rows_done == lv.height;
        if lv.band_rows == TIFF_TILE || last {
            self.flush_band(k)?;
        }
        if k + 1 < self.levels.len() {
            let lv = &mut self.levels[k];
            let ready = if lv.has_pending {
                downsample(&lv.pending, Some(row), &mut lv.down);
                lv.has_pending = false;
                true
            } else if last {
                downsample(row, None, &mut lv.down);
                true
            } else {
                lv.pending.copy_from_slice(row);
                lv.has_pending = true;
                false
            };
            if ready {
                let down = std::mem::take(&mut self.levels[k].down);
                let r = self.push_row(k + 1, &down);
                self.levels[k].down = down;
                r?;
            }
        }
        Ok(())
    }

    /// Writes the tiles of level `k`'s band and starts the next band.
    fn flush_band(&mut self, k: usize) -> Result<(), OutputError> {
        let (width, across, rows) = {
            let lv = &self.levels[k];
            (lv.width, lv.across, lv.band_rows)
        };
        let tile_row = (self.levels[k].rows_done - 1) / TIFF_TILE;
        let stride = width * 4;
        let mut tile = std::mem::take(&mut self.tile);
        for tc in 0..across {
            tile.fill(0);
            let x0 = tc * TIFF_TILE;
            let n = (width - x0).min(TIFF_TILE) * 4;
            let band = &self.levels[k].band;
            for r in 0..rows {
                let src = r * stride + x0 * 4;
                tile[r * TIFF_TILE * 4..r * TIFF_TILE * 4 + n].copy_from_slice(&band[src..src + n]);
            }
            let (off, count) = if tile.iter().all(|&v| v == 0) && self.empty.is_some() {
                self.empty.unwrap_or_default()
            } else {
                let packed = deflate(&tile).map_err(|e| FsError::new(&self.path, e))?;
                let off = self.write(&packed)?;
                let rec = (off, packed.len() as u64);
                if self.empty.is_none() && tile.iter().all(|&v| v == 0) {
                    self.empty = Some(rec);
                }
                rec
            };
            let i = tile_row * across + tc;
            self.levels[k].offsets[i] = off;
            self.levels[k].counts[i] = count;
        }
        self.tile = tile;
        let lv = &mut self.levels[k];
        lv.band_rows = 0;
        lv.band.fill(0);
        Ok(())
    }

    /// Writes the tile tables and IFDs and patches the header (the caller commits the file).
    pub fn finish(mut self, px_per_mm: Option<f64>) -> Result<(), OutputError> {
        if let Some((k, lv)) = self
            .levels
            .iter()
            .enumerate()
            .find(|(_, lv)| lv.rows_done != lv.height)
        {
            return Err(OutputError::Encode {
                path: self.path.clone(),
                message: format!(
                    "pyramid level {k} got {} of {} rows",
                    lv.rows_done, lv.height
                ),
            });
        }
        // Out-of-line values first: per level, its tile tables; once, the software name.
        self.align()?;
        let software = self.write(b"brushcam\0")?;
        let mut tables = Vec::with_capacity(self.levels.len());
        for k in 0..self.levels.len() {
            self.align()?;
            let bytes: Vec<u8> = self.levels[k]
                .offsets
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect();
            let offs = self.write(&bytes)?;
            let bytes: Vec<u8> = self.levels[k]
                .counts
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect();
            let counts = self.write(&bytes)?;
            tables.push((offs, counts));
        }
        self.align()?;
        let mut first = 0u64;
        for (k, &(offs, counts)) in tables.iter().enumerate() {
            let lv = &self.levels[k];
            let n = lv.offsets.len() as u64;
            // A table of one entry sits in the entry itself.
            let (offs, counts) = if n == 1 {
                (lv.offsets[0], lv.counts[0])
            } else {
                (offs, counts)
            };
            let ppcm = px_per_mm.map(|v| v * 10.0 / (1u64 << k) as f64);
            let mut e: Vec<(u16, u16, u64, [u8; 8])> = vec![
                (254, LONG, 1, inline_u32(&[(k > 0) as u32])),
                (256, LONG, 1, inline_u32(&[lv.width as u32])),
                (257, LONG, 1, inline_u32(&[lv.height as u32])),
                (258, SHORT, 4, inline_u16(&[8, 8, 8, 8])),
                (259, SHORT, 1, inline_u16(&[8])),
                (262, SHORT, 1, inline_u16(&[2])),
                (277, SHORT, 1, inline_u16(&[4])),
            ];
            if let Some(v) = ppcm {
                let r = rational(v);
                e.push((282, RATIONAL, 1, inline_u32(&r)));
                e.push((283, RATIONAL, 1, inline_u32(&r)));
            }
            e.push((284, SHORT, 1, inline_u16(&[1])));
            if ppcm.is_some() {
                e.push((296, SHORT, 1, inline_u16(&[3])));
            }
            e.push((305, ASCII, 9, software.to_le_bytes()));
            e.push((322, SHORT, 1, inline_u16(&[TIFF_TILE as u16])));
            e.push((323, SHORT, 1, inline_u16(&[TIFF_TILE as u16])));
            e.push((324, LONG8, n, offs.to_le_bytes()));
            e.push((325, LONG8, n, counts.to_le_bytes()));
            e.push((338, SHORT, 1, inline_u16(&[2])));
            e.push((339, SHORT, 4, inline_u16(&[1, 1, 1, 1])));
            let size = 8 + 20 * e.len() as u64 + 8;
            let next = if k + 1 < self.levels.len() {
                self.pos + size
            } else {
                0
            };
            let mut ifd = Vec::with_capacity(size as usize);
            ifd.extend_from_slice(&(e.len() as u64).to_le_bytes());
            for (tag, ty, count, value) in &e {
                ifd.extend_from_slice(&tag.to_le_bytes());
                ifd.extend_from_slice(&ty.to_le_bytes());
                ifd.extend_from_slice(&count.to_le_bytes());
                ifd.extend_from_slice(value);
            }
            ifd.extend_from_slice(&next.to_le_bytes());
            let at = self.write(&ifd)?;
            if k == 0 {
                first = at;
            }
        }
        let io = |e| OutputError::Fs(FsError::new(&self.path, e));
        self.file.seek(SeekFrom::Start(8)).map_err(io)?;
        self.file.write_all(&first.to_le_bytes()).map_err(io)?;
        // Back to the end, so that a writer after this one appends.
        self.file.seek(SeekFrom::Start(self.pos)).map_err(io)?;
        Ok(())
    }
}

fn inline_u16(v: &[u16]) -> [u8; 8] {
    let mut b = [0u8; 8];
    for (i, x) in v.iter().enumerate() {
        b[2 * i..2 * i + 2].copy_from_slice(&x.to_le_bytes());
    }
    b
}

fn inline_u32(v: &[u32]) -> [u8; 8] {
    let mut b = [0u8; 8];
    for (i, x) in v.iter().enumerate() {
        b[4 * i..4 * i + 4].copy_from_slice(&x.to_le_bytes());
    }
    b
}

/// `v` as a TIFF rational: numerator and denominator.
fn rational(v: f64) -> [u32; 2] {
    let den = if v * 10_000.0 < u32::MAX as f64 {
        10_000
    } else {
        1
    };
    [(v * den as f64).round().min(u32::MAX as f64) as u32, den]
}

/// A zlib stream of `data` (TIFF compression 8), at a fast level: export time matters more than
/// the last few percent of size.
fn deflate(data: &[u8]) -> std::io::Result<Vec<u8>> {
    let mut enc = flate2::write::ZlibEncoder::new(
        Vec::with_capacity(data.len() / 4),
        flate2::Compression::fast(),
    );
    enc.write_all(data)?;
    enc.finish()
}

/// One row of the next level from rows `a` and `b` (absent below an odd last row): each output
/// pixel averages a 2 x 2 block, colours weighted by alpha so that uncovered pixels do not darken
/// the edges; pixels past an odd width or height count as uncovered.
fn downsample(a: &[u8], b: Option<&[u8]>, out: &mut [u8]) {
    let w = a.len() / 4;
    for (x, o) in out.chunks_exact_mut(4).enumerate() {
        let mut sum = [0u32; 3];
        let mut alpha = 0u32;
        for row in [Some(a), b].into_iter().flatten() {
            for sx in [2 * x, 2 * x + 1] {
                if sx < w {
                    let p = &row[4 * sx..4 * sx + 4];
                    let a = p[3] as u32;
                    for c in 0..3 {
                        sum[c] += p[c] as u32 * a;
                    }
                    alpha += a;
                }
            }
        }
        match alpha {
            0 => o.fill(0),
            _ => {
                for c in 0..3 {
                    o[c] = ((sum[c] + alpha / 2) / alpha) as u8;
                }
                o[3] = ((alpha + 2) / 4) as u8;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pyramid_halves_down_to_one_tile() {
        assert_eq!(level_sizes(100, 50), vec![(100, 50)]);
        assert_eq!(
            level_sizes(1000, 300),
            vec![(1000, 300), (500, 150), (250, 75)]
        );
    }

    #[test]
    fn downsampling_weights_colour_by_coverage() {
        // One covered red pixel and three uncovered: the colour stays red, alpha is a quarter.
        let a = [255, 0, 0, 255, 0, 0, 0, 0];
        let b = [0u8; 8];
        let mut out = [0u8; 4];
        downsample(&a, Some(&b), &mut out);
        assert_eq!(out, [255, 0, 0, 64]);
        // Odd width: the missing column counts as uncovered.
        let a = [10, 20, 30, 255];
        downsample(&a, None, &mut out);
        assert_eq!(out, [10, 20, 30, 64]);
    }

    #[test]
    fn rationals_keep_four_decimals() {
        assert_eq!(rational(180.0), [1_800_000, 10_000]);
        assert_eq!(rational(0.5), [5_000, 10_000]);
    }
}
