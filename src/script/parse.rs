//! The script language's parser: one step per line, words separated by blanks, `#` comments,
//! double quotes around words with blanks. Every error names the file, line and column of the word
//! at fault. A whole file is parsed before any step runs, so a bad script changes nothing.

use std::path::{Path, PathBuf};

use crate::device::camera::units::is_unit_word;
use crate::device::camera::{Feature, TypedValue};
use crate::device::light::Segment;
pub use crate::scanner::rig::MockSheet;

/// A script file that failed to parse.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}:{line}:{column}: {message}", path.display())]
pub struct ParseError {
    pub path: PathBuf,
    /// 1-based.
    pub line: usize,
    /// 1-based, in characters.
    pub column: usize,
    pub message: String,
}

/// A parsed script.
#[derive(Debug, Clone, PartialEq)]
pub struct Script {
    pub path: PathBuf,
    pub steps: Vec<Step>,
}

/// One line of a script.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    pub line: usize,
    /// The line as written, without its comment.
    pub text: String,
    pub command: Command,
}

/// A comparison of a measured number.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Compare {
    Between(f64, f64),
    Below(f64),
    Above(f64),
    AtMost(f64),
    AtLeast(f64),
    Equals(f64),
}

impl Compare {
    pub fn holds(&self, v: f64) -> bool {
        match *self {
            Compare::Between(a, b) => v >= a && v <= b,
            Compare::Below(a) => v < a,
            Compare::Above(a) => v > a,
            Compare::AtMost(a) => v <= a,
            Compare::AtLeast(a) => v >= a,
            Compare::Equals(a) => (v - a).abs() <= 1e-9 * a.abs().max(1.0),
        }
    }
}

impl std::fmt::Display for Compare {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Compare::Between(a, b) => write!(f, "between {a} and {b}"),
            Compare::Below(a) => write!(f, "below {a}"),
            Compare::Above(a) => write!(f, "above {a}"),
            Compare::AtMost(a) => write!(f, "at most {a}"),
            Compare::AtLeast(a) => write!(f, "at least {a}"),
            Compare::Equals(a) => write!(f, "equal to {a}"),
        }
    }
}

/// What to connect to.
#[derive(Debug, Clone, PartialEq)]
pub enum ConnectTarget {
    /// The simulated scanner: camera model (`fo323c`, `webcam`), seed, white target, the page
    /// or (with `sheet` [`MockSheet::Relief`]) the relief sheet.
    Mock {
        model: String,
        seed: u64,
        white: bool,
        sheet: MockSheet,
    },
    /// A device configuration file (`configs/devices/*.toml`).
    Config(PathBuf),
}

impl Default for ConnectTarget {
    fn default() -> Self {
        ConnectTarget::Mock {
            model: "webcam".into(),
            seed: 1,
            white: false,
            sheet: MockSheet::Document,
        }
    }
}

/// Histogram channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    Red,
    Green,
    Blue,
}

/// Histogram statistic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HistStat {
    Mean,
    Std,
    Min,
    Max,
    /// Fraction of pixels at 255.
    Saturated,
    /// Fraction of pixels at 250 or above.
    NearSaturated,
}

/// Counters a script can check.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Counter {
    /// Frames the runner received.
    Frames,
    /// Frames the engine processed in the scan.
    Processed,
    /// Frames the engine lost the track on.
    Lost,
    /// Frames the camera or bus lost (sequence gaps).
    Dropped,
    /// Frames discarded as corrupt.
    Corrupt,
    /// Frames the pipeline or engine refused.
    Rejected,
    /// Frames dropped because the engine fell behind.
    QueueDropped,
    /// Most frames ever waiting for the engine.
    QueuePeak,
    /// Camera reconnects.
    Reconnects,
    /// Light controller retries.
    LightRetries,
    /// Checkpoints written in the scan.
    Checkpoints,
}

/// Mosaic measure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MosaicMeasure {
    /// Covered pixels.
    Coverage,
    Width,
    Height,
    Tiles,
}

/// Pose error figure against the simulator's truth.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseErrorKind {
    Rms,
    Max,
    Final,
}

/// Tracking state words.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrackingWord {
    Ok,
    Weak,
    Lost,
    /// Ok or weak.
    Tracked,
}

/// A condition on measurements.
#[derive(Debug, Clone, PartialEq)]
pub enum Expectation {
    Histogram(Channel, HistStat, Compare),
    /// A camera feature read back: raw with `raw`, else in its display unit (ms for the
    /// shutter, as `set camera` takes it).
    Feature {
        feature: Feature,
        raw: bool,
        compare: Compare,
    },
    CameraConnected(bool),
    /// A segment's level as the controller reports it.
    LightLevel(Segment, Compare),
    /// Whether the host knows every level the lights are at.
    LightKnown(bool),
    Tracking(TrackingWord),
    Counter(Counter, Compare),
    Mosaic(MosaicMeasure, Compare),
    PoseError(PoseErrorKind, Compare),
    /// A figure of the last white calibration.
    Calibration(CalibrationMeasure, Compare),
    /// A figure of the last frame.
    Frame(FrameMeasure, Compare),
    /// The last frame's size (after a video mode or region change).
    FrameSize(u32, u32),
    /// The last re-acquisition registered against the mosaic (with inliers).
    Reacquired,
}

/// Error classes `expect fail` can ask for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FailKind {
    Any,
    Timeout,
    NotConnected,
    OutOfRange,
    NotSupported,
    Lost,
    Device,
    Config,
}

/// Light settings.
#[derive(Debug, Clone, PartialEq)]
pub enum LightSet {
    One(Segment, u8),
    /// north, east, south, west, ring.
    All([u8; 5]),
    Off,
}

/// Scan control.
#[derive(Debug, Clone, PartialEq)]
pub enum ScanCommand {
    Start {
        session: Option<PathBuf>,
        checkpoint_s: Option<f64>,
    },
    Stop,
    Reset,
    Save(PathBuf),
}

/// Where the simulated scanner goes.
#[derive(Debug, Clone, PartialEq)]
pub enum MoveCommand {
    /// The serpentine raster of the simulator over the frames given.
    Raster {
        frames: usize,
    },
    /// Constant velocity, px and radians per frame.
    Line {
        dx: f64,
        dy: f64,
        dtheta: f64,
    },
    Stationary,
    /// To world pixels relative to the surface centre.
    To {
        x: f64,
        y: f64,
        theta: f64,
    },
    By {
        dx: f64,
        dy: f64,
        dtheta: f64,
    },
}

/// Injected faults.
#[derive(Debug, Clone, PartialEq)]
pub enum Fault {
    CameraDrop(u64),
    CameraCorrupt(u64),
    CameraHang(Feature),
    CameraRelease,
    CameraDisconnect,
    LightSilent,
    LightTalk,
    /// Per-byte corruption probability on both directions.
    LightCorrupt(f64),
    LightClean,
    LightUnplug,
    /// The engine needs `factor` frame periods per frame; the queue holds `queue` frames.
    EngineSlow {
        factor: f64,
        queue: usize,
    },
    EngineNormal,
}

/// Options of `calibrate white`.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrateOptions {
    /// White snapshots for the flat field.
    pub snapshots: u64,
    /// Where the profile is written (a folder or a `.toml` path); `None`: a new folder under
    /// `calibration/` of the run's output folder.
    pub output: Option<PathBuf>,
    /// The operator's fastest hand movement, mm/s (Eq. 22); `None`: the workflow's default.
    pub max_speed_mm_s: Option<f64>,
    /// Ceiling of the 99.9th percentile in the gain step; `None`: the workflow's default.
    pub target: Option<u8>,
    /// Take a dark frame with the lights off before the snapshots.
    pub dark: bool,
}

impl Default for CalibrateOptions {
    fn default() -> Self {
        CalibrateOptions {
            snapshots: 16,
            output: None,
            max_speed_mm_s: None,
            target: None,
            dark: false,
        }
    }
}

/// Figures of the last `calibrate white` step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CalibrationMeasure {
    /// Worst channel's illumination non-uniformity of the flat field, fraction.
    Nonuniformity,
    /// Worst channel's noise left before smoothing, fraction.
    FlatRms,
    /// Red mean / green mean after the white balance.
    WbRed,
    /// Blue mean / green mean after the white balance.
    WbBlue,
    /// Snapshots the flat field used.
    Snapshots,
    /// The gain's raw value.
    Gain,
    /// Light level of the square light (0..steps).
    LightLevel,
    /// Shutter in force, milliseconds.
    ExposureMs,
    /// Eq. 22 bound, milliseconds.
    BoundMs,
}

impl CalibrationMeasure {
    /// The word a script uses.
    pub fn name(self) -> &'static str {
        match self {
            CalibrationMeasure::Nonuniformity => "nonuniformity",
            CalibrationMeasure::FlatRms => "flat_rms",
            CalibrationMeasure::WbRed => "wb_red",
            CalibrationMeasure::WbBlue => "wb_blue",
            CalibrationMeasure::Snapshots => "snapshots",
            CalibrationMeasure::Gain => "gain",
            CalibrationMeasure::LightLevel => "light_level",
            CalibrationMeasure::ExposureMs => "exposure_ms",
            CalibrationMeasure::BoundMs => "bound_ms",
        }
    }

    pub const ALL: [CalibrationMeasure; 9] = [
        CalibrationMeasure::Nonuniformity,
        CalibrationMeasure::FlatRms,
        CalibrationMeasure::WbRed,
        CalibrationMeasure::WbBlue,
        CalibrationMeasure::Snapshots,
        CalibrationMeasure::Gain,
        CalibrationMeasure::LightLevel,
        CalibrationMeasure::ExposureMs,
        CalibrationMeasure::BoundMs,
    ];
}

/// Figures of the last frame (as converted, after any flat field).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameMeasure {
    /// Worst channel's RMS deviation of 16x16 block means from the channel mean, fraction,
    /// a tenth of the frame's width of border skipped: how flat a white target looks.
    Flatness,
    /// Largest minus smallest channel mean, digital numbers.
    ChannelSpread,
    /// The focus figure (contrast-normalised Tenengrad, [`crate::imaging::sharpness`]): the
    /// mean of the nine areas of the focus view, or one area's (`sharpness top_left`).
    Sharpness(Option<usize>),
}

impl FrameMeasure {
    /// The word a script uses.
    pub fn name(self) -> &'static str {
        match self {
            FrameMeasure::Flatness => "flatness",
            FrameMeasure::ChannelSpread => "channel_spread",
            FrameMeasure::Sharpness(None) => "sharpness",
            FrameMeasure::Sharpness(Some(i)) => crate::imaging::sharpness::AREA_NAMES[i],
        }
    }
}

/// One step.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    Connect(ConnectTarget),
    /// A feature to a typed value (`5ms`, `raw:5`, a bare number in the display unit).
    SetCamera {
        feature: Feature,
        value: TypedValue,
    },
    SetLight(LightSet),
    WaitFrames(u64),
    WaitSeconds(f64),
    Grab {
        frames: u64,
        dir: PathBuf,
    },
    Expect(Expectation),
    ExpectFail {
        kind: FailKind,
        step: Box<Command>,
    },
    Calibrate(CalibrateOptions),
    /// `calibrate lens [views N] [to FILE]`.
    CalibrateLens(super::calibrate_lens::LensStep),
    /// `calibrate linearity [level N] [to DIR]`.
    CalibrateLinearity(super::linearity::LinearityStep),
    /// `relief white [level N] [ring] [frames N]`.
    ReliefWhite(super::relief::ReliefWhiteStep),
    /// `relief capture [ring] [level N] [frames N] [to DIR]`.
    ReliefCapture(super::relief::ReliefCaptureStep),
    Scan(ScanCommand),
    Move(MoveCommand),
    Fault(Fault),
    ReconnectCamera,
    Echo(String),
    /// The simulated lens' focus and the head's tilt (`lens focus D [tilt X Y]`, blur radii in
    /// camera pixels; `lens focus 0` is sharp and level).
    Lens(crate::sim::FocusField),
    /// Video mode, region of interest or trigger (`camera mode|roi|trigger ...`).
    CameraMode(super::modes::ModeStep),
}

#[derive(Debug, Clone)]
struct Word {
    text: String,
    column: usize,
}

fn split_words(line: &str) -> Result<Vec<Word>, (usize, String)> {
    let mut words = Vec::new();
    let chars: Vec<char> = line.chars().collect();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        if c.is_whitespace() {
            i += 1;
            continue;
        }
        if c == '#' {
            break;
        }
        let column = i + 1;
        let mut text = String::new();
        if c == '"' {
            i += 1;
            let mut closed = false;
            while i < chars.len() {
                if chars[i] == '"' {
                    closed = true;
                    i += 1;
                    break;
                }
                text.push(chars[i]);
                i += 1;
            }
            if !closed {
                return Err((column, "unterminated quote".into()));
            }
        } else {
            while i < chars.len() && !chars[i].is_whitespace() && chars[i] != '#' {
                text.push(chars[i]);
                i += 1;
            }
        }
        words.push(Word { text, column });
    }
    Ok(words)
}

/// How deeply `expect fail` may nest: `expect fail expect fail STEP` reads sensibly, a longer
/// chain is a mistake, and an unbounded one would overflow the parser's (and the runner's) stack.
pub const MAX_NESTING: usize = 4;

/// Cursor over the words of one line.
struct Line<'a> {
    words: &'a [Word],
    pos: usize,
    end_column: usize,
    /// `expect fail` steps entered so far on this line.
    depth: usize,
}

type PResult<T> = Result<T, (usize, String)>;

impl<'a> Line<'a> {
    fn column(&self) -> usize {
        self.words
            .get(self.pos)
            .map_or(self.end_column, |w| w.column)
    }

    fn peek(&self) -> Option<&'a str> {
        self.words.get(self.pos).map(|w| w.text.as_str())
    }

    fn next(&mut self, what: &str) -> PResult<&'a Word> {
        match self.words.get(self.pos) {
            Some(w) => {
                self.pos += 1;
                Ok(w)
            }
            None => Err((self.end_column, format!("expected {what}"))),
        }
    }

    fn keyword(&mut self, choices: &[&str]) -> PResult<&'a str> {
        let what = format!("one of: {}", choices.join(", "));
        let w = self.next(&what)?;
        if choices.contains(&w.text.as_str()) {
            Ok(w.text.as_str())
        } else {
            Err((w.column, format!("`{}`: expected {what}", w.text)))
        }
    }

    fn accept(&mut self, word: &str) -> bool {
        if self.peek() == Some(word) {
            self.pos += 1;
            true
        } else {
            false
        }
    }

    fn number(&mut self, what: &str) -> PResult<f64> {
        let w = self.next(what)?;
        match w.text.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err((
                w.column,
                format!("`{}`: expected {what} (a number)", w.text),
            )),
        }
    }

    fn count(&mut self, what: &str, max: u64) -> PResult<u64> {
        let w = self.next(what)?;
        match w.text.parse::<u64>() {
            Ok(v) if v <= max => Ok(v),
            Ok(v) => Err((
                w.column,
                format!("{what} {v} is out of range (at most {max})"),
            )),
            Err(_) => Err((
                w.column,
                format!("`{}`: expected {what} (a whole number)", w.text),
            )),
        }
    }

    fn level(&mut self) -> PResult<u8> {
        let w = self.next("a light level")?;
        match w.text.parse::<u8>() {
            Ok(v) => Ok(v),
            Err(_) => Err((
                w.column,
                format!("`{}`: expected a light level (0..=255 on the wire; the controller has 16 steps)", w.text),
            )),
        }
    }

    fn segment(&mut self) -> PResult<Segment> {
        let w = self.next("a light segment")?;
        w.text
            .parse::<Segment>()
            .map_err(|e| (w.column, e.to_string()))
    }

    fn feature(&mut self) -> PResult<Feature> {
        let w = self.next("a camera feature")?;
        Feature::from_name(&w.text).ok_or_else(|| {
            (
                w.column,
                format!(
                    "unknown camera feature `{}` (shutter, gain, gamma, brightness, white_balance_ub, white_balance_vr, frame_rate, ...)",
                    w.text
                ),
            )
        })
    }

    fn compare(&mut self) -> PResult<Compare> {
        let k = self.keyword(&["between", "below", "above", "at_most", "at_least", "equals"])?;
        Ok(match k {
            "between" => {
                let col = self.column();
                let a = self.number("the lower bound")?;
                self.accept("and");
                let b = self.number("the upper bound")?;
                if a > b {
                    return Err((
                        col,
                        format!("between {a} and {b}: the lower bound is above the upper"),
                    ));
                }
                Compare::Between(a, b)
            }
            "below" => Compare::Below(self.number("a bound")?),
            "above" => Compare::Above(self.number("a bound")?),
            "at_most" => Compare::AtMost(self.number("a bound")?),
            "at_least" => Compare::AtLeast(self.number("a bound")?),
            _ => Compare::Equals(self.number("a value")?),
        })
    }

    fn path(&mut self, what: &str) -> PResult<PathBuf> {
        let w = self.next(what)?;
        if w.text.is_empty() {
            return Err((w.column, format!("expected {what}, found an empty path")));
        }
        Ok(PathBuf::from(&w.text))
    }

    fn done(&self) -> PResult<()> {
        match self.words.get(self.pos) {
            None => Ok(()),
            Some(w) => Err((
                w.column,
                format!("unexpected `{}` at the end of the step", w.text),
            )),
        }
    }
}

const COMMANDS: &[&str] = &[
    "connect",
    "set",
    "wait",
    "grab",
    "expect",
    "calibrate",
    "scan",
    "move",
    "fault",
    "reconnect",
    "echo",
    "lens",
    "camera",
    "relief",
];

fn command(l: &mut Line) -> PResult<Command> {
    let verb = l.keyword(COMMANDS)?;
    let cmd = match verb {
        "connect" => match l.keyword(&["mock", "config"])? {
            "mock" => {
                let mut model = "webcam".to_string();
                if let Some(m) = l.peek() {
                    if m == "fo323c" || m == "webcam" {
                        model = m.to_string();
                        l.pos += 1;
                    }
                }
                let (mut seed, mut white, mut sheet) = (1u64, false, MockSheet::Document);
                while let Some(k) = l.peek() {
                    match k {
                        "seed" => {
                            l.pos += 1;
                            seed = l.count("a seed", u64::MAX)?;
                        }
                        "surface" => {
                            l.pos += 1;
                            let s = l.keyword(&["page", "white", "relief"])?;
                            white = s == "white";
                            sheet = if s == "relief" {
                                MockSheet::Relief
                            } else {
                                MockSheet::Document
                            };
                        }
                        _ => {
                            return Err((
                                l.column(),
                                format!(
                                    "`{k}`: expected fo323c, webcam, seed N or surface page|white|relief"
                                ),
                            ))
                        }
                    }
                }
                Command::Connect(ConnectTarget::Mock {
                    model,
                    seed,
                    white,
                    sheet,
                })
            }
            _ => Command::Connect(ConnectTarget::Config(
                l.path("a device configuration file")?,
            )),
        },
        "set" => match l.keyword(&["camera", "light"])? {
            "camera" => {
                let feature = l.feature()?;
                let w = l.next("a value (5ms, 0.005s, 6dB, raw:5, ...)")?;
                // `5 ms` and `1000 raw` (two words) read as `5ms` and `raw:1000`.
                let mut text = w.text.clone();
                if let Some(unit) = l.peek().filter(|u| is_unit_word(u)) {
                    text = format!("{text} {unit}");
                    l.pos += 1;
                }
                let value = TypedValue::parse(&text).map_err(|e| (w.column, e.to_string()))?;
                Command::SetCamera { feature, value }
            }
            _ => {
                if l.accept("off") {
                    Command::SetLight(LightSet::Off)
                } else if l.accept("all") {
                    let mut v = [0u8; 5];
                    for x in &mut v {
                        *x = l.level()?;
                    }
                    Command::SetLight(LightSet::All(v))
                } else {
                    let s = l.segment()?;
                    Command::SetLight(LightSet::One(s, l.level()?))
                }
            }
        },
        "wait" => {
            // Both orders read naturally: `wait frames 30` and `wait 30 frames`.
            let unit_first = matches!(l.peek(), Some("frames" | "frame" | "seconds" | "s"));
            let unit = if unit_first {
                l.keyword(&["frames", "frame", "seconds", "s"])?
            } else {
                ""
            };
            let col = l.column();
            let n = l.number("a count")?;
            let unit = if unit_first {
                unit
            } else {
                l.keyword(&["frames", "frame", "seconds", "s"])?
            };
            match unit {
                "frames" | "frame" => {
                    if n < 0.0 || n.fract() != 0.0 || n > 1e9 {
                        return Err((
                            col,
                            format!("{n} frames: expected a whole number of frames"),
                        ));
                    }
                    Command::WaitFrames(n as u64)
                }
                _ => {
                    if !(0.0..=3600.0).contains(&n) {
                        return Err((col, format!("{n} seconds: expected 0 to 3600")));
                    }
                    Command::WaitSeconds(n)
                }
            }
        }
        "grab" => {
            let frames = l.count("a frame count", 1_000_000)?;
            l.accept("frames");
            l.keyword(&["to"])?;
            Command::Grab {
                frames,
                dir: l.path("a folder")?,
            }
        }
        "expect" => expectation(l)?,
        "calibrate" => {
            let what = l.keyword(&["white", "lens", "linearity"])?;
            if what == "linearity" {
                let mut o = super::linearity::LinearityStep::default();
                while let Some(k) = l.peek() {
                    let col = l.column();
                    l.pos += 1;
                    match k {
                        "level" => {
                            let col = l.column();
                            let v = l.count("a light level", 15)?;
                            if v == 0 {
                                return Err((col, "level 0: expected 1 to 15".into()));
                            }
                            o.level = v as u8;
                        }
                        "to" => o.output = Some(l.path("a folder for linearity.csv and .png")?),
                        _ => return Err((col, format!("`{k}`: expected level N or to DIR"))),
                    }
                }
                return Ok(Command::CalibrateLinearity(o));
            }
            if what == "lens" {
                let mut o = super::calibrate_lens::LensStep::default();
                while let Some(k) = l.peek() {
                    let col = l.column();
                    l.pos += 1;
                    match k {
                        "views" => o.views = l.count("a view count", 100)?.max(1) as usize,
                        "to" => o.output = Some(l.path("a lens .toml file")?),
                        _ => return Err((col, format!("`{k}`: expected views N or to FILE"))),
                    }
                }
                return Ok(Command::CalibrateLens(o));
            }
            let mut o = CalibrateOptions::default();
            while let Some(k) = l.peek() {
                let col = l.column();
                l.pos += 1;
                match k {
                    // `frames` is the older spelling of `snapshots`.
                    "snapshots" | "frames" => {
                        o.snapshots = l.count("a snapshot count", 10_000)?;
                        if o.snapshots < 2 {
                            return Err((col, "a flat field needs at least 2 snapshots".into()));
                        }
                    }
                    "to" => o.output = Some(l.path("a profile folder or .toml file")?),
                    "speed" => {
                        let col = l.column();
                        let v = l.number("the fastest hand speed (mm/s)")?;
                        if !(v > 0.0 && v <= 10_000.0) {
                            return Err((
                                col,
                                format!("speed {v} mm/s: expected more than 0, at most 10000"),
                            ));
                        }
                        o.max_speed_mm_s = Some(v);
                    }
                    "target" => {
                        let col = l.column();
                        let v = l.count("the 99.9th percentile ceiling", 255)?;
                        if v == 0 {
                            return Err((col, "target 0: expected 1 to 255".into()));
                        }
                        o.target = Some(v as u8);
                    }
                    "dark" => o.dark = true,
                    _ => {
                        return Err((
                            col,
                            format!(
                            "`{k}`: expected snapshots N, to PATH, speed MM_S, target N or dark"
                        ),
                        ))
                    }
                }
            }
            Command::Calibrate(o)
        }
        "relief" => relief(l)?,
        "scan" => match l.keyword(&["start", "stop", "reset", "save"])? {
            "start" => {
                let (mut session, mut checkpoint_s) = (None, None);
                while let Some(k) = l.peek() {
                    match k {
                        "session" => {
                            l.pos += 1;
                            session = Some(l.path("a session folder")?);
                        }
                        "checkpoint" => {
                            l.pos += 1;
                            let col = l.column();
                            let s = l.number("seconds between checkpoints")?;
                            if !(0.0..=3600.0).contains(&s) {
                                return Err((
                                    col,
                                    format!("checkpoint every {s} s: expected 0 to 3600"),
                                ));
                            }
                            checkpoint_s = Some(s);
                        }
                        _ => {
                            return Err((
                                l.column(),
                                format!("`{k}`: expected session DIR or checkpoint SECONDS"),
                            ))
                        }
                    }
                }
                Command::Scan(ScanCommand::Start {
                    session,
                    checkpoint_s,
                })
            }
            "stop" => Command::Scan(ScanCommand::Stop),
            "reset" => Command::Scan(ScanCommand::Reset),
            _ => Command::Scan(ScanCommand::Save(l.path("a folder")?)),
        },
        "move" => match l.keyword(&["path", "to", "by"])? {
            "path" => match l.keyword(&["raster", "line", "stationary"])? {
                "raster" => {
                    let frames = if l.accept("frames") {
                        l.count("a frame count", 10_000_000)? as usize
                    } else {
                        900
                    };
                    Command::Move(MoveCommand::Raster {
                        frames: frames.max(2),
                    })
                }
                "line" => {
                    let dx = l.number("dx (px per frame)")?;
                    let dy = l.number("dy (px per frame)")?;
                    let dtheta = if l.peek().is_some() {
                        l.number("dtheta (degrees per frame)")?.to_radians()
                    } else {
                        0.0
                    };
                    Command::Move(MoveCommand::Line { dx, dy, dtheta })
                }
                _ => Command::Move(MoveCommand::Stationary),
            },
            "to" => {
                let x = l.number("x (px from the surface centre)")?;
                let y = l.number("y (px from the surface centre)")?;
                let theta = if l.peek().is_some() {
                    l.number("theta (degrees)")?.to_radians()
                } else {
                    0.0
                };
                Command::Move(MoveCommand::To { x, y, theta })
            }
            _ => {
                let dx = l.number("dx (px)")?;
                let dy = l.number("dy (px)")?;
                let dtheta = if l.peek().is_some() {
                    l.number("dtheta (degrees)")?.to_radians()
                } else {
                    0.0
                };
                Command::Move(MoveCommand::By { dx, dy, dtheta })
            }
        },
        "fault" => match l.keyword(&["camera", "light", "engine"])? {
            "camera" => match l.keyword(&["drop", "corrupt", "hang", "release", "disconnect"])? {
                "drop" => Command::Fault(Fault::CameraDrop(l.count("a frame count", 1_000_000)?)),
                "corrupt" => {
                    let n = if l.peek().is_some() {
                        l.count("a frame count", 1_000_000)?
                    } else {
                        1
                    };
                    Command::Fault(Fault::CameraCorrupt(n))
                }
                "hang" => Command::Fault(Fault::CameraHang(l.feature()?)),
                "release" => Command::Fault(Fault::CameraRelease),
                _ => Command::Fault(Fault::CameraDisconnect),
            },
            "light" => match l.keyword(&["silent", "talk", "corrupt", "clean", "unplug"])? {
                "silent" => Command::Fault(Fault::LightSilent),
                "talk" => Command::Fault(Fault::LightTalk),
                "corrupt" => {
                    let col = l.column();
                    let p = l.number("a per-byte probability")?;
                    if !(0.0..=1.0).contains(&p) {
                        return Err((col, format!("probability {p} is outside 0..=1")));
                    }
                    Command::Fault(Fault::LightCorrupt(p))
                }
                "clean" => Command::Fault(Fault::LightClean),
                _ => Command::Fault(Fault::LightUnplug),
            },
            _ => match l.keyword(&["slow", "normal"])? {
                "slow" => {
                    let col = l.column();
                    let factor = l.number("frame periods per engine frame")?;
                    if !(factor > 0.0 && factor <= 1000.0) {
                        return Err((
                            col,
                            format!("slow factor {factor}: expected more than 0, at most 1000"),
                        ));
                    }
                    let queue = if l.accept("queue") {
                        l.count("a queue length", 4096)?.max(1) as usize
                    } else {
                        4
                    };
                    Command::Fault(Fault::EngineSlow { factor, queue })
                }
                _ => Command::Fault(Fault::EngineNormal),
            },
        },
        "reconnect" => {
            l.keyword(&["camera"])?;
            Command::ReconnectCamera
        }
        "camera" => {
            let rest: Vec<(&str, usize)> = l.words[l.pos..]
                .iter()
                .map(|w| (w.text.as_str(), w.column))
                .collect();
            l.pos = l.words.len();
            Command::CameraMode(super::modes::parse(&rest, l.end_column)?)
        }
        "lens" => {
            l.keyword(&["focus"])?;
            let defocus_px = l.number("the defocus (blur radius in px at the centre)")?;
            let (mut tilt_x_px, mut tilt_y_px) = (0.0, 0.0);
            if l.accept("tilt") {
                tilt_x_px = l.number("the left-right tilt (px of blur, centre to edge)")?;
                tilt_y_px = l.number("the top-bottom tilt (px of blur, centre to edge)")?;
            }
            for (v, what) in [
                (defocus_px, "defocus"),
                (tilt_x_px, "tilt"),
                (tilt_y_px, "tilt"),
            ] {
                if v.abs() > 64.0 {
                    return Err((l.column(), format!("{what} {v} px: expected -64 to 64")));
                }
            }
            Command::Lens(crate::sim::FocusField {
                defocus_px,
                tilt_x_px,
                tilt_y_px,
            })
        }
        _ => {
            let rest: Vec<&str> = l.words[l.pos..].iter().map(|w| w.text.as_str()).collect();
            l.pos = l.words.len();
            Command::Echo(rest.join(" "))
        }
    };
    Ok(cmd)
}

/// `relief white [level N] [ring] [frames N]` and `relief capture [ring] [level N] [frames N]
/// [to DIR]`, the words after the first in any order.
fn relief(l: &mut Line) -> PResult<Command> {
    let level = |l: &mut Line| -> PResult<u8> {
        let col = l.column();
        let v = l.count("a light level", 15)?;
        if v == 0 {
            return Err((col, "level 0: expected 1 to 15".into()));
        }
        Ok(v as u8)
    };
    if l.keyword(&["white", "capture"])? == "white" {
        let mut o = super::relief::ReliefWhiteStep::default();
        while let Some(k) = l.peek() {
            let col = l.column();
            l.pos += 1;
            match k {
                "frames" => {
                    let col = l.column();
                    let v = l.count("white frames per light", 64)?;
                    if v == 0 {
                        return Err((col, "frames 0: expected 1 to 64".into()));
                    }
                    o.frames = v as usize;
                }
                "level" => o.level = level(l)?,
                "ring" => o.ring = true,
                _ => return Err((col, format!("`{k}`: expected frames N, level N or ring"))),
            }
        }
        return Ok(Command::ReliefWhite(o));
    }
    let mut o = super::relief::ReliefCaptureStep::default();
    while let Some(k) = l.peek() {
        let col = l.column();
        l.pos += 1;
        match k {
            "ring" => o.ring = true,
            "level" => o.level = Some(level(l)?),
            "frames" => {
                let col = l.column();
                // The still detector needs a few frames of rest: fewer is no wait at all.
                let v = l.count("the frames to wait for rest", 100_000)?;
                if v < 4 {
                    return Err((col, format!("frames {v}: expected 4 to 100000")));
                }
                o.frames = Some(v as u32);
            }
            "moving" => {
                let col = l.column();
                // Two cycles of the strobe (all-on between each light) at least.
                let v = l.count("the frames of a strobed run", 512)?;
                if v < 16 {
                    return Err((col, format!("moving {v}: expected 16 to 512 frames")));
                }
                o.moving = Some(v as usize);
            }
            "to" => o.output = Some(l.path("a folder for the relief maps")?),
            _ => {
                return Err((
                    col,
                    format!("`{k}`: expected ring, level N, frames N, moving N or to DIR"),
                ))
            }
        }
    }
    Ok(Command::ReliefCapture(o))
}

fn expectation(l: &mut Line) -> PResult<Command> {
    let what = l.keyword(&[
        "histogram",
        "camera",
        "light",
        "tracking",
        "mosaic",
        "pose_error",
        "fail",
        "reacquired",
        "calibration",
        "frame",
        "frames",
        "processed",
        "lost",
        "dropped",
        "corrupt",
        "rejected",
        "queue_dropped",
        "queue_peak",
        "reconnects",
        "light_retries",
        "checkpoints",
    ])?;
    let e = match what {
        "fail" => {
            l.depth += 1;
            if l.depth > MAX_NESTING {
                return Err((
                    l.column(),
                    format!(
                        "`expect fail` nested more than {MAX_NESTING} deep (one `expect fail` per step is enough)"
                    ),
                ));
            }
            let kind = match l.peek() {
                Some("timeout") => FailKind::Timeout,
                Some("not_connected") => FailKind::NotConnected,
                Some("out_of_range") => FailKind::OutOfRange,
                Some("not_supported") => FailKind::NotSupported,
                Some("lost") => FailKind::Lost,
                Some("device") => FailKind::Device,
                Some("config") => FailKind::Config,
                _ => FailKind::Any,
            };
            if kind != FailKind::Any {
                l.pos += 1;
            }
            let step = command(l)?;
            return Ok(Command::ExpectFail {
                kind,
                step: Box::new(step),
            });
        }
        "histogram" => {
            let c = match l.keyword(&["red", "green", "blue"])? {
                "red" => Channel::Red,
                "green" => Channel::Green,
                _ => Channel::Blue,
            };
            let s =
                match l.keyword(&["mean", "std", "min", "max", "saturated", "near_saturated"])? {
                    "mean" => HistStat::Mean,
                    "std" => HistStat::Std,
                    "min" => HistStat::Min,
                    "max" => HistStat::Max,
                    "saturated" => HistStat::Saturated,
                    _ => HistStat::NearSaturated,
                };
            Expectation::Histogram(c, s, l.compare()?)
        }
        "camera" => match l.peek() {
            Some("connected") => {
                l.pos += 1;
                Expectation::CameraConnected(true)
            }
            Some("lost") => {
                l.pos += 1;
                Expectation::CameraConnected(false)
            }
            _ => {
                let feature = l.feature()?;
                let raw = l.accept("raw");
                Expectation::Feature {
                    feature,
                    raw,
                    compare: l.compare()?,
                }
            }
        },
        "light" => match l.peek() {
            Some("known") => {
                l.pos += 1;
                Expectation::LightKnown(true)
            }
            Some("unknown") => {
                l.pos += 1;
                Expectation::LightKnown(false)
            }
            _ => {
                let s = l.segment()?;
                Expectation::LightLevel(s, l.compare()?)
            }
        },
        "tracking" => {
            Expectation::Tracking(match l.keyword(&["ok", "weak", "lost", "tracked"])? {
                "ok" => TrackingWord::Ok,
                "weak" => TrackingWord::Weak,
                "lost" => TrackingWord::Lost,
                _ => TrackingWord::Tracked,
            })
        }
        "mosaic" => {
            let m = match l.keyword(&["coverage", "width", "height", "tiles"])? {
                "coverage" => MosaicMeasure::Coverage,
                "width" => MosaicMeasure::Width,
                "height" => MosaicMeasure::Height,
                _ => MosaicMeasure::Tiles,
            };
            Expectation::Mosaic(m, l.compare()?)
        }
        "pose_error" => {
            let k = match l.peek() {
                Some("rms") => PoseErrorKind::Rms,
                Some("max") => PoseErrorKind::Max,
                Some("final") => PoseErrorKind::Final,
                _ => PoseErrorKind::Rms,
            };
            if matches!(l.peek(), Some("rms" | "max" | "final")) {
                l.pos += 1;
            }
            Expectation::PoseError(k, l.compare()?)
        }
        "reacquired" => Expectation::Reacquired,
        "calibration" => {
            let names = CalibrationMeasure::ALL.map(CalibrationMeasure::name);
            let word = l.keyword(&names)?;
            let m = CalibrationMeasure::ALL
                .into_iter()
                .find(|m| m.name() == word)
                .unwrap_or(CalibrationMeasure::Nonuniformity);
            Expectation::Calibration(m, l.compare()?)
        }
        "frame" => {
            let m = match l.keyword(&["flatness", "channel_spread", "sharpness", "size"])? {
                "size" => {
                    let w = l.next("a frame size WxH")?;
                    let r = crate::device::camera::Roi::parse(&w.text)
                        .ok()
                        .filter(|r| (r.x, r.y) == (0, 0) && !w.text.contains('+'))
                        .ok_or_else(|| {
                            (w.column, format!("`{}`: expected a frame size WxH", w.text))
                        })?;
                    return l
                        .done()
                        .map(|()| Command::Expect(Expectation::FrameSize(r.width, r.height)));
                }
                "flatness" => FrameMeasure::Flatness,
                "sharpness" => {
                    let area = l.peek().and_then(crate::imaging::sharpness::area_index);
                    if area.is_some() {
                        l.pos += 1;
                    }
                    FrameMeasure::Sharpness(area)
                }
                _ => FrameMeasure::ChannelSpread,
            };
            Expectation::Frame(m, l.compare()?)
        }
        counter => {
            let c = match counter {
                "frames" => Counter::Frames,
                "processed" => Counter::Processed,
                "lost" => Counter::Lost,
                "dropped" => Counter::Dropped,
                "corrupt" => Counter::Corrupt,
                "rejected" => Counter::Rejected,
                "queue_dropped" => Counter::QueueDropped,
                "queue_peak" => Counter::QueuePeak,
                "reconnects" => Counter::Reconnects,
                "light_retries" => Counter::LightRetries,
                _ => Counter::Checkpoints,
            };
            Expectation::Counter(c, l.compare()?)
        }
    };
    Ok(Command::Expect(e))
}

/// Parses script text; `path` names the file in errors.
pub fn parse(text: &str, path: &Path) -> Result<Script, ParseError> {
    let mut steps = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let err = |(column, message): (usize, String)| ParseError {
            path: path.to_path_buf(),
            line: i + 1,
            column,
            message,
        };
        let words = split_words(raw).map_err(err)?;
        if words.is_empty() {
            continue;
        }
        let mut line = Line {
            words: &words,
            pos: 0,
            end_column: raw.chars().count() + 1,
            depth: 0,
        };
        let command = command(&mut line).map_err(err)?;
        line.done().map_err(err)?;
        let text = raw.split('#').next().unwrap_or(raw).trim().to_string();
        steps.push(Step {
            line: i + 1,
            text: if text.is_empty() {
                raw.trim().to_string()
            } else {
                text
            },
            command,
        });
    }
    Ok(Script {
        path: path.to_path_buf(),
        steps,
    })
}

/// Reads and parses a script file.
pub fn load(path: &Path) -> Result<Script, ParseError> {
    let bytes = std::fs::read(path).map_err(|e| ParseError {
        path: path.to_path_buf(),
        line: 0,
        column: 0,
        message: format!("cannot read: {e}"),
    })?;
    let text = String::from_utf8(bytes).map_err(|e| {
        let valid = &e.as_bytes()[..e.utf8_error().valid_up_to()];
        let line = valid.iter().filter(|&&b| b == b'\n').count() + 1;
        let column = valid.iter().rev().take_while(|&&b| b != b'\n').count() + 1;
        ParseError {
            path: path.to_path_buf(),
            line,
            column,
            message: "not UTF-8 text".into(),
        }
    })?;
    parse(&text, path)
}
