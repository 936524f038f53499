//! The camera frame: pixel format, size, sequence number, capture time and the raw bytes.

use std::time::Duration;

use super::ImagingError;

/// Colour-filter-array layout of a raw Bayer sensor, named by the 2x2 block at the top-left
/// pixel read row by row: `Rggb` means (0,0)=R, (1,0)=G, (0,1)=G, (1,1)=B.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BayerPattern {
    Rggb,
    Grbg,
    Gbrg,
    Bggr,
}

/// Colour channel of one Bayer site.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BayerChannel {
    Red,
    Green,
    Blue,
}

/// Index of a channel in an RGB triple (0 red, 1 green, 2 blue).
#[inline]
pub fn channel_index(c: BayerChannel) -> usize {
    match c {
        BayerChannel::Red => 0,
        BayerChannel::Green => 1,
        BayerChannel::Blue => 2,
    }
}

impl BayerPattern {
    pub const ALL: [BayerPattern; 4] = [
        BayerPattern::Rggb,
        BayerPattern::Grbg,
        BayerPattern::Gbrg,
        BayerPattern::Bggr,
    ];

    /// Channel of the pixel at (x, y).
    #[inline]
    pub fn channel_at(self, x: u32, y: u32) -> BayerChannel {
        let site = ((y & 1) << 1 | (x & 1)) as usize;
        self.sites()[site]
    }

    /// Channels of the 2x2 block in the order (0,0), (1,0), (0,1), (1,1).
    pub fn sites(self) -> [BayerChannel; 4] {
        use BayerChannel::*;
        match self {
            BayerPattern::Rggb => [Red, Green, Green, Blue],
            BayerPattern::Grbg => [Green, Red, Blue, Green],
            BayerPattern::Gbrg => [Green, Blue, Red, Green],
            BayerPattern::Bggr => [Blue, Green, Green, Red],
        }
    }
}

/// Pixel layout of a frame's bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PixelFormat {
    /// Raw 8-bit Bayer mosaic, one byte a pixel.
    Bayer8(BayerPattern),
    /// 8-bit gray, one byte a pixel.
    Gray8,
    /// Packed 8-bit RGB, three bytes a pixel.
    Rgb8,
    /// Planar I420: full-size Y plane, then quarter-size U and V planes (BT.601).
    Yuv420p,
}

impl PixelFormat {
    /// Name used in `sequence.toml` and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            PixelFormat::Bayer8(BayerPattern::Rggb) => "bayer_rggb8",
            PixelFormat::Bayer8(BayerPattern::Grbg) => "bayer_grbg8",
            PixelFormat::Bayer8(BayerPattern::Gbrg) => "bayer_gbrg8",
            PixelFormat::Bayer8(BayerPattern::Bggr) => "bayer_bggr8",
            PixelFormat::Gray8 => "gray8",
            PixelFormat::Rgb8 => "rgb8",
            PixelFormat::Yuv420p => "yuv420p",
        }
    }

    /// Parses a name as written by [`PixelFormat::name`].
    pub fn from_name(name: &str) -> Result<Self, ImagingError> {
        Ok(match name {
            "bayer_rggb8" => PixelFormat::Bayer8(BayerPattern::Rggb),
            "bayer_grbg8" => PixelFormat::Bayer8(BayerPattern::Grbg),
            "bayer_gbrg8" => PixelFormat::Bayer8(BayerPattern::Gbrg),
            "bayer_bggr8" => PixelFormat::Bayer8(BayerPattern::Bggr),
            "gray8" => PixelFormat::Gray8,
            "rgb8" => PixelFormat::Rgb8,
            "yuv420p" => PixelFormat::Yuv420p,
            other => {
                return Err(ImagingError::UnknownFormat {
                    name: other.to_string(),
                })
            }
        })
    }

    /// Bytes a frame of this format and size occupies.
    pub fn buffer_len(self, width: u32, height: u32) -> usize {
        let (w, h) = (width as usize, height as usize);
        match self {
            PixelFormat::Bayer8(_) | PixelFormat::Gray8 => w * h,
            PixelFormat::Rgb8 => 3 * w * h,
            PixelFormat::Yuv420p => w * h + 2 * (w.div_ceil(2) * h.div_ceil(2)),
        }
    }
}

impl std::fmt::Display for PixelFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for PixelFormat {
    type Err = ImagingError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        PixelFormat::from_name(s)
    }
}

/// One captured image with its stream metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub format: PixelFormat,
    pub width: u32,
    pub height: u32,
    /// Sequence number assigned by the camera or driver; gaps mean dropped frames.
    pub sequence: u64,
    /// Capture time since the stream started.
    pub timestamp: Duration,
    pub data: Vec<u8>,
}

impl Frame {
    /// Wraps a buffer, checking that its length matches the format and size.
    pub fn new(
        format: PixelFormat,
        width: u32,
        height: u32,
        data: Vec<u8>,
    ) -> Result<Self, ImagingError> {
        if width == 0 || height == 0 {
            return Err(ImagingError::EmptyFrame { width, height });
        }
        let expected = format.buffer_len(width, height);
        if data.len() != expected {
            return Err(ImagingError::BufferSize {
                format,
                width,
                height,
                expected,
                actual: data.len(),
            });
        }
        Ok(Frame {
            format,
            width,
            height,
            sequence: 0,
            timestamp: Duration::ZERO,
            data,
        })
    }

    /// Sets sequence number and timestamp (builder style).
    pub fn with_meta(mut self, sequence: u64, timestamp: Duration) -> Self {
        self.sequence = sequence;
        self.timestamp = timestamp;
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn format_names_round_trip() {
        for f in [
            PixelFormat::Bayer8(BayerPattern::Rggb),
            PixelFormat::Bayer8(BayerPattern::Grbg),
            PixelFormat::Bayer8(BayerPattern::Gbrg),
            PixelFormat::Bayer8(BayerPattern::Bggr),
            PixelFormat::Gray8,
            PixelFormat::Rgb8,
            PixelFormat::Yuv420p,
        ] {
            assert_eq!(PixelFormat::from_name(f.name()).unwrap(), f);
        }
        assert!(PixelFormat::from_name("bayer_xyz8").is_err());
    }

    #[test]
    fn buffer_sizes() {
        assert_eq!(PixelFormat::Yuv420p.buffer_len(320, 240), 320 * 240 * 3 / 2);
        assert_eq!(PixelFormat::Rgb8.buffer_len(4, 2), 24);
        let err = Frame::new(PixelFormat::Gray8, 4, 4, vec![0; 15]).unwrap_err();
        assert!(err.to_string().contains("expected 16"), "{err}");
    }

    #[test]
    fn bayer_sites() {
        assert_eq!(BayerPattern::Rggb.channel_at(0, 0), BayerChannel::Red);
        assert_eq!(BayerPattern::Rggb.channel_at(1, 1), BayerChannel::Blue);
        assert_eq!(BayerPattern::Grbg.channel_at(1, 0), BayerChannel::Red);
        assert_eq!(BayerPattern::Gbrg.channel_at(0, 1), BayerChannel::Red);
        assert_eq!(BayerPattern::Bggr.channel_at(1, 1), BayerChannel::Red);
        assert_eq!(BayerPattern::Bggr.channel_at(2, 2), BayerChannel::Blue);
    }
}
