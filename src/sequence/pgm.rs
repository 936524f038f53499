//! Binary PGM (P5) reading and writing, 8-bit only: the frame files of bayer and gray8 sequences.
//!
//! Written by hand because the format is ten lines of header logic and the `image` crate's PNM
//! decoder would accept 16-bit and ASCII variants that a frame must not be.

use std::path::Path;

use super::SequenceError;

/// A decoded 8-bit gray image.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Pgm {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u8>,
}

/// Encodes `data` (`width * height` bytes) as P5 with maxval 255.
pub fn encode(width: u32, height: u32, data: &[u8]) -> Vec<u8> {
    let mut out = format!("P5\n{width} {height}\n255\n").into_bytes();
    out.extend_from_slice(data);
    out
}

/// Decodes a P5 image with maxval 255; `path` names the file in errors. Header comments (`#` to the
/// end of the line) are allowed between fields; bytes after the raster are ignored (P5 allows
/// several images in one file).
pub fn decode(bytes: &[u8], path: &Path) -> Result<Pgm, SequenceError> {
    let mut data = Vec::new();
    let (width, height) = decode_into(bytes, path, &mut data)?;
    Ok(Pgm {
        width,
        height,
        data,
    })
}

/// [`decode`] into a caller's buffer (cleared, then filled with the raster): a reader that
/// reuses its buffers allocates nothing per frame. Returns (width, height).
pub fn decode_into(
    bytes: &[u8],
    path: &Path,
    data: &mut Vec<u8>,
) -> Result<(u32, u32), SequenceError> {
    let corrupt = |message: String| SequenceError::CorruptPgm {
        path: path.to_path_buf(),
        message,
    };
    if bytes.len() < 2 || &bytes[..2] != b"P5" {
        let got: String = bytes.iter().take(2).map(|&b| char::from(b)).collect();
        return Err(corrupt(format!(
            "bad magic {got:?}, expected \"P5\" (binary PGM)"
        )));
    }
    let mut pos = 2;
    let mut fields = [0u64; 3];
    let names = ["width", "height", "maxval"];
    for (k, field) in fields.iter_mut().enumerate() {
        // Whitespace and comments before each field.
        loop {
            match bytes.get(pos) {
                Some(b) if b.is_ascii_whitespace() => pos += 1,
                Some(b'#') => {
                    while let Some(&b) = bytes.get(pos) {
                        pos += 1;
                        if b == b'\n' || b == b'\r' {
                            break;
                        }
                    }
                }
                _ => break,
            }
        }
        let start = pos;
        while let Some(b) = bytes.get(pos) {
            if !b.is_ascii_digit() {
                break;
            }
            pos += 1;
        }
        if start == pos {
            return Err(corrupt(format!(
                "header: expected the {} as a number",
                names[k]
            )));
        }
        let text = std::str::from_utf8(&bytes[start..pos]).unwrap_or("");
        *field = text
            .parse::<u64>()
            .ok()
            .filter(|&v| v <= u32::MAX as u64)
            .ok_or_else(|| corrupt(format!("header: {} {text} is out of range", names[k])))?;
    }
    // Exactly one whitespace byte separates the header from the raster.
    match bytes.get(pos) {
        Some(b) if b.is_ascii_whitespace() => pos += 1,
        _ => return Err(corrupt("header: no whitespace after maxval".into())),
    }
    let [width, height, maxval] = fields;
    if width == 0 || height == 0 {
        return Err(corrupt(format!("image of {width}x{height} is empty")));
    }
    if maxval != 255 {
        return Err(corrupt(format!(
            "maxval {maxval} is not supported (frames are 8-bit, maxval 255)"
        )));
    }
    let n = width
        .checked_mul(height)
        .filter(|&n| n <= isize::MAX as u64)
        .ok_or_else(|| corrupt(format!("image of {width}x{height} is too large")))?
        as usize;
    let raster = &bytes[pos..];
    if raster.len() < n {
        return Err(corrupt(format!(
            "truncated data: {width}x{height} needs {n} bytes, the file has {}",
            raster.len()
        )));
    }
    data.clear();
    data.extend_from_slice(&raster[..n]);
    Ok((width as u32, height as u32))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p() -> &'static Path {
        Path::new("frames/000003.pgm")
    }

    #[test]
    fn round_trip_and_comments() {
        let data: Vec<u8> = (0..12).collect();
        let enc = encode(4, 3, &data);
        assert_eq!(
            decode(&enc, p()).unwrap(),
            Pgm {
                width: 4,
                height: 3,
                data: data.clone()
            }
        );
        let mut with_comments = b"P5 # made by hand\n# another\n4\t3 #x\n255\n".to_vec();
        with_comments.extend_from_slice(&data);
        assert_eq!(decode(&with_comments, p()).unwrap().data, data);
    }

    #[test]
    fn errors_name_the_file_and_problem() {
        let e = decode(b"P6\n4 3\n255\n", p()).unwrap_err().to_string();
        assert!(e.contains("000003.pgm") && e.contains("bad magic"), "{e}");
        let e = decode(b"P5\n4 3\n65535\n", p()).unwrap_err().to_string();
        assert!(e.contains("maxval 65535"), "{e}");
        let e = decode(b"P5\n4 3\n255\n\x01\x02", p())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("truncated") && e.contains("needs 12 bytes"),
            "{e}"
        );
        let e = decode(b"P5\n4 x\n255\n", p()).unwrap_err().to_string();
        assert!(e.contains("height"), "{e}");
        let e = decode(b"P5\n0 3\n255\n", p()).unwrap_err().to_string();
        assert!(e.contains("empty"), "{e}");
        assert!(decode(b"P5\n99999999999 99999999999\n255\n", p()).is_err());
    }
}
