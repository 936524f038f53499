//! 16-bit PNG files of the relief maps (albedo, heights, normals, per-direction images), each with
//! its scale in a pHYs chunk (pixels per metre from px/mm), written through [`AtomicFile`].

use std::path::Path;

use crate::fsio::AtomicFile;

use super::OutputError;

/// Writes `samples` (`channels` = 1 gray or 3 RGB per pixel, row-major) as a 16-bit PNG.
pub fn save_png16(
    path: &Path,
    width: u32,
    height: u32,
    channels: u8,
    samples: &[u16],
    px_per_mm: Option<f64>,
) -> Result<(), OutputError> {
    let encode = |message: String| OutputError::Encode {
        path: path.to_path_buf(),
        message,
    };
    if samples.len() != width as usize * height as usize * channels as usize
        || width == 0
        || height == 0
    {
        return Err(encode(format!(
            "{} samples for a {width}x{height} image of {channels} channels",
            samples.len()
        )));
    }
    let mut file = AtomicFile::create(path)?;
    {
        let mut enc = ::png::Encoder::new(&mut file, width, height);
        enc.set_color(if channels == 3 {
            ::png::ColorType::Rgb
        } else {
            ::png::ColorType::Grayscale
        });
        enc.set_depth(::png::BitDepth::Sixteen);
        if let Some(s) = px_per_mm.filter(|s| s.is_finite() && *s > 0.0) {
            let ppm = (s * 1000.0).round() as u32;
            enc.set_pixel_dims(Some(::png::PixelDimensions {
                xppu: ppm,
                yppu: ppm,
                unit: ::png::Unit::Meter,
            }));
        }
        let mut w = enc.write_header().map_err(|e| encode(e.to_string()))?;
        let bytes: Vec<u8> = samples.iter().flat_map(|v| v.to_be_bytes()).collect();
        w.write_image_data(&bytes)
            .map_err(|e| encode(e.to_string()))?;
        w.finish().map_err(|e| encode(e.to_string()))?;
    }
    file.commit()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_a_readable_16_bit_png_with_its_scale() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("h.png");
        save_png16(&path, 3, 2, 1, &[0, 1, 2, 300, 40000, 65535], Some(18.0)).unwrap();
        let dec = ::png::Decoder::new(std::fs::File::open(&path).unwrap());
        let mut r = dec.read_info().unwrap();
        let info = r.info().clone();
        assert_eq!(info.bit_depth, ::png::BitDepth::Sixteen);
        assert_eq!(info.pixel_dims.unwrap().xppu, 18000);
        let mut buf = vec![0; r.output_buffer_size()];
        r.next_frame(&mut buf).unwrap();
        assert_eq!(u16::from_be_bytes([buf[8], buf[9]]), 40000);
        assert!(save_png16(&path, 3, 2, 1, &[0; 5], None).is_err());
    }
}
