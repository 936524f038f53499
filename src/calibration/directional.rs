//! The profile's `[directional]` table (issue 17): each light's flat field as a 16-bit gray PNG
//! beside the profile and its fitted position, as step 8 of the wizard found them
//! ([`super::workflow::DirectionalLight`]):
//!
//! ```toml
//! [directional]
//! [[directional.lights]]
//! segment = "north"
//! level = 7
//! source_px = [511.5, -96.0, 576.0]   # LEDs' centroid, frame pixels, z towards the camera
//! flat = "light-north.png"           # luma / white reflectance = sample * flat_scale
//! flat_scale = 0.0041
//! ```
//!
//! Optional: profiles older than the table, or whose step 8 was skipped, load without it. What
//! is read is bounded: at most one entry a light, each image the profile's frame size (checked
//! before its pixels are read), every number finite and in range.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::device::light::Segment;
use crate::fsio::AtomicFile;
use crate::relief::FlatField;

use super::workflow::DirectionalLight;
use super::CalibrationError;

/// Name of the table in the profile.
pub const TABLE: &str = "directional";

/// Positions further than this from the frame (pixels) are no light head's.
const MAX_SOURCE_PX: f64 = 1e6;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Table {
    lights: Vec<Entry>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Entry {
    segment: String,
    level: u8,
    source_px: [f64; 3],
    flat: String,
    flat_scale: f64,
}

fn error(path: &Path, message: impl Into<String>) -> CalibrationError {
    CalibrationError::Profile {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// The image file of `segment`'s flat field for a profile at `toml_path`: `NAME.light-north.png`
/// beside `NAME.toml`, or `light-north.png` in a profile folder.
pub fn image_name(toml_path: &Path, segment: Segment) -> String {
    match toml_path.file_stem().and_then(|s| s.to_str()) {
        Some(stem)
            if toml_path.file_name()
                != Some(std::ffi::OsStr::new(super::profile::PROFILE_FILE)) =>
        {
            format!("{stem}.light-{}.png", segment.name())
        }
        _ => format!("light-{}.png", segment.name()),
    }
}

/// The image files `lights` take beside a profile at `toml_path`.
pub fn files(toml_path: &Path, lights: &[DirectionalLight]) -> Vec<PathBuf> {
    let dir = toml_path.parent().unwrap_or(Path::new("."));
    lights
        .iter()
        .map(|l| dir.join(image_name(toml_path, l.segment)))
        .collect()
}

/// Writes each light's flat field beside `toml_path` and returns the table naming them.
pub fn save(
    toml_path: &Path,
    lights: &[DirectionalLight],
) -> Result<toml::Value, CalibrationError> {
    let dir = toml_path.parent().unwrap_or(Path::new("."));
    // The profile's folder is made by the profile's own save, which comes after the images.
    std::fs::create_dir_all(dir).map_err(|e| error(dir, e.to_string()))?;
    let mut entries = Vec::new();
    for l in lights {
        let name = image_name(toml_path, l.segment);
        let path = dir.join(&name);
        let max = l.flat.white.iter().fold(0.0f32, |m, &v| m.max(v));
        let scale = if max > 0.0 { max as f64 / 65535.0 } else { 1.0 };
        let samples: Vec<u16> = l
            .flat
            .white
            .iter()
            .map(|&v| ((v.max(0.0) as f64 / scale).round()).min(65535.0) as u16)
            .collect();
        write_gray16(&path, l.flat.width as u32, l.flat.height as u32, &samples)?;
        entries.push(Entry {
            segment: l.segment.name().to_string(),
            level: l.level,
            source_px: l.source,
            flat: name,
            flat_scale: scale,
        });
    }
    toml::Value::try_from(Table { lights: entries })
        .map_err(|e| error(toml_path, format!("cannot encode [{TABLE}]: {e}")))
}

fn write_gray16(path: &Path, w: u32, h: u32, samples: &[u16]) -> Result<(), CalibrationError> {
    let fail = |e: String| error(path, e);
    let mut file = AtomicFile::create(path).map_err(|e| fail(e.to_string()))?;
    {
        let mut enc = png::Encoder::new(&mut file, w, h);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Sixteen);
        let mut wr = enc.write_header().map_err(|e| fail(e.to_string()))?;
        let bytes: Vec<u8> = samples.iter().flat_map(|v| v.to_be_bytes()).collect();
        wr.write_image_data(&bytes)
            .map_err(|e| fail(e.to_string()))?;
        wr.finish().map_err(|e| fail(e.to_string()))?;
    }
    file.commit().map_err(|e| fail(e.to_string()))
}

/// Reads the table (if the profile has one) and its images, which must be `width` x `height`.
pub fn load(
    value: Option<&toml::Value>,
    toml_path: &Path,
    width: u32,
    height: u32,
) -> Result<Vec<DirectionalLight>, CalibrationError> {
    let Some(value) = value else {
        return Ok(Vec::new());
    };
    let table: Table = value
        .clone()
        .try_into()
        .map_err(|e| error(toml_path, format!("[{TABLE}]: {e}")))?;
    if table.lights.len() > Segment::ALL.len() {
        return Err(error(
            toml_path,
            format!(
                "[{TABLE}]: {} lights, a head has {}",
                table.lights.len(),
                Segment::ALL.len()
            ),
        ));
    }
    let dir = toml_path.parent().unwrap_or(Path::new("."));
    let mut out: Vec<DirectionalLight> = Vec::new();
    for e in table.lights {
        let bad = |m: String| error(toml_path, format!("[{TABLE}] {}: {m}", e.segment));
        let segment = Segment::ALL
            .into_iter()
            .find(|s| s.name() == e.segment)
            .ok_or_else(|| bad("no such light".into()))?;
        if out.iter().any(|l| l.segment == segment) {
            return Err(bad("given twice".into()));
        }
        if !e
            .source_px
            .iter()
            .all(|v| v.is_finite() && v.abs() < MAX_SOURCE_PX)
            || e.source_px[2] <= 0.0
        {
            return Err(bad(format!("source_px {:?} out of range", e.source_px)));
        }
        if !(e.flat_scale.is_finite() && e.flat_scale > 0.0 && e.flat_scale < 1e6) {
            return Err(bad(format!("flat_scale {} out of range", e.flat_scale)));
        }
        // The image is beside the profile: a bare file name only.
        if Path::new(&e.flat).file_name() != Some(std::ffi::OsStr::new(&e.flat)) {
            return Err(bad(format!("flat {:?} is not a file name", e.flat)));
        }
        let path = dir.join(&e.flat);
        let samples = read_gray16(&path, width, height)?;
        let white = samples
            .iter()
            .map(|&v| (v as f64 * e.flat_scale) as f32)
            .collect();
        out.push(DirectionalLight {
            segment,
            level: e.level,
            flat: FlatField {
                width: width as usize,
                height: height as usize,
                white,
            },
            source: e.source_px,
        });
    }
    Ok(out)
}

fn read_gray16(path: &Path, width: u32, height: u32) -> Result<Vec<u16>, CalibrationError> {
    let fail = |m: String| error(path, m);
    let file = std::fs::File::open(path).map_err(|e| fail(e.to_string()))?;
    let mut reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .map_err(|e| fail(e.to_string()))?;
    let info = reader.info();
    if (info.width, info.height) != (width, height)
        || info.color_type != png::ColorType::Grayscale
        || info.bit_depth != png::BitDepth::Sixteen
    {
        return Err(fail(format!(
            "a {}x{} {:?} {:?} image; a {width}x{height} 16-bit gray one expected",
            info.width, info.height, info.color_type, info.bit_depth
        )));
    }
    let mut buf = vec![0u8; reader.output_buffer_size()];
    let frame = reader
        .next_frame(&mut buf)
        .map_err(|e| fail(e.to_string()))?;
    Ok(buf[..frame.buffer_size()]
        .chunks_exact(2)
        .map(|c| u16::from_be_bytes([c[0], c[1]]))
        .collect())
}
