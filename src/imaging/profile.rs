//! The flat-field calibration profile on disk: a TOML file beside a 16-bit gain image and an
//! optional 8-bit dark frame.
//!
//! ```toml
//! [flat_field]
//! width = 1024
//! height = 768
//! pixel_format = "bayer_rggb8"
//! gain_scale = 4096        # image value = gain * gain_scale (4096 stores Q4.12 losslessly)
//! gain_map = "gains.png"   # 16-bit gray (one gain a pixel) or 16-bit RGB (one per channel); TIFF too
//! dark_frame = "dark.png"  # optional, 8-bit, same layout as the gain map
//!
//! [camera]                 # any other table (or key) is metadata: kept on load, written on save
//! model = "FO323C"
//! ```
//!
//! File names are relative to the TOML file's folder. The calibration workflow adds its own tables
//! (`[camera]`, `[settings]`, `[statistics]`, ...), so unknown tables and keys are kept, never
//! rejected.

use std::path::{Path, PathBuf};

use super::flatfield::{FlatField, GAIN_ONE};
use super::{ImagingError, PixelFormat};

/// Name of the profile's TOML file when a folder is given.
pub const PROFILE_FILE: &str = "flat_field.toml";
/// Default file name of the gain image.
pub const DEFAULT_GAIN_MAP: &str = "gains.png";
/// Default file name of the dark frame.
pub const DEFAULT_DARK_FRAME: &str = "dark.png";
/// Default `gain_scale`: the Q4.12 gains themselves, so a save-load round trip is exact.
pub const DEFAULT_GAIN_SCALE: f64 = GAIN_ONE as f64;

/// A flat field with the camera format it was calibrated for and the profile's metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct FlatFieldProfile {
    /// Pixel format of the frames the map corrects.
    pub pixel_format: PixelFormat,
    pub flat_field: FlatField,
    /// Image value = gain * `gain_scale`.
    pub gain_scale: f64,
    /// File name of the gain image, relative to the TOML file.
    pub gain_map: String,
    /// File name of the dark frame (used when the flat field has one).
    pub dark_frame: String,
    /// Keys of `[flat_field]` this module does not know, kept for the tools that wrote them.
    pub extra_keys: toml::Table,
    /// Everything outside `[flat_field]` (`[camera]`, `[settings]`, `[statistics]`, ...).
    pub metadata: toml::Table,
}

#[derive(serde::Deserialize)]
struct Section {
    width: u32,
    height: u32,
    pixel_format: String,
    gain_scale: f64,
    gain_map: String,
    #[serde(default)]
    dark_frame: Option<String>,
    #[serde(flatten)]
    extra: toml::Table,
}

fn file_error(path: &Path, message: impl Into<String>) -> ImagingError {
    ImagingError::File {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

impl FlatFieldProfile {
    /// A profile with default file names and gain scale and no metadata.
    pub fn new(pixel_format: PixelFormat, flat_field: FlatField) -> Result<Self, ImagingError> {
        if !flat_field.supports(pixel_format) {
            return Err(ImagingError::FlatFieldFormat {
                channels: flat_field.channels(),
                format: pixel_format,
            });
        }
        Ok(FlatFieldProfile {
            pixel_format,
            flat_field,
            gain_scale: DEFAULT_GAIN_SCALE,
            gain_map: DEFAULT_GAIN_MAP.to_string(),
            dark_frame: DEFAULT_DARK_FRAME.to_string(),
            extra_keys: toml::Table::new(),
            metadata: toml::Table::new(),
        })
    }

    /// The metadata table `name` (created if absent), for tools adding `[camera]` and the like.
    pub fn metadata_table(&mut self, name: &str) -> Option<&mut toml::Table> {
        self.metadata
            .entry(name.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
    }

    /// Loads a profile from its TOML file, or from a folder holding [`PROFILE_FILE`].
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ImagingError> {
        let path = path.as_ref();
        let toml_path = if path.is_dir() {
            path.join(PROFILE_FILE)
        } else {
            path.to_path_buf()
        };
        let dir = toml_path.parent().unwrap_or(Path::new(".")).to_path_buf();
        let text = std::fs::read_to_string(&toml_path).map_err(|e| {
            file_error(
                &toml_path,
                format!("cannot read the flat-field profile: {e}"),
            )
        })?;
        let mut metadata: toml::Table = text
            .parse()
            .map_err(|e| file_error(&toml_path, format!("bad TOML: {e}")))?;
        let section = metadata
            .remove("flat_field")
            .ok_or_else(|| file_error(&toml_path, "no [flat_field] table"))?;
        let section: Section = section
            .try_into()
            .map_err(|e| file_error(&toml_path, format!("[flat_field]: {e}")))?;
        let pixel_format = PixelFormat::from_name(&section.pixel_format)
            .map_err(|e| file_error(&toml_path, format!("[flat_field] pixel_format: {e}")))?;
        let gain_scale = section.gain_scale;
        if !(gain_scale.is_finite() && gain_scale > 0.0) {
            return Err(file_error(
                &toml_path,
                format!("[flat_field] gain_scale must be finite and positive, not {gain_scale}"),
            ));
        }
        let (w, h) = (section.width, section.height);
        if w == 0 || h == 0 {
            return Err(file_error(
                &toml_path,
                format!("[flat_field] size {w}x{h} is empty"),
            ));
        }

        let gains_path = dir.join(&section.gain_map);
        let (channels, values) = read_gain_image(&gains_path, &toml_path, w, h)?;
        let gains = values
            .iter()
            .map(|&v| {
                if gain_scale == DEFAULT_GAIN_SCALE {
                    v
                } else {
                    // A value rounding to 0 is reported as a zero gain by `from_fixed`.
                    let q = (v as f64 / gain_scale * GAIN_ONE as f64).round();
                    q.min(u16::MAX as f64) as u16
                }
            })
            .collect::<Vec<u16>>();
        let dark = match &section.dark_frame {
            Some(name) => {
                let dark_path = dir.join(name);
                Some(read_dark_image(&dark_path, &toml_path, w, h, channels)?)
            }
            None => None,
        };
        let flat_field = FlatField::from_fixed(w, h, channels, gains, dark)
            .map_err(|e| file_error(&gains_path, e.to_string()))?;
        if !flat_field.supports(pixel_format) {
            return Err(file_error(
                &gains_path,
                format!("a gain map with {channels} channels cannot correct {pixel_format} frames"),
            ));
        }
        tracing::debug!(path = %toml_path.display(), width = w, height = h, channels, "loaded flat-field profile");
        Ok(FlatFieldProfile {
            pixel_format,
            flat_field,
            gain_scale,
            gain_map: section.gain_map,
            dark_frame: section
                .dark_frame
                .unwrap_or_else(|| DEFAULT_DARK_FRAME.to_string()),
            extra_keys: section.extra,
            metadata,
        })
    }

    /// Writes the profile: to `path` if it names a `.toml` file (images beside it), otherwise into
    /// the folder `path` (created if needed) as [`PROFILE_FILE`]. Returns the TOML file's path.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<PathBuf, ImagingError> {
        let path = path.as_ref();
        let is_toml = path.extension().is_some_and(|e| e == "toml") && !path.is_dir();
        let (dir, toml_path) = if is_toml {
            let dir = path.parent().unwrap_or(Path::new(".")).to_path_buf();
            (dir, path.to_path_buf())
        } else {
            (path.to_path_buf(), path.join(PROFILE_FILE))
        };
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(&dir)
                .map_err(|e| file_error(&dir, format!("cannot create the profile folder: {e}")))?;
        }
        let ff = &self.flat_field;
        let (w, h, channels) = (ff.width(), ff.height(), ff.channels());
        if !(self.gain_scale.is_finite() && self.gain_scale > 0.0) {
            return Err(file_error(
                &toml_path,
                format!(
                    "gain_scale must be finite and positive, not {}",
                    self.gain_scale
                ),
            ));
        }

        let gains_path = dir.join(&self.gain_map);
        let values = ff
            .gains()
            .iter()
            .map(|&g| {
                if self.gain_scale == DEFAULT_GAIN_SCALE {
                    return Ok(g);
                }
                let v = (g as f64 / GAIN_ONE as f64 * self.gain_scale).round();
                if v > u16::MAX as f64 || v < 1.0 {
                    Err(file_error(
                        &gains_path,
                        format!(
                            "gain {} times gain_scale {} does not fit a 16-bit image value",
                            g as f64 / GAIN_ONE as f64,
                            self.gain_scale
                        ),
                    ))
                } else {
                    Ok(v as u16)
                }
            })
            .collect::<Result<Vec<u16>, _>>()?;
        // Every file through a temporary beside it; all are put in place together at the end.
        let mut files = Vec::with_capacity(3);
        let encode = |path: &Path,
                      write: &dyn Fn(
            &mut crate::fsio::AtomicFile,
            image::ImageFormat,
        ) -> image::ImageResult<()>|
         -> Result<crate::fsio::AtomicFile, String> {
            let format = image::ImageFormat::from_path(path).map_err(|e| e.to_string())?;
            let mut f = crate::fsio::AtomicFile::create(path).map_err(|e| e.to_string())?;
            write(&mut f, format).map_err(|e| e.to_string())?;
            Ok(f)
        };
        let saved = if channels == 1 {
            image::ImageBuffer::<image::Luma<u16>, _>::from_raw(w, h, values).map(|img| {
                encode(&gains_path, &|f, fmt| img.write_to(f, fmt)).map(|f| files.push(f))
            })
        } else {
            image::ImageBuffer::<image::Rgb<u16>, _>::from_raw(w, h, values).map(|img| {
                encode(&gains_path, &|f, fmt| img.write_to(f, fmt)).map(|f| files.push(f))
            })
        };
        match saved {
            Some(Ok(())) => {}
            Some(Err(e)) => {
                return Err(file_error(
                    &gains_path,
                    format!("cannot write the gain map: {e}"),
                ))
            }
            None => return Err(file_error(&gains_path, "gain map does not match its size")),
        }

        let mut section = self.extra_keys.clone();
        section.insert("width".into(), toml::Value::Integer(w as i64));
        section.insert("height".into(), toml::Value::Integer(h as i64));
        section.insert(
            "pixel_format".into(),
            toml::Value::String(self.pixel_format.name().into()),
        );
        section.insert("gain_scale".into(), toml::Value::Float(self.gain_scale));
        section.insert(
            "gain_map".into(),
            toml::Value::String(self.gain_map.clone()),
        );
        section.remove("dark_frame");
        if let Some(dark) = ff.dark() {
            let dark_path = dir.join(&self.dark_frame);
            let saved = if channels == 1 {
                image::GrayImage::from_raw(w, h, dark.to_vec()).map(|img| {
                    encode(&dark_path, &|f, fmt| img.write_to(f, fmt)).map(|f| files.push(f))
                })
            } else {
                image::RgbImage::from_raw(w, h, dark.to_vec()).map(|img| {
                    encode(&dark_path, &|f, fmt| img.write_to(f, fmt)).map(|f| files.push(f))
                })
            };
            match saved {
                Some(Ok(())) => {}
                Some(Err(e)) => {
                    return Err(file_error(
                        &dark_path,
                        format!("cannot write the dark frame: {e}"),
                    ))
                }
                None => return Err(file_error(&dark_path, "dark frame does not match its size")),
            }
            section.insert(
                "dark_frame".into(),
                toml::Value::String(self.dark_frame.clone()),
            );
        }
        let mut root = self.metadata.clone();
        root.insert("flat_field".into(), toml::Value::Table(section));
        let text = toml::to_string(&root)
            .map_err(|e| file_error(&toml_path, format!("cannot encode the profile: {e}")))?;
        let mut toml_file = crate::fsio::AtomicFile::create(&toml_path)
            .map_err(|e| file_error(&toml_path, format!("cannot write the profile: {e}")))?;
        std::io::Write::write_all(&mut toml_file, text.as_bytes())
            .map_err(|e| file_error(&toml_path, format!("cannot write the profile: {e}")))?;
        files.push(toml_file);
        crate::fsio::commit_all(files)
            .map_err(|e| file_error(&e.path, format!("cannot write the profile: {}", e.source)))?;
        Ok(toml_path)
    }
}

/// Reads the 16-bit gain image: returns (channels, raw image values).
fn read_gain_image(
    path: &Path,
    toml_path: &Path,
    w: u32,
    h: u32,
) -> Result<(usize, Vec<u16>), ImagingError> {
    if !path.exists() {
        return Err(file_error(
            path,
            format!("gain map named in {} is missing", toml_path.display()),
        ));
    }
    let img = image::open(path)
        .map_err(|e| file_error(path, format!("cannot read the gain map: {e}")))?;
    check_size(path, toml_path, img.width(), img.height(), w, h)?;
    match img {
        image::DynamicImage::ImageLuma16(img) => Ok((1, img.into_raw())),
        image::DynamicImage::ImageRgb16(img) => Ok((3, img.into_raw())),
        image::DynamicImage::ImageLuma8(_)
        | image::DynamicImage::ImageLumaA8(_)
        | image::DynamicImage::ImageRgb8(_)
        | image::DynamicImage::ImageRgba8(_) => Err(file_error(
            path,
            "is an 8-bit image; the gain map must be 16-bit gray (or 16-bit RGB), value = gain * gain_scale",
        )),
        other => Err(file_error(
            path,
            format!(
                "has colour type {:?}; the gain map must be 16-bit gray (or 16-bit RGB)",
                other.color()
            ),
        )),
    }
}

/// Reads the 8-bit dark frame with the gain map's channel count.
fn read_dark_image(
    path: &Path,
    toml_path: &Path,
    w: u32,
    h: u32,
    channels: usize,
) -> Result<Vec<u8>, ImagingError> {
    if !path.exists() {
        return Err(file_error(
            path,
            format!("dark frame named in {} is missing", toml_path.display()),
        ));
    }
    let img = image::open(path)
        .map_err(|e| file_error(path, format!("cannot read the dark frame: {e}")))?;
    check_size(path, toml_path, img.width(), img.height(), w, h)?;
    match (img, channels) {
        (image::DynamicImage::ImageLuma8(img), 1) => Ok(img.into_raw()),
        (image::DynamicImage::ImageRgb8(img), 3) => Ok(img.into_raw()),
        (other, _) => Err(file_error(
            path,
            format!(
                "has colour type {:?}; the dark frame must be 8-bit {} like the gain map",
                other.color(),
                if channels == 1 { "gray" } else { "RGB" }
            ),
        )),
    }
}

fn check_size(
    path: &Path,
    toml_path: &Path,
    iw: u32,
    ih: u32,
    w: u32,
    h: u32,
) -> Result<(), ImagingError> {
    if (iw, ih) != (w, h) {
        return Err(file_error(
            path,
            format!("is {iw}x{ih} but {} says {w}x{h}", toml_path.display()),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imaging::BayerPattern;

    fn sample_flat(channels: usize, dark: bool) -> FlatField {
        let (w, h) = (9u32, 6u32);
        let n = (w * h) as usize * channels;
        let gains: Vec<f32> = (0..n).map(|i| 0.6 + (i % 17) as f32 * 0.37).collect();
        let dark = dark.then(|| (0..n).map(|i| (i % 13) as u8).collect());
        FlatField::from_gains(w, h, channels, &gains, dark).unwrap()
    }

    const EXTRA_TABLES: &str = r#"
[camera]
model = "FO323C"
serial = 1234

[settings]
shutter = 310
gain = 180

[statistics]
mean = 171.5
"#;

    #[test]
    fn round_trip_keeps_gains_dark_frame_and_metadata() {
        let dir = tempfile::tempdir().unwrap();
        let mut profile = FlatFieldProfile::new(
            PixelFormat::Bayer8(BayerPattern::Grbg),
            sample_flat(1, true),
        )
        .unwrap();
        profile.metadata = EXTRA_TABLES.parse().unwrap();
        profile
            .metadata_table("calibration")
            .unwrap()
            .insert("frames".into(), 32.into());
        profile
            .extra_keys
            .insert("note".into(), "white target".into());
        let toml_path = profile.save(dir.path().join("cal")).unwrap();
        assert_eq!(toml_path, dir.path().join("cal").join(PROFILE_FILE));
        assert!(dir.path().join("cal/gains.png").exists());
        assert!(dir.path().join("cal/dark.png").exists());
        let back = FlatFieldProfile::load(dir.path().join("cal")).unwrap();
        assert_eq!(back, profile);
        assert_eq!(back.metadata["camera"]["model"].as_str(), Some("FO323C"));
        let again = FlatFieldProfile::load(&toml_path).unwrap();
        assert_eq!(again, profile);
    }

    #[test]
    fn round_trip_rgb_map_as_tiff_with_another_scale() {
        let dir = tempfile::tempdir().unwrap();
        let mut profile =
            FlatFieldProfile::new(PixelFormat::Yuv420p, sample_flat(3, false)).unwrap();
        profile.gain_map = "gains.tiff".into();
        profile.gain_scale = 4096.0;
        let path = profile.save(dir.path().join("webcam.toml")).unwrap();
        assert_eq!(FlatFieldProfile::load(&path).unwrap(), profile);

        // gain_scale 1000 quantises differently but stays within a Q4.12 step of 1/1000.
        profile.gain_scale = 1000.0;
        let path = profile.save(dir.path().join("scaled.toml")).unwrap();
        let back = FlatFieldProfile::load(&path).unwrap();
        for (a, b) in back
            .flat_field
            .gains()
            .iter()
            .zip(profile.flat_field.gains())
        {
            assert!(
                (*a as f64 - *b as f64).abs() <= 4096.0 / 1000.0 / 2.0 + 1.0,
                "{a} vs {b}"
            );
        }
    }

    #[test]
    fn a_hand_written_profile_with_integer_scale_loads() {
        let dir = tempfile::tempdir().unwrap();
        let img = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(
            2,
            2,
            vec![10000u16, 20000, 5000, 10000],
        )
        .unwrap();
        img.save(dir.path().join("g.png")).unwrap();
        let text = format!(
            "{EXTRA_TABLES}\n[flat_field]\nwidth = 2\nheight = 2\npixel_format = \"gray8\"\ngain_scale = 10000\ngain_map = \"g.png\"\n"
        );
        std::fs::write(dir.path().join("p.toml"), text).unwrap();
        let p = FlatFieldProfile::load(dir.path().join("p.toml")).unwrap();
        assert_eq!(p.flat_field.gains(), &[4096, 8192, 2048, 4096]);
        assert_eq!(p.pixel_format, PixelFormat::Gray8);
        assert_eq!(p.metadata["settings"]["shutter"].as_integer(), Some(310));
    }

    /// Writes a valid gray8 profile and lets `spoil` break it; returns the load error text.
    fn load_error(spoil: impl FnOnce(&Path)) -> String {
        let dir = tempfile::tempdir().unwrap();
        let profile = FlatFieldProfile::new(PixelFormat::Gray8, sample_flat(1, true)).unwrap();
        let path = profile.save(dir.path()).unwrap();
        spoil(dir.path());
        FlatFieldProfile::load(&path).unwrap_err().to_string()
    }

    #[test]
    fn broken_profiles_give_errors_naming_the_file() {
        let msg = load_error(|d| std::fs::remove_file(d.join("gains.png")).unwrap());
        assert!(
            msg.contains("gains.png") && msg.contains("missing"),
            "{msg}"
        );
        let msg = load_error(|d| std::fs::remove_file(d.join("dark.png")).unwrap());
        assert!(msg.contains("dark.png") && msg.contains("missing"), "{msg}");
        let msg = load_error(|d| {
            image::GrayImage::new(9, 6)
                .save(d.join("gains.png"))
                .unwrap();
        });
        assert!(msg.contains("gains.png") && msg.contains("8-bit"), "{msg}");
        let msg = load_error(|d| {
            image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_pixel(8, 6, image::Luma([4096]))
                .save(d.join("gains.png"))
                .unwrap();
        });
        assert!(
            msg.contains("gains.png") && msg.contains("8x6") && msg.contains("9x6"),
            "{msg}"
        );
        let msg = load_error(|d| {
            let mut img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_pixel(
                9,
                6,
                image::Luma([4096]),
            );
            img.put_pixel(4, 2, image::Luma([0]));
            img.save(d.join("gains.png")).unwrap();
        });
        assert!(
            msg.contains("gains.png") && msg.contains("(4, 2)") && msg.contains("zero"),
            "{msg}"
        );
        let msg =
            load_error(|d| std::fs::write(d.join(PROFILE_FILE), "[flat_field\nwidth = 3").unwrap());
        assert!(
            msg.contains(PROFILE_FILE) && msg.contains("bad TOML"),
            "{msg}"
        );
        let msg =
            load_error(|d| std::fs::write(d.join(PROFILE_FILE), "[camera]\nx = 1\n").unwrap());
        assert!(msg.contains("no [flat_field]"), "{msg}");
        let msg = load_error(|d| {
            let p = d.join(PROFILE_FILE);
            let t = std::fs::read_to_string(&p)
                .unwrap()
                .replace("gray8", "bayer_xyz8");
            std::fs::write(p, t).unwrap();
        });
        assert!(msg.contains("bayer_xyz8"), "{msg}");
        let msg = load_error(|d| {
            let p = d.join(PROFILE_FILE);
            let t = std::fs::read_to_string(&p)
                .unwrap()
                .replace("gain_scale", "gain_skale");
            std::fs::write(p, t).unwrap();
        });
        assert!(msg.contains("gain_scale"), "{msg}");
        let err = FlatFieldProfile::load("/nonexistent/brushcam/flat.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("/nonexistent/brushcam/flat.toml"), "{err}");
    }
}
