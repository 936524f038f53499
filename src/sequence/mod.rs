//! The recorded-sequence folder format (`sequence.toml`, `frames/`, `white/`, `truth.csv`) and pose
//! CSV files; [`recorder`] writes a live stream into one from a thread of its own.
//!
//! ```text
//! DIR/sequence.toml    width, height, pixel_format, fps, optional px_per_mm, optional [lens]
//! DIR/frames/000000.pgm  ...   PGM P5 for bayer_* and gray8, .png for rgb8, .yuv (raw I420) for yuv420p
//! DIR/white/000000.pgm   ...   optional white-target frames, same format
//! DIR/truth.csv                optional true poses (see [`pose_csv`])
//! ```
//! `sequence.toml` is a recording format: unknown keys are ignored with a warning, never an error,
//! so recordings from newer versions or other tools still load. Opening checks the folder (info,
//! numbering without gaps); a corrupt frame is an error of that frame alone, for the caller to
//! report and skip.

pub mod pgm;
pub mod pose_csv;
pub mod recorder;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

pub use pose_csv::PoseStatus;

use crate::geometry::Pose;
use crate::imaging::LensModel;
use crate::imaging::{Frame, PixelFormat};

pub const INFO_FILE: &str = "sequence.toml";
pub const FRAMES_DIR: &str = "frames";
pub const WHITE_DIR: &str = "white";
pub const TRUTH_FILE: &str = "truth.csv";

/// Errors of reading and writing sequences; each names the file and the problem.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SequenceError {
    /// A file or folder could not be read or written.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The folder has no `sequence.toml`.
    #[error("{path}: missing (a sequence folder needs sequence.toml)")]
    MissingInfo { path: PathBuf },
    /// `sequence.toml` is not valid TOML or lacks a required key.
    #[error("{path}: {message}")]
    BadInfo { path: PathBuf, message: String },
    /// The `[lens]` table is not one the lens correction can apply (the error names the file).
    #[error(transparent)]
    Lens(#[from] crate::imaging::undistort::UndistortError),
    /// `pixel_format` names no known format.
    #[error("{path}: unknown pixel_format {name:?} (expected one of bayer_rggb8, bayer_grbg8, bayer_gbrg8, bayer_bggr8, gray8, rgb8, yuv420p)")]
    UnknownFormat { path: PathBuf, name: String },
    /// The `frames/` folder is missing.
    #[error("{path}: missing frames folder")]
    MissingFramesDir { path: PathBuf },
    /// Frame numbering has a gap: `missing` is the first absent file.
    #[error(
        "{missing}: missing (frames are numbered without gaps; found {found} frames after it)"
    )]
    Gap { missing: PathBuf, found: usize },
    /// A frame's size differs from `sequence.toml`.
    #[error(
        "{path}: frame is {actual_w}x{actual_h}, sequence.toml says {expected_w}x{expected_h}"
    )]
    WrongSize {
        path: PathBuf,
        expected_w: u32,
        expected_h: u32,
        actual_w: u32,
        actual_h: u32,
    },
    /// A raw frame file has the wrong number of bytes.
    #[error("{path}: {actual} bytes, a {format} frame of {width}x{height} has {expected}")]
    WrongLength {
        path: PathBuf,
        format: PixelFormat,
        width: u32,
        height: u32,
        expected: usize,
        actual: usize,
    },
    /// A PGM file is malformed.
    #[error("{path}: corrupt PGM: {message}")]
    CorruptPgm { path: PathBuf, message: String },
    /// A PNG frame could not be decoded or written.
    #[error("{path}: PNG: {message}")]
    Png { path: PathBuf, message: String },
    /// A pose CSV row is malformed.
    #[error("{path}, line {line}: {message}")]
    Csv {
        path: PathBuf,
        line: usize,
        message: String,
    },
    /// Frame index beyond the end of the sequence.
    #[error("{dir}: frame {index} requested, the folder has {count}")]
    NoSuchFrame {
        dir: PathBuf,
        index: usize,
        count: usize,
    },
    /// A frame handed to the writer does not match the sequence's format or size.
    #[error("{dir}: cannot write a {actual} {actual_w}x{actual_h} frame into a {expected} {expected_w}x{expected_h} sequence")]
    Mismatch {
        dir: PathBuf,
        expected: PixelFormat,
        expected_w: u32,
        expected_h: u32,
        actual: PixelFormat,
        actual_w: u32,
        actual_h: u32,
    },
    /// The output folder already holds frames (refusing to overwrite recorded data).
    #[error("{path}: already holds frames; refusing to overwrite a recording")]
    AlreadyExists { path: PathBuf },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> SequenceError + '_ {
    move |source| SequenceError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// What `sequence.toml` says.
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceInfo {
    pub width: u32,
    pub height: u32,
    pub pixel_format: PixelFormat,
    pub fps: f64,
    pub px_per_mm: Option<f64>,
    /// The lens correction the recording asks for: `None` without a `[lens]` table or with
    /// `model = "none"`.
    pub lens: Option<LensModel>,
}

#[derive(serde::Deserialize)]
struct RawInfo {
    width: u32,
    height: u32,
    pixel_format: String,
    fps: f64,
    px_per_mm: Option<f64>,
    lens: Option<toml::Table>,
    #[serde(flatten)]
    extra: BTreeMap<String, toml::Value>,
}

impl SequenceInfo {
    /// Parses `sequence.toml` text; `path` names the file in errors and warnings.
    pub fn parse(text: &str, path: &Path) -> Result<Self, SequenceError> {
        let bad = |message: String| SequenceError::BadInfo {
            path: path.to_path_buf(),
            message,
        };
        let raw: RawInfo = toml::from_str(text).map_err(|e| bad(e.message().to_string()))?;
        for key in raw.extra.keys() {
            tracing::warn!(file = %path.display(), key, "ignoring unknown key in sequence.toml");
        }
        let pixel_format = PixelFormat::from_name(&raw.pixel_format).map_err(|_| {
            SequenceError::UnknownFormat {
                path: path.to_path_buf(),
                name: raw.pixel_format.clone(),
            }
        })?;
        if raw.width == 0 || raw.height == 0 {
            return Err(bad(format!(
                "frame size {}x{} is empty",
                raw.width, raw.height
            )));
        }
        // Bounded before anything is sized from it (frame buffers, the engine's pyramids).
        let cap = crate::mosaic::canvas::MAX_FRAME_SIDE;
        if raw.width > cap || raw.height > cap {
            return Err(bad(format!(
                "frame size {}x{} is larger than {cap} px a side",
                raw.width, raw.height
            )));
        }
        if !(raw.fps.is_finite() && raw.fps > 0.0) {
            return Err(bad(format!("fps {} must be a positive number", raw.fps)));
        }
        if let Some(p) = raw.px_per_mm {
            if !(p.is_finite() && p > 0.0) {
                return Err(bad(format!("px_per_mm {p} must be a positive number")));
            }
        }
        // One parser for every [lens] table (profiles too): "none" means no correction, k3 is
        // applied, a term the model lacks is refused by name.
        let lens = match &raw.lens {
            None => None,
            Some(table) => LensModel::from_toml_table(table, &path.display().to_string())?,
        };
        Ok(SequenceInfo {
            width: raw.width,
            height: raw.height,
            pixel_format,
            fps: raw.fps,
            px_per_mm: raw.px_per_mm,
            lens,
        })
    }

    /// The `sequence.toml` text.
    pub fn to_toml(&self) -> String {
        let mut s = format!(
            "width = {}\nheight = {}\npixel_format = \"{}\"\nfps = {:?}\n",
            self.width, self.height, self.pixel_format, self.fps
        );
        if let Some(p) = self.px_per_mm {
            s.push_str(&format!("px_per_mm = {p:?}\n"));
        }
        if let Some(l) = &self.lens {
            s.push_str(&format!(
                "\n[lens]\nmodel = \"opencv_radial\"\nfx = {:?}\nfy = {:?}\ncx = {:?}\ncy = {:?}\nk1 = {:?}\nk2 = {:?}\np1 = {:?}\np2 = {:?}\n",
                l.fx, l.fy, l.cx, l.cy, l.k1, l.k2, l.p1, l.p2
            ));
            if l.k3 != 0.0 {
                s.push_str(&format!("k3 = {:?}\n", l.k3));
            }
        }
        s
    }

    /// File extension of this format's frames.
    pub fn frame_extension(&self) -> &'static str {
        extension(self.pixel_format)
    }
}

fn extension(format: PixelFormat) -> &'static str {
    match format {
        PixelFormat::Bayer8(_) | PixelFormat::Gray8 => "pgm",
        PixelFormat::Rgb8 => "png",
        PixelFormat::Yuv420p => "yuv",
    }
}

fn frame_name(index: usize, ext: &str) -> String {
    format!("{index:06}.{ext}")
}

/// Counts the numbered frame files in `dir` and checks the numbering has no gaps.
fn scan_frames(dir: &Path, ext: &str) -> Result<usize, SequenceError> {
    let mut numbers = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io_err(dir))? {
        let entry = entry.map_err(io_err(dir))?;
        let name = entry.file_name();
        let name = name.to_string_lossy();
        let parsed = name
            .strip_suffix(&format!(".{ext}"))
            .filter(|stem| !stem.is_empty() && stem.bytes().all(|b| b.is_ascii_digit()))
            .and_then(|stem| stem.parse::<usize>().ok());
        match parsed {
            Some(n) => numbers.push(n),
            None => {
                tracing::warn!(file = %entry.path().display(), "ignoring a file that is not a numbered .{ext} frame")
            }
        }
    }
    numbers.sort_unstable();
    for (i, &n) in numbers.iter().enumerate() {
        if n != i {
            return Err(SequenceError::Gap {
                missing: dir.join(frame_name(i, ext)),
                found: numbers.len() - i,
            });
        }
    }
    Ok(numbers.len())
}

/// An opened sequence folder.
#[derive(Debug, Clone)]
pub struct Sequence {
    dir: PathBuf,
    info: SequenceInfo,
    frames: usize,
    whites: usize,
}

impl Sequence {
    /// Opens a folder: reads `sequence.toml` and checks the numbering of `frames/` (and `white/`).
    pub fn open(dir: &Path) -> Result<Self, SequenceError> {
        let info_path = dir.join(INFO_FILE);
        if !info_path.is_file() {
            return Err(SequenceError::MissingInfo { path: info_path });
        }
        let text = std::fs::read_to_string(&info_path).map_err(io_err(&info_path))?;
        let info = SequenceInfo::parse(&text, &info_path)?;
        let frames_dir = dir.join(FRAMES_DIR);
        if !frames_dir.is_dir() {
            return Err(SequenceError::MissingFramesDir { path: frames_dir });
        }
        let ext = info.frame_extension();
        let frames = scan_frames(&frames_dir, ext)?;
        let white_dir = dir.join(WHITE_DIR);
        let whites = if white_dir.is_dir() {
            scan_frames(&white_dir, ext)?
        } else {
            0
        };
        tracing::debug!(dir = %dir.display(), frames, whites, "opened sequence");
        Ok(Sequence {
            dir: dir.to_path_buf(),
            info,
            frames,
            whites,
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn info(&self) -> &SequenceInfo {
        &self.info
    }

    /// Number of frames in `frames/`.
    pub fn len(&self) -> usize {
        self.frames
    }

    pub fn is_empty(&self) -> bool {
        self.frames == 0
    }

    /// Number of white-target frames in `white/` (0 when absent).
    pub fn white_len(&self) -> usize {
        self.whites
    }

    /// Path of frame `index`.
    pub fn frame_path(&self, index: usize) -> PathBuf {
        self.dir
            .join(FRAMES_DIR)
            .join(frame_name(index, self.info.frame_extension()))
    }

    /// Reads frame `index` (sequence number `index`, timestamp `index / fps`).
    pub fn frame(&self, index: usize) -> Result<Frame, SequenceError> {
        self.read_numbered(FRAMES_DIR, index, self.frames)
    }

    /// Reads white-target frame `index`.
    pub fn white_frame(&self, index: usize) -> Result<Frame, SequenceError> {
        self.read_numbered(WHITE_DIR, index, self.whites)
    }

    /// Reads frame `index` into `frame`, reusing its buffer and `file` (the file's bytes) for
    /// bayer and gray8 sequences, so that a reader with a pool of frames allocates nothing per
    /// frame; other formats are read as [`Sequence::frame`] does. The result equals
    /// [`Sequence::frame`]'s.
    pub fn read_frame_into(
        &self,
        index: usize,
        file: &mut Vec<u8>,
        frame: &mut Frame,
    ) -> Result<(), SequenceError> {
        if !matches!(
            self.info.pixel_format,
            PixelFormat::Bayer8(_) | PixelFormat::Gray8
        ) {
            *frame = self.frame(index)?;
            return Ok(());
        }
        if index >= self.frames {
            return Err(SequenceError::NoSuchFrame {
                dir: self.dir.join(FRAMES_DIR),
                index,
                count: self.frames,
            });
        }
        let path = self.frame_path(index);
        file.clear();
        std::io::Read::read_to_end(
            &mut std::fs::File::open(&path).map_err(io_err(&path))?,
            file,
        )
        .map_err(io_err(&path))?;
        let (w, h) = pgm::decode_into(file, &path, &mut frame.data)?;
        if (w, h) != (self.info.width, self.info.height) {
            return Err(SequenceError::WrongSize {
                path: path.clone(),
                expected_w: self.info.width,
                expected_h: self.info.height,
                actual_w: w,
                actual_h: h,
            });
        }
        frame.format = self.info.pixel_format;
        frame.width = w;
        frame.height = h;
        frame.sequence = index as u64;
        frame.timestamp = Duration::from_secs_f64(index as f64 / self.info.fps);
        Ok(())
    }

    /// Every frame in order; a corrupt frame is an `Err` item and the iteration goes on.
    pub fn frames(&self) -> impl Iterator<Item = Result<Frame, SequenceError>> + '_ {
        (0..self.frames).map(move |i| self.frame(i))
    }

    /// Every white-target frame in order.
    pub fn white_frames(&self) -> impl Iterator<Item = Result<Frame, SequenceError>> + '_ {
        (0..self.whites).map(move |i| self.white_frame(i))
    }

    /// The true poses of `truth.csv`, if the folder has one.
    pub fn truth(&self) -> Result<Option<Vec<Pose>>, SequenceError> {
        let path = self.dir.join(TRUTH_FILE);
        if !path.is_file() {
            return Ok(None);
        }
        Ok(Some(
            pose_csv::read(&path)?.into_iter().map(|(p, _)| p).collect(),
        ))
    }

    fn read_numbered(&self, sub: &str, index: usize, count: usize) -> Result<Frame, SequenceError> {
        let dir = self.dir.join(sub);
        if index >= count {
            return Err(SequenceError::NoSuchFrame { dir, index, count });
        }
        let path = dir.join(frame_name(index, self.info.frame_extension()));
        let frame = read_frame_file(&path, &self.info)?;
        Ok(frame.with_meta(
            index as u64,
            Duration::from_secs_f64(index as f64 / self.info.fps),
        ))
    }
}

/// Reads one frame file of a sequence with the given info.
pub fn read_frame_file(path: &Path, info: &SequenceInfo) -> Result<Frame, SequenceError> {
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    let (w, h) = (info.width, info.height);
    let wrong_size = |aw: u32, ah: u32| SequenceError::WrongSize {
        path: path.to_path_buf(),
        expected_w: w,
        expected_h: h,
        actual_w: aw,
        actual_h: ah,
    };
    let data = match info.pixel_format {
        PixelFormat::Bayer8(_) | PixelFormat::Gray8 => {
            let img = pgm::decode(&bytes, path)?;
            if (img.width, img.height) != (w, h) {
                return Err(wrong_size(img.width, img.height));
            }
            img.data
        }
        PixelFormat::Rgb8 => {
            let img = image::load_from_memory_with_format(&bytes, image::ImageFormat::Png)
                .map_err(|e| SequenceError::Png {
                    path: path.to_path_buf(),
                    message: e.to_string(),
                })?;
            if (img.width(), img.height()) != (w, h) {
                return Err(wrong_size(img.width(), img.height()));
            }
            img.to_rgb8().into_raw()
        }
        PixelFormat::Yuv420p => {
            let expected = info.pixel_format.buffer_len(w, h);
            if bytes.len() != expected {
                return Err(SequenceError::WrongLength {
                    path: path.to_path_buf(),
                    format: info.pixel_format,
                    width: w,
                    height: h,
                    expected,
                    actual: bytes.len(),
                });
            }
            bytes
        }
    };
    // Sizes were checked above, so this cannot fail; map it anyway rather than panic.
    Frame::new(info.pixel_format, w, h, data).map_err(|e| SequenceError::BadInfo {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

/// Writes a sequence folder frame by frame.
#[derive(Debug)]
pub struct SequenceWriter {
    dir: PathBuf,
    info: SequenceInfo,
    frames: usize,
    whites: usize,
}

impl SequenceWriter {
    /// Creates the folder (and `frames/`) and writes `sequence.toml`. Refuses a folder whose
    /// `frames/` or `white/` already holds frame files.
    pub fn create(dir: &Path, info: &SequenceInfo) -> Result<Self, SequenceError> {
        let ext = info.frame_extension();
        for sub in [FRAMES_DIR, WHITE_DIR] {
            let d = dir.join(sub);
            if d.is_dir() && has_frame_files(&d, ext)? {
                return Err(SequenceError::AlreadyExists { path: d });
            }
        }
        Self::create_overwriting(dir, info)
    }

    /// As [`SequenceWriter::create`], but first deletes the numbered frame files of `frames/` and
    /// `white/` and `truth.csv` (nothing else) so that no stale frame survives.
    pub fn create_overwriting(dir: &Path, info: &SequenceInfo) -> Result<Self, SequenceError> {
        let frames_dir = dir.join(FRAMES_DIR);
        std::fs::create_dir_all(&frames_dir).map_err(io_err(&frames_dir))?;
        for sub in [FRAMES_DIR, WHITE_DIR] {
            let d = dir.join(sub);
            if d.is_dir() {
                remove_frame_files(&d)?;
            }
        }
        let truth = dir.join(TRUTH_FILE);
        if truth.is_file() {
            std::fs::remove_file(&truth).map_err(io_err(&truth))?;
        }
        let info_path = dir.join(INFO_FILE);
        std::fs::write(&info_path, info.to_toml()).map_err(io_err(&info_path))?;
        Ok(SequenceWriter {
            dir: dir.to_path_buf(),
            info: info.clone(),
            frames: 0,
            whites: 0,
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Frames written so far.
    pub fn len(&self) -> usize {
        self.frames
    }

    pub fn is_empty(&self) -> bool {
        self.frames == 0
    }

    /// Appends a frame to `frames/`; returns its index.
    pub fn write_frame(&mut self, frame: &Frame) -> Result<usize, SequenceError> {
        let index = self.frames;
        let path = self
            .dir
            .join(FRAMES_DIR)
            .join(frame_name(index, self.info.frame_extension()));
        self.write_file(&path, frame)?;
        self.frames += 1;
        Ok(index)
    }

    /// Appends a white-target frame to `white/`; returns its index.
    pub fn write_white(&mut self, frame: &Frame) -> Result<usize, SequenceError> {
        let index = self.whites;
        let dir = self.dir.join(WHITE_DIR);
        if index == 0 {
            std::fs::create_dir_all(&dir).map_err(io_err(&dir))?;
        }
        let path = dir.join(frame_name(index, self.info.frame_extension()));
        self.write_file(&path, frame)?;
        self.whites += 1;
        Ok(index)
    }

    /// Writes `truth.csv` (every row `ok`).
    pub fn write_truth(&self, poses: &[Pose]) -> Result<(), SequenceError> {
        let rows: Vec<(Pose, PoseStatus)> = poses.iter().map(|&p| (p, PoseStatus::Ok)).collect();
        pose_csv::write(&self.dir.join(TRUTH_FILE), &rows)
    }

    fn write_file(&self, path: &Path, frame: &Frame) -> Result<(), SequenceError> {
        let i = &self.info;
        if frame.format != i.pixel_format || frame.width != i.width || frame.height != i.height {
            return Err(SequenceError::Mismatch {
                dir: self.dir.clone(),
                expected: i.pixel_format,
                expected_w: i.width,
                expected_h: i.height,
                actual: frame.format,
                actual_w: frame.width,
                actual_h: frame.height,
            });
        }
        let bytes = match frame.format {
            PixelFormat::Bayer8(_) | PixelFormat::Gray8 => {
                pgm::encode(frame.width, frame.height, &frame.data)
            }
            PixelFormat::Yuv420p => frame.data.clone(),
            PixelFormat::Rgb8 => {
                let mut out = Vec::new();
                let mut enc = png::Encoder::new(&mut out, frame.width, frame.height);
                enc.set_color(png::ColorType::Rgb);
                enc.set_depth(png::BitDepth::Eight);
                // Fast compression: a 1024x768 frame must be written at camera rate.
                enc.set_compression(png::Compression::Fast);
                let png_err = |e: png::EncodingError| SequenceError::Png {
                    path: path.to_path_buf(),
                    message: e.to_string(),
                };
                let mut w = enc.write_header().map_err(png_err)?;
                w.write_image_data(&frame.data).map_err(png_err)?;
                w.finish().map_err(png_err)?;
                out
            }
        };
        std::fs::write(path, bytes).map_err(io_err(path))
    }
}

fn is_frame_file(name: &str) -> bool {
    ["pgm", "png", "yuv"].iter().any(|ext| {
        name.strip_suffix(&format!(".{ext}"))
            .is_some_and(|stem| !stem.is_empty() && stem.bytes().all(|b| b.is_ascii_digit()))
    })
}

fn has_frame_files(dir: &Path, _ext: &str) -> Result<bool, SequenceError> {
    for entry in std::fs::read_dir(dir).map_err(io_err(dir))? {
        let entry = entry.map_err(io_err(dir))?;
        if is_frame_file(&entry.file_name().to_string_lossy()) {
            return Ok(true);
        }
    }
    Ok(false)
}

fn remove_frame_files(dir: &Path) -> Result<(), SequenceError> {
    for entry in std::fs::read_dir(dir).map_err(io_err(dir))? {
        let entry = entry.map_err(io_err(dir))?;
        if is_frame_file(&entry.file_name().to_string_lossy()) {
            let p = entry.path();
            std::fs::remove_file(&p).map_err(io_err(&p))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn info_round_trips_and_ignores_unknown_keys() {
        let info = SequenceInfo {
            width: 320,
            height: 240,
            pixel_format: PixelFormat::Yuv420p,
            fps: 30.0,
            px_per_mm: Some(5.6),
            lens: Some(LensModel {
                fx: 300.0,
                fy: 301.5,
                cx: 159.5,
                cy: 119.5,
                k1: -0.06,
                k2: 0.001,
                p1: 0.0,
                p2: 1e-4,
                k3: 0.0,
            }),
        };
        let p = Path::new("s/sequence.toml");
        assert_eq!(SequenceInfo::parse(&info.to_toml(), p).unwrap(), info);
        let newer = format!(
            "{}\nrecorder = \"v9\"\n[camera]\nserial = 7\n",
            info.to_toml()
        )
        .replace("[lens]", "[lens]\nthin_prism = 0.0");
        assert_eq!(SequenceInfo::parse(&newer, p).unwrap(), info);
        // k3 round-trips.
        let mut with_k3 = info.clone();
        if let Some(l) = with_k3.lens.as_mut() {
            l.k3 = -0.004;
        }
        assert_eq!(SequenceInfo::parse(&with_k3.to_toml(), p).unwrap(), with_k3);
    }

    #[test]
    fn lens_none_means_no_correction_and_unmodelled_terms_are_refused() {
        let p = Path::new("s/sequence.toml");
        let base = "width = 4\nheight = 4\nfps = 30.0\npixel_format = \"gray8\"\n";
        let none = SequenceInfo::parse(&format!("{base}[lens]\nmodel = \"none\"\n"), p).unwrap();
        assert_eq!(none.lens, None);
        let e = SequenceInfo::parse(
            &format!("{base}[lens]\nmodel = \"opencv_radial\"\nfx = 3.0\nfy = 3.0\ncx = 2.0\ncy = 2.0\nk1 = 0.1\nk4 = 0.02\n"),
            p,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("s/sequence.toml") && e.contains("k4"), "{e}");
        let k3 = SequenceInfo::parse(
            &format!("{base}[lens]\nmodel = \"opencv_radial\"\nfx = 3.0\nfy = 3.0\ncx = 2.0\ncy = 2.0\nk3 = 0.02\n"),
            p,
        )
        .unwrap();
        assert_eq!(k3.lens.map(|l| l.k3), Some(0.02));
    }

    #[test]
    fn info_errors_name_the_problem() {
        let p = Path::new("s/sequence.toml");
        let base = "width = 4\nheight = 4\nfps = 30.0\n";
        let e = SequenceInfo::parse(&format!("{base}pixel_format = \"bayer_xyz8\"\n"), p)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("s/sequence.toml") && e.contains("bayer_xyz8"),
            "{e}"
        );
        let e = SequenceInfo::parse("width = 4\n", p)
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing field"), "{e}");
        let e = SequenceInfo::parse(
            &format!("{base}pixel_format = \"gray8\"\n[lens]\nmodel = \"fisheye\"\nfx = 1.0\nfy = 1.0\ncx = 0.0\ncy = 0.0\n"),
            p,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("fisheye"), "{e}");
        let e = SequenceInfo::parse(
            "width = 4\nheight = 4\nfps = 0.0\npixel_format = \"gray8\"\n",
            p,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("fps"), "{e}");
        // A frame size nothing could allocate is refused from the header, by its numbers.
        let e = SequenceInfo::parse(
            "width = 100000\nheight = 4\nfps = 30.0\npixel_format = \"gray8\"\n",
            p,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("100000x4") && e.contains("16384"), "{e}");
    }

    #[test]
    fn frame_file_names() {
        assert!(is_frame_file("000000.pgm") && is_frame_file("12.yuv"));
        assert!(!is_frame_file(".pgm") && !is_frame_file("notes.txt") && !is_frame_file("a1.png"));
        assert_eq!(frame_name(42, "pgm"), "000042.pgm");
    }
}
