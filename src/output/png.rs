//! The streaming PNG writer: RGBA8 (alpha 0 where nothing was pasted) with pHYs in pixels per
//! metre from px/mm, written one band of rows at a time, so that memory is a few bands (at most
//! [`super::MAX_BAND_BYTES`] each) whatever the mosaic's size. The `png` crate writes the header
//! and the chunks; the image data is compressed here, each band in parts on both cores (one
//! deflate stream with byte-aligned flush points between the parts, at the fastest level): the
//! crate's own stream writer compresses on one thread.

use std::io::Write;
use std::path::Path;

use super::{band_rows, checked_bounds, resolution, OutputError};

use crate::mosaic::Canvas;

/// Parts a band is compressed in at once: the machine's two cores.
const PARTS: usize = 2;

/// PNG's own limit on a side (2^31 - 1).
pub const MAX_PNG_SIDE: u64 = (1 << 31) - 1;

/// Writes the covered area of `canvas` to `path` as an RGBA PNG carrying `px_per_mm` (as pixels
/// per metre; DPI = px/mm x 25.4). Returns the image size.
pub fn save_png(
    canvas: &Canvas,
    path: &Path,
    px_per_mm: Option<f64>,
) -> Result<(u32, u32), OutputError> {
    super::write_through_temporary(path, |file| encode_png(canvas, file, path, px_per_mm))
}

/// Streams the PNG of [`save_png`] into `out` (named `path` in errors); any `Write` will do, an
/// [`crate::fsio::AtomicFile`] for a file.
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
        let idat = |writer: &mut ::png::Writer<&mut W>, data: &[u8]| {
            writer.write_chunk(::png::chunk::IDAT, data).map_err(encode)
        };
        // The zlib stream of the IDAT chunks: header (deflate, 32 KiB window, fastest level),
        // the bands' deflate segments, the Adler-32 of the filtered rows.
        idat(&mut writer, &[0x78, 0x01])?;
        let mut adler = 1u32;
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
            let last = y + n == h;
            for (filtered, compressed) in
                compress_band(&band[..n * w * 4], w, last).map_err(|e| OutputError::Encode {
                    path: path.to_path_buf(),
                    message: e.to_string(),
                })?
            {
                adler = adler32(adler, &filtered);
                idat(&mut writer, &compressed)?;
            }
            y += n;
        }
        idat(&mut writer, &adler.to_be_bytes())?;
        writer.finish().map_err(encode)?;
    }
    Ok((w as u32, h as u32))
}

/// One part of a band: its filtered rows and their deflate segment.
type CompressedPart = (Vec<u8>, Vec<u8>);

/// Filters the RGBA rows of `band` (`width` pixels each) with PNG's Sub filter and deflates them
/// in [`PARTS`] parts on as many threads, each a raw deflate segment that ends byte-aligned (a
/// sync flush), or with the final block when `last` and it is the band's last part: their
/// concatenation is one deflate stream (each part starts without the others' dictionary, which
/// costs a little size). Returns each part's filtered bytes (for the checksum) and its deflate
/// bytes, in order.
fn compress_band(
    band: &[u8],
    width: usize,
    last: bool,
) -> Result<Vec<CompressedPart>, flate2::CompressError> {
    let stride = 4 * width;
    let rows = band.len() / stride.max(1);
    let per = rows.div_ceil(PARTS).max(1);
    let parts: Vec<&[u8]> = band.chunks(per * stride).collect();
    let count = parts.len();
    let job = |(k, part): (usize, &[u8])| {
        let filtered = sub_filter(part, stride);
        let deflated = deflate(&filtered, last && k + 1 == count)?;
        Ok((filtered, deflated))
    };
    std::thread::scope(|s| {
        let handles: Vec<_> = parts
            .iter()
            .copied()
            .enumerate()
            .skip(1)
            .map(|p| s.spawn(move || job(p)))
            .collect();
        let mut out = Vec::with_capacity(count);
        if let Some(&first) = parts.first() {
            out.push(job((0, first))?);
        }
        for h in handles {
            match h.join() {
                Ok(r) => out.push(r?),
                Err(p) => std::panic::resume_unwind(p),
            }
        }
        Ok(out)
    })
}

/// PNG rows with filter type 1 (Sub, 4 bytes a pixel): each byte minus the one a pixel left.
fn sub_filter(rows: &[u8], stride: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(rows.len() + rows.len() / stride.max(1));
    for row in rows.chunks_exact(stride) {
        out.push(1);
        out.extend_from_slice(&row[..4.min(stride)]);
        out.extend(
            row.iter()
                .zip(&row[4.min(stride)..])
                .map(|(a, b)| b.wrapping_sub(*a)),
        );
    }
    out
}

/// Raw deflate of `data` at the fastest level, ending with a sync flush (byte-aligned, more may
/// follow) or, when `finish`, with the final block.
fn deflate(data: &[u8], finish: bool) -> Result<Vec<u8>, flate2::CompressError> {
    use flate2::{Compress, Compression, FlushCompress, Status};
    let mut c = Compress::new(Compression::fast(), false);
    let mut out = Vec::with_capacity(data.len() / 4 + 1024);
    let flush = if finish {
        FlushCompress::Finish
    } else {
        FlushCompress::Sync
    };
    loop {
        if out.capacity() - out.len() < 1024 {
            out.reserve(out.capacity().max(64 << 10));
        }
        let consumed = c.total_in() as usize;
        let status = c.compress_vec(&data[consumed..], &mut out, flush)?;
        let all_in = c.total_in() as usize == data.len();
        // Done when every byte went in and the flush had room to complete.
        let done = match status {
            Status::StreamEnd => true,
            _ => !finish && all_in && out.capacity() - out.len() >= 1024,
        };
        if done {
            return Ok(out);
        }
    }
}

/// Adler-32 of `data` continuing from `adler` (1 for a fresh stream), zlib's checksum.
fn adler32(adler: u32, data: &[u8]) -> u32 {
    const MOD: u32 = 65521;
    // The largest run of bytes whose sums cannot overflow 32 bits before the modulo.
    const RUN: usize = 5552;
    let (mut a, mut b) = (adler & 0xffff, adler >> 16);
    for chunk in data.chunks(RUN) {
        for &v in chunk {
            a += v as u32;
            b += a;
        }
        a %= MOD;
        b %= MOD;
    }
    (b << 16) | a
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

    #[test]
    fn adler32_is_zlibs() {
        // The example of the Adler-32 definition.
        assert_eq!(adler32(1, b"Wikipedia"), 0x11E6_0398);
        // Continuing a checksum equals checksumming the whole.
        let data: Vec<u8> = (0..20_000u32).map(|i| (i * 7 % 251) as u8).collect();
        assert_eq!(
            adler32(adler32(1, &data[..7777]), &data[7777..]),
            adler32(1, &data)
        );
    }

    #[test]
    fn parallel_bands_decode_to_the_canvas_with_a_valid_zlib_stream() {
        use std::io::Read;
        // Tiles of 16 px: a 70 px tall mosaic is written in 6 bands of 2 parts.
        let mut c = Canvas::new(16);
        let frame: Vec<u8> = (0..40 * 30 * 3).map(|i| (i * 31 % 256) as u8).collect();
        c.paste(&frame, 40, 30, Pose::ORIGIN, BlendMode::Overwrite, 0);
        c.paste(
            &frame,
            40,
            30,
            Pose::new(25.0, 40.0, 0.3),
            BlendMode::Overwrite,
            0,
        );
        let mut bytes = Vec::new();
        let (w, h) = encode_png(&c, &mut bytes, Path::new("m.png"), None).unwrap();
        let b = c.bounds().unwrap();
        let mut want = vec![0u8; w as usize * h as usize * 4];
        c.read_rgba(
            (b.min_x, b.min_y),
            w as usize,
            h as usize,
            &mut want,
            &mut None,
        )
        .unwrap();
        let img = image::load_from_memory(&bytes).unwrap().to_rgba8();
        assert_eq!((img.width(), img.height()), (w, h));
        assert_eq!(img.into_raw(), want);
        // The IDAT data inflates with its checksum checked (the PNG decoders skip it).
        let mut zlib = Vec::new();
        let mut pos = 8;
        while pos < bytes.len() {
            let len = u32::from_be_bytes(bytes[pos..pos + 4].try_into().unwrap()) as usize;
            if &bytes[pos + 4..pos + 8] == b"IDAT" {
                zlib.extend_from_slice(&bytes[pos + 8..pos + 8 + len]);
            }
            pos += 12 + len;
        }
        let mut raw = Vec::new();
        flate2::read::ZlibDecoder::new(&zlib[..])
            .read_to_end(&mut raw)
            .unwrap();
        assert_eq!(raw.len(), h as usize * (1 + 4 * w as usize));
        let mut bad = zlib.clone();
        let n = bad.len();
        bad[n - 1] ^= 1;
        assert!(
            flate2::read::ZlibDecoder::new(&bad[..])
                .read_to_end(&mut Vec::new())
                .is_err(),
            "a wrong Adler-32 is noticed"
        );
    }
}
