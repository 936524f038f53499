//! Camera modes beyond the feature table (issue 15 point 5): the region of interest (IIDC
//! Format7, GenICam `OffsetX/Y` + `Width/Height`) with the bounds and unit steps the sensor
//! imposes, and the trigger (free-run, external line, software) with its source.
//!
//! The types here are what every front-end parses into and every backend speaks; the checks
//! live here too, so the CLI, console and scripts report the same bound in the same words.

use std::fmt;

use crate::imaging::frame::Frame;

use super::error::{CameraError, Operation};
use super::traits::VideoMode;

/// A window on the sensor, in pixels of the current video mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Roi {
    pub x: u32,
    pub y: u32,
    pub width: u32,
    pub height: u32,
}

impl Roi {
    /// The whole of a `width` x `height` mode.
    pub fn full(width: u32, height: u32) -> Self {
        Roi {
            x: 0,
            y: 0,
            width,
            height,
        }
    }

    /// Parses `WxH+X+Y` (the X geometry form operators know), or `WxH` for a window at the
    /// origin.
    pub fn parse(text: &str) -> Result<Roi, String> {
        let t = text.trim();
        let bad = || format!("`{text}`: expected a region WxH+X+Y, e.g. 640x480+192+144");
        let (size, offset) = match t.find('+') {
            Some(i) => (&t[..i], Some(&t[i + 1..])),
            None => (t, None),
        };
        let (w, h) = size.split_once(['x', 'X']).ok_or_else(bad)?;
        let num = |s: &str| s.trim().parse::<u32>().map_err(|_| bad());
        let (width, height) = (num(w)?, num(h)?);
        let (x, y) = match offset {
            Some(o) => {
                let (x, y) = o.split_once('+').ok_or_else(bad)?;
                (num(x)?, num(y)?)
            }
            None => (0, 0),
        };
        Ok(Roi {
            x,
            y,
            width,
            height,
        })
    }
}

impl fmt::Display for Roi {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}x{}+{}+{}", self.width, self.height, self.x, self.y)
    }
}

/// What regions a camera accepts: sizes up to the sensor, in unit steps (Format7's unit size
/// and unit position; Bayer sensors need even steps to keep the colour pattern).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RoiLimits {
    pub max_width: u32,
    pub max_height: u32,
    pub min_width: u32,
    pub min_height: u32,
    /// Width and height must be multiples of these.
    pub width_step: u32,
    pub height_step: u32,
    /// Offsets must be multiples of these.
    pub x_step: u32,
    pub y_step: u32,
}

impl RoiLimits {
    /// Checks a region against the bounds; the error names the bound it breaks.
    pub fn check(&self, device: &str, roi: &Roi) -> Result<(), CameraError> {
        let fail = |what: String| {
            Err(CameraError::device(
                device,
                Operation::SetMode,
                format!("region {roi}: {what}"),
            ))
        };
        let step = |v: u32, s: u32| s <= 1 || v.is_multiple_of(s);
        if roi.width < self.min_width || roi.width > self.max_width {
            return fail(format!(
                "width {} outside {}..{}",
                roi.width, self.min_width, self.max_width
            ));
        }
        if roi.height < self.min_height || roi.height > self.max_height {
            return fail(format!(
                "height {} outside {}..{}",
                roi.height, self.min_height, self.max_height
            ));
        }
        if !step(roi.width, self.width_step) || !step(roi.height, self.height_step) {
            return fail(format!(
                "size must be a multiple of {}x{}",
                self.width_step, self.height_step
            ));
        }
        if !step(roi.x, self.x_step) || !step(roi.y, self.y_step) {
            return fail(format!(
                "offset must be a multiple of {}+{}",
                self.x_step, self.y_step
            ));
        }
        if roi.x as u64 + roi.width as u64 > self.max_width as u64 {
            return fail(format!(
                "x offset {} + width {} exceeds the sensor width {}",
                roi.x, roi.width, self.max_width
            ));
        }
        if roi.y as u64 + roi.height as u64 > self.max_height as u64 {
            return fail(format!(
                "y offset {} + height {} exceeds the sensor height {}",
                roi.y, roi.height, self.max_height
            ));
        }
        Ok(())
    }
}

impl fmt::Display for RoiLimits {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}x{} to {}x{}, size step {}x{}, offset step {}+{}",
            self.min_width,
            self.min_height,
            self.max_width,
            self.max_height,
            self.width_step,
            self.height_step,
            self.x_step,
            self.y_step
        )
    }
}

/// When the camera exposes a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TriggerMode {
    /// At its frame rate, by itself.
    FreeRun,
    /// On an edge at the trigger source (a hardware line).
    External,
    /// On a host command ([`super::CameraHandle::fire_trigger`]).
    Software,
}

impl TriggerMode {
    pub const ALL: [TriggerMode; 3] = [
        TriggerMode::FreeRun,
        TriggerMode::External,
        TriggerMode::Software,
    ];

    pub fn name(self) -> &'static str {
        match self {
            TriggerMode::FreeRun => "free-run",
            TriggerMode::External => "external",
            TriggerMode::Software => "software",
        }
    }

    /// Raw value of the `trigger` feature the mock reports for this mode (the feature table's
    /// view of the trigger: 0 off, 1 external, 2 software).
    pub fn raw(self) -> u32 {
        match self {
            TriggerMode::FreeRun => 0,
            TriggerMode::External => 1,
            TriggerMode::Software => 2,
        }
    }

    pub fn from_raw(raw: u32) -> Option<TriggerMode> {
        TriggerMode::ALL.into_iter().find(|m| m.raw() == raw)
    }

    pub fn parse(text: &str) -> Result<TriggerMode, String> {
        match text.trim().to_ascii_lowercase().replace('_', "-").as_str() {
            "free-run" | "freerun" | "free" | "off" => Ok(TriggerMode::FreeRun),
            "external" | "ext" | "hardware" | "line" => Ok(TriggerMode::External),
            "software" | "soft" | "sw" => Ok(TriggerMode::Software),
            _ => Err(format!(
                "unknown trigger mode `{text}` (one of free-run, external, software)"
            )),
        }
    }
}

impl fmt::Display for TriggerMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Where an external trigger comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TriggerSource {
    /// Hardware input line N (IIDC sources 0-3, GenICam `LineN`).
    Line(u8),
    /// The host command (GenICam `Software`, IIDC `SOFTWARE`).
    Software,
}

impl TriggerSource {
    pub fn parse(text: &str) -> Result<TriggerSource, String> {
        let t = text.trim().to_ascii_lowercase();
        if t == "software" || t == "soft" {
            return Ok(TriggerSource::Software);
        }
        t.strip_prefix("line")
            .and_then(|n| n.parse::<u8>().ok())
            .map(TriggerSource::Line)
            .ok_or_else(|| format!("unknown trigger source `{text}` (line0..line3 or software)"))
    }
}

impl fmt::Display for TriggerSource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TriggerSource::Line(n) => write!(f, "line{n}"),
            TriggerSource::Software => f.write_str("software"),
        }
    }
}

/// The trigger a camera is set to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TriggerSetting {
    pub mode: TriggerMode,
    pub source: TriggerSource,
}

impl TriggerSetting {
    pub const FREE_RUN: TriggerSetting = TriggerSetting {
        mode: TriggerMode::FreeRun,
        source: TriggerSource::Line(0),
    };
}

impl fmt::Display for TriggerSetting {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.mode {
            TriggerMode::External => write!(f, "external from {}", self.source),
            m => f.write_str(m.name()),
        }
    }
}

/// What trigger settings a camera offers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TriggerCaps {
    pub modes: Vec<TriggerMode>,
    pub sources: Vec<TriggerSource>,
}

impl TriggerCaps {
    /// Checks a setting against the offer; the error lists what is offered.
    pub fn check(&self, device: &str, setting: &TriggerSetting) -> Result<(), CameraError> {
        if !self.modes.contains(&setting.mode) {
            let names: Vec<&str> = self.modes.iter().map(|m| m.name()).collect();
            return Err(CameraError::not_supported(
                device,
                format!(
                    "trigger mode {} (offered: {})",
                    setting.mode,
                    names.join(", ")
                ),
            ));
        }
        if setting.mode == TriggerMode::External && !self.sources.contains(&setting.source) {
            let names: Vec<String> = self.sources.iter().map(|s| s.to_string()).collect();
            return Err(CameraError::not_supported(
                device,
                format!(
                    "trigger source {} (offered: {})",
                    setting.source,
                    names.join(", ")
                ),
            ));
        }
        Ok(())
    }
}

/// A camera's modes, region and trigger at one moment.
#[derive(Debug, Clone, PartialEq)]
pub struct ModeState {
    pub modes: Vec<VideoMode>,
    /// The mode in use, at the size frames arrive (after the region).
    pub current: VideoMode,
    pub roi: Roi,
    pub roi_limits: Option<RoiLimits>,
    pub trigger: TriggerSetting,
    pub trigger_caps: TriggerCaps,
}

impl ModeState {
    /// The index in `modes` of the mode in use: the one the region lies in (its bounds are the
    /// mode's size), else the one of the delivered size.
    pub fn current_index(&self) -> Option<usize> {
        let fits = |m: &VideoMode| m.format == self.current.format;
        self.roi_limits
            .and_then(|l| {
                self.modes
                    .iter()
                    .position(|m| fits(m) && m.width == l.max_width && m.height == l.max_height)
            })
            .or_else(|| {
                self.modes.iter().position(|m| {
                    fits(m) && m.width == self.current.width && m.height == self.current.height
                })
            })
    }

    /// The lines `camera modes` prints and the console overlay shows: one per mode (`*` marks
    /// the one in use, `>` a row picked by `selected`), then region and trigger.
    pub fn lines(&self, selected: Option<usize>) -> Vec<String> {
        let current = self.current_index();
        let mut out = Vec::new();
        for (i, m) in self.modes.iter().enumerate() {
            let mark = if Some(i) == current { '*' } else { ' ' };
            let cursor = if Some(i) == selected { '>' } else { ' ' };
            out.push(format!("{cursor}{mark} {i:>2}  {m}"));
        }
        let fps = self
            .current
            .frame_rates
            .first()
            .map(|r| format!(" at {r} fps"))
            .unwrap_or_default();
        out.push(format!(
            "frames  {}x{} {}{fps}",
            self.current.width, self.current.height, self.current.format
        ));
        match &self.roi_limits {
            Some(l) => {
                out.push(format!("roi     {}", self.roi));
                out.push(format!("bounds  {l}"));
            }
            None => out.push("roi     none (no ROI/Format7 control)".to_string()),
        }
        out.push(format!("trigger {}", self.trigger));
        let modes: Vec<&str> = self.trigger_caps.modes.iter().map(|m| m.name()).collect();
        let sources: Vec<String> = self
            .trigger_caps
            .sources
            .iter()
            .map(|s| s.to_string())
            .collect();
        out.push(format!(
            "offers  {}{}",
            modes.join(", "),
            if sources.is_empty() {
                String::new()
            } else {
                format!("; sources {}", sources.join(", "))
            }
        ));
        out
    }
}

/// Cuts `roi` out of a frame, keeping its format (Bayer and I420 need even offsets, which
/// [`RoiLimits`] of such cameras enforce). `None` when the region does not fit the frame.
pub fn crop(frame: &Frame, roi: &Roi) -> Option<Frame> {
    use crate::imaging::frame::PixelFormat;
    if roi.width == 0
        || roi.height == 0
        || roi.x + roi.width > frame.width
        || roi.y + roi.height > frame.height
    {
        return None;
    }
    let (fw, rw) = (frame.width as usize, roi.width as usize);
    let (x, y, h) = (roi.x as usize, roi.y as usize, roi.height as usize);
    let plane = |data: &[u8], stride: usize, bpp: usize, x: usize, y: usize, w: usize, h: usize| {
        let mut out = Vec::with_capacity(w * h * bpp);
        for row in y..y + h {
            let start = (row * stride + x) * bpp;
            out.extend_from_slice(&data[start..start + w * bpp]);
        }
        out
    };
    let data = match frame.format {
        PixelFormat::Bayer8(_) | PixelFormat::Gray8 => plane(&frame.data, fw, 1, x, y, rw, h),
        PixelFormat::Rgb8 => plane(&frame.data, fw, 3, x, y, rw, h),
        PixelFormat::Yuv420p => {
            if x % 2 != 0 || y % 2 != 0 {
                return None;
            }
            let fh = frame.height as usize;
            let (cw, ch) = (fw.div_ceil(2), fh.div_ceil(2));
            let (ow, oh) = (rw.div_ceil(2), h.div_ceil(2));
            let luma = &frame.data[..fw * fh];
            let u = &frame.data[fw * fh..fw * fh + cw * ch];
            let v = &frame.data[fw * fh + cw * ch..];
            let mut out = plane(luma, fw, 1, x, y, rw, h);
            out.extend(plane(u, cw, 1, x / 2, y / 2, ow, oh));
            out.extend(plane(v, cw, 1, x / 2, y / 2, ow, oh));
            out
        }
    };
    Frame::new(frame.format, roi.width, roi.height, data)
        .ok()
        .map(|f| f.with_meta(frame.sequence, frame.timestamp))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imaging::frame::{BayerPattern, PixelFormat};

    #[test]
    fn roi_parses_and_prints_the_geometry_form() {
        let r = Roi::parse("640x480+192+144").unwrap();
        assert_eq!(
            r,
            Roi {
                x: 192,
                y: 144,
                width: 640,
                height: 480
            }
        );
        assert_eq!(r.to_string(), "640x480+192+144");
        assert_eq!(Roi::parse("64X32").unwrap(), Roi::full(64, 32));
        for bad in [
            "",
            "640",
            "640x",
            "x480",
            "640x480+1",
            "-1x2",
            "640x480+a+b",
        ] {
            assert!(Roi::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn limits_name_the_bound_broken() {
        let l = RoiLimits {
            max_width: 1024,
            max_height: 768,
            min_width: 16,
            min_height: 16,
            width_step: 8,
            height_step: 2,
            x_step: 2,
            y_step: 2,
        };
        assert!(l
            .check("cam", &Roi::parse("640x480+192+144").unwrap())
            .is_ok());
        let msg = |r: &str| {
            l.check("cam", &Roi::parse(r).unwrap())
                .unwrap_err()
                .to_string()
        };
        assert!(msg("2048x480+0+0").contains("width 2048 outside 16..1024"));
        assert!(msg("644x480+0+0").contains("multiple of 8x2"));
        assert!(msg("640x480+1+0").contains("multiple of 2+2"));
        assert!(msg("640x480+400+0").contains("exceeds the sensor width 1024"));
        assert!(msg("640x480+0+300").contains("exceeds the sensor height 768"));
    }

    #[test]
    fn crop_keeps_format_and_pixels() {
        let (w, h) = (8u32, 6u32);
        let bayer: Vec<u8> = (0..w * h).map(|i| i as u8).collect();
        let f = Frame::new(PixelFormat::Bayer8(BayerPattern::Rggb), w, h, bayer).unwrap();
        let c = crop(&f, &Roi::parse("4x2+2+2").unwrap()).unwrap();
        assert_eq!((c.width, c.height), (4, 2));
        assert_eq!(c.data, vec![18, 19, 20, 21, 26, 27, 28, 29]);
        assert!(crop(&f, &Roi::parse("8x6+2+0").unwrap()).is_none());
        let yuv = vec![7u8; PixelFormat::Yuv420p.buffer_len(w, h)];
        let f = Frame::new(PixelFormat::Yuv420p, w, h, yuv).unwrap();
        let c = crop(&f, &Roi::parse("4x4+2+2").unwrap()).unwrap();
        assert_eq!(c.data.len(), PixelFormat::Yuv420p.buffer_len(4, 4));
        assert!(crop(&f, &Roi::parse("4x4+1+2").unwrap()).is_none());
    }

    #[test]
    fn trigger_names_round_trip() {
        for m in TriggerMode::ALL {
            assert_eq!(TriggerMode::parse(m.name()).unwrap(), m);
            assert_eq!(TriggerMode::from_raw(m.raw()), Some(m));
        }
        assert_eq!(
            TriggerSource::parse("line2").unwrap(),
            TriggerSource::Line(2)
        );
        assert!(TriggerMode::parse("sometimes")
            .unwrap_err()
            .contains("free-run, external, software"));
    }
}
