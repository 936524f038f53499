//! The `[light]` table of a device configuration file (`configs/devices/*.toml`).
//!
//! Only `[light]` is read from the document, so other tables (`[camera]`...) may sit beside it;
//! unknown keys inside `[light]` are refused with the file and line.

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::Deserialize;

use super::{LightError, SegmentMap};

/// Port name that means "the simulated controller".
pub const MOCK_PORT: &str = "mock";

/// Longest wait for one reply that a `[light]` table may ask for (`timeout_ms`): a controller
/// answers in milliseconds; anything near this is a typo, and a request waits
/// `timeout x (retries + 1)` at worst before the operator hears it failed.
pub const MAX_TIMEOUT_MS: u64 = 5_000;
/// Most resends of one request a `[light]` table may ask for (`retries`); with
/// [`MAX_TIMEOUT_MS`] a silent controller is reported within 55 s at worst.
pub const MAX_RETRIES: u32 = 10;

/// How to reach the LED controller and which channel drives which segment.
#[derive(Debug, Clone)]
pub struct LightConfig {
    /// Serial device (`/dev/ttyUSB0`) or [`MOCK_PORT`].
    pub port: String,
    pub baud: u32,
    /// Bus address of the controller.
    pub address: u8,
    /// Wait for one reply.
    pub timeout: Duration,
    /// Resends of a request whose reply is missing or corrupt.
    pub retries: u32,
    pub segments: SegmentMap,
    /// First sequence number; random by default so that a restarted host does not collide with the
    /// device's remembered last request.
    pub first_seq: u8,
}

impl Default for LightConfig {
    fn default() -> Self {
        LightConfig {
            port: MOCK_PORT.to_string(),
            baud: 115_200,
            address: 0,
            timeout: Duration::from_millis(100),
            retries: 3,
            segments: SegmentMap::default(),
            first_seq: rand::random(),
        }
    }
}

#[derive(Deserialize)]
struct Document {
    light: Option<toml::Spanned<LightTable>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LightTable {
    port: Option<String>,
    baud: Option<u32>,
    address: Option<u8>,
    timeout_ms: Option<toml::Spanned<u64>>,
    retries: Option<toml::Spanned<u32>>,
    /// Channels on the controller; defaults to one past the highest mapped channel.
    channels: Option<u8>,
    segments: Option<toml::Spanned<SegmentTable>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SegmentTable {
    north: u8,
    east: u8,
    south: u8,
    west: u8,
    ring: u8,
}

fn line_of(text: &str, offset: usize) -> usize {
    text.get(..offset)
        .map_or(0, |t| t.bytes().filter(|&b| b == b'\n').count() + 1)
}

impl LightConfig {
    /// Reads the `[light]` table of `path`.
    pub fn from_file(path: &Path) -> Result<LightConfig, LightError> {
        let text = std::fs::read_to_string(path).map_err(|e| LightError::Config {
            file: path.to_path_buf(),
            line: 0,
            message: format!("cannot read: {e}"),
        })?;
        Self::from_toml(&text, path)
    }

    /// Parses the `[light]` table of a TOML document; `file` names it in errors.
    pub fn from_toml(text: &str, file: &Path) -> Result<LightConfig, LightError> {
        let err = |line: usize, message: String| LightError::Config {
            file: PathBuf::from(file),
            line,
            message,
        };
        let doc: Document = toml::from_str(text).map_err(|e| {
            let line = e.span().map_or(0, |s| line_of(text, s.start));
            err(line, e.message().to_string())
        })?;
        let Some(table) = doc.light else {
            return Err(err(0, "no [light] table".into()));
        };
        let table_line = line_of(text, table.span().start);
        let t = table.into_inner();
        let mut c = LightConfig::default();
        if let Some(p) = t.port {
            c.port = p;
        }
        if let Some(b) = t.baud {
            if b == 0 {
                return Err(err(table_line, "baud must be positive".into()));
            }
            c.baud = b;
        }
        c.address = t.address.unwrap_or(0);
        if let Some(ms) = t.timeout_ms {
            let line = line_of(text, ms.span().start);
            let ms = ms.into_inner();
            if ms == 0 || ms > MAX_TIMEOUT_MS {
                return Err(err(
                    line,
                    format!("[light] timeout_ms = {ms}: expected 1 to {MAX_TIMEOUT_MS} (ms)"),
                ));
            }
            c.timeout = Duration::from_millis(ms);
        }
        if let Some(r) = t.retries {
            let line = line_of(text, r.span().start);
            let r = r.into_inner();
            if r > MAX_RETRIES {
                return Err(err(
                    line,
                    format!("[light] retries = {r}: expected at most {MAX_RETRIES}"),
                ));
            }
            c.retries = r;
        }
        if let Some(seg) = t.segments {
            let line = line_of(text, seg.span().start);
            let s = seg.into_inner();
            let map = [s.north, s.east, s.south, s.west, s.ring];
            let channels = t
                .channels
                .unwrap_or_else(|| map.iter().max().map_or(1, |m| m + 1));
            c.segments = SegmentMap::new(map, channels).map_err(|e| err(line, e.to_string()))?;
        } else if let Some(n) = t.channels {
            c.segments = SegmentMap::new(SegmentMap::default().channel_array(), n)
                .map_err(|e| err(table_line, e.to_string()))?;
        }
        Ok(c)
    }

    /// Whether the port names the simulated controller.
    pub fn is_mock(&self) -> bool {
        self.port == MOCK_PORT
    }
}

impl SegmentMap {
    fn channel_array(&self) -> [u8; 5] {
        super::Segment::ALL.map(|s| self.channel(s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::device::light::Segment;

    #[test]
    fn other_tables_are_ignored_and_segments_mapped() {
        let text = "[camera]\nbackend = \"mock\"\n\n[light]\nport = \"/dev/ttyUSB0\"\nbaud = 9600\n\
                    timeout_ms = 50\nretries = 5\n[light.segments]\nnorth = 3\neast = 2\nsouth = 1\nwest = 0\nring = 4\n";
        let c = LightConfig::from_toml(text, Path::new("x.toml")).unwrap();
        assert_eq!(c.port, "/dev/ttyUSB0");
        assert_eq!(c.baud, 9600);
        assert_eq!(c.timeout, Duration::from_millis(50));
        assert_eq!(c.retries, 5);
        assert_eq!(c.segments.channel(Segment::North), 3);
        assert_eq!(c.segments.channels(), 5);
    }

    #[test]
    fn unknown_key_in_light_names_file_and_line() {
        let text = "[camera]\nwhatever = 1\n[light]\nport = \"mock\"\nbaudrate = 9600\n";
        let e = LightConfig::from_toml(text, Path::new("dev.toml")).unwrap_err();
        let LightError::Config {
            line, ref message, ..
        } = e
        else {
            panic!("{e}")
        };
        assert_eq!(line, 5, "{message}");
        assert!(e.to_string().starts_with("dev.toml:5:"), "{e}");
        assert!(message.contains("baudrate"), "{message}");
    }

    #[test]
    fn shared_channel_is_refused_with_the_segments_line() {
        let text =
            "[light]\n[light.segments]\nnorth = 0\neast = 0\nsouth = 1\nwest = 2\nring = 3\n";
        let e = LightConfig::from_toml(text, Path::new("d.toml")).unwrap_err();
        assert!(e.to_string().starts_with("d.toml:2:"), "{e}");
    }

    #[test]
    fn retries_and_timeout_are_bounded_naming_file_table_key_value_and_bound() {
        // Issue 13: these two against a silent controller waited for years.
        let text = "[light]\nport = \"mock\"\nretries = 4000000000\n";
        let e = LightConfig::from_toml(text, Path::new("dev.toml")).unwrap_err();
        assert_eq!(
            e.to_string(),
            "dev.toml:3: [light] retries = 4000000000: expected at most 10"
        );
        let text = "[light]\nport = \"mock\"\n\ntimeout_ms = 3600000\n";
        let e = LightConfig::from_toml(text, Path::new("dev.toml")).unwrap_err();
        assert_eq!(
            e.to_string(),
            "dev.toml:4: [light] timeout_ms = 3600000: expected 1 to 5000 (ms)"
        );
        let text = "[light]\ntimeout_ms = 0\n";
        assert!(LightConfig::from_toml(text, Path::new("d.toml")).is_err());
        // The bounds themselves are accepted.
        let text = format!("[light]\ntimeout_ms = {MAX_TIMEOUT_MS}\nretries = {MAX_RETRIES}\n");
        let c = LightConfig::from_toml(&text, Path::new("d.toml")).unwrap();
        assert_eq!(c.timeout, Duration::from_millis(MAX_TIMEOUT_MS));
        assert_eq!(c.retries, MAX_RETRIES);
    }

    #[test]
    fn shipped_mock_config_parses() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/devices/mock.toml");
        let c = LightConfig::from_file(&path).unwrap();
        assert!(c.is_mock());
        assert_eq!(c.segments, SegmentMap::default());
    }
}
