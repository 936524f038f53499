//! `brushcam camera`: list cameras, show the feature table (claims, quirk corrections, values),
//! set a feature, measure the focus (the focus aid), and grab a frame or a sequence (replayable
//! by `brushcam mosaic`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{bail, Context};

use brushcam::device::camera::open::{self, CameraSpec};
use brushcam::device::camera::units::format_number;
use brushcam::device::camera::{
    CameraHandle, Feature, FeatureMode, MockControl, Setting, TypedUnit, TypedValue,
};
use brushcam::imaging::sharpness::{FocusReport, FocusTracker, AREA_NAMES, MIN_CONTRAST};
use brushcam::imaging::{DemosaicMethod, FramePipeline};
use brushcam::sequence::recorder::{Recorder, DEFAULT_CAPACITY};
use brushcam::sequence::SequenceInfo;
use brushcam::sim::{CameraModel, FocusField};

#[derive(clap::Args)]
pub struct CameraArgs {
    /// Camera to use: mock[:fo323c|webcam], v4l:/dev/videoN, aravis:ADDRESS, iidc[:GUID].
    #[arg(long, global = true, default_value = "mock")]
    camera: String,
    /// Use the simulated camera (same as --camera mock).
    #[arg(long, global = true)]
    mock: bool,
    /// Folder of camera quirk profiles, searched first; then the user's
    /// `~/.config/brushcam/cameras`, the installed `configs/cameras`, the built-in profiles.
    #[arg(long, global = true, value_name = "DIR")]
    profiles: Option<PathBuf>,
    #[command(subcommand)]
    command: CameraCommand,
}

#[derive(clap::Subcommand)]
enum CameraCommand {
    /// List attached cameras (no network discovery: GenICam cameras are opened by address).
    List,
    /// Table of features: value, range, unit, modes, quirks applied.
    Features,
    /// Set a feature to a value with its unit (`5ms`, `0.005s`, `500us`, `6dB`, `raw:5`; a bare
    /// number is in the display unit: ms for the shutter, dB for the gain, else as `features`
    /// shows it), or to a mode (manual, auto, one_push).
    Set {
        feature: String,
        /// The value: `5ms`, `5 ms` (quoted), `raw:5`, `5` (= 5 ms for the shutter), or a mode.
        #[arg(allow_hyphen_values = true)]
        value: String,
    },
    /// List the video modes (`*` marks the one in use), the region of interest with its bounds
    /// and unit steps, and the trigger with the modes and sources offered.
    Modes,
    /// Set the video mode, the region of interest and/or the trigger, then grab one frame and
    /// report its size (software trigger: fired once for it).
    SetMode {
        /// The mode's number in `camera modes`, or its size WxH.
        mode: Option<String>,
        /// One of the mode's frame rates.
        #[arg(long)]
        fps: Option<f64>,
        /// Region of interest WxH+X+Y within the mode (`full`: all of it).
        #[arg(long, value_name = "WxH+X+Y")]
        roi: Option<String>,
        /// Trigger mode: free-run, external or software.
        #[arg(long, value_name = "MODE")]
        trigger: Option<String>,
        /// Where an external trigger comes from: line0..line3.
        #[arg(long, value_name = "SOURCE")]
        trigger_source: Option<String>,
    },
    /// The focus aid (thesis sec. 5.4): the sharpness figure of the nine areas of the focus view
    /// over N frames while the focus ring is turned, a line every few frames, then each area's
    /// last and best figure and the tilt hint.
    Focus {
        /// Frames to measure.
        #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u32).range(1..=100_000))]
        frames: u32,
        /// A progress line every this many frames.
        #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..))]
        every: u32,
        /// Simulated camera only: the lens this many px of blur radius out of focus.
        #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
        sim_defocus: f64,
        /// Simulated camera only: the head's tilt, `X,Y` px of blur from the centre to the right
        /// and bottom edges.
        #[arg(long, value_name = "X,Y", allow_hyphen_values = true)]
        sim_tilt: Option<String>,
    },
    /// Grab one frame to a PNG, or N frames to a sequence folder.
    Grab {
        /// A .png file for one frame, or a folder for a sequence.
        #[arg(long)]
        output: PathBuf,
        /// Frames to grab (1 to 1000000), streamed to disk by a writer thread; frames it cannot
        /// take in time are counted as dropped, never waited for.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
        frames: u32,
    },
}

fn spec(args: &CameraArgs) -> anyhow::Result<CameraSpec> {
    let name = if args.mock && !args.camera.starts_with("mock") {
        "mock"
    } else {
        &args.camera
    };
    Ok(CameraSpec::parse(name)?)
}

fn open_camera(args: &CameraArgs) -> anyhow::Result<CameraHandle> {
    Ok(open_camera_with_mock(args)?.0)
}

/// Opens the camera; for the simulated one also returns its control (for the truth poses).
fn open_camera_with_mock(args: &CameraArgs) -> anyhow::Result<(CameraHandle, Option<MockControl>)> {
    let spec = spec(args)?;
    let mock = match &spec {
        CameraSpec::Mock { model } => Some(open::simulated_mock(model, 1, None)?),
        _ => None,
    };
    let cam = open::open(&spec, mock.clone(), args.profiles.as_deref())
        .with_context(|| format!("opening {spec}"))?;
    Ok((cam, mock))
}

pub fn run(args: CameraArgs) -> anyhow::Result<ExitCode> {
    match &args.command {
        CameraCommand::List => {
            for (spec, what) in open::list() {
                println!("{spec:<28} {what}");
            }
            Ok(ExitCode::SUCCESS)
        }
        CameraCommand::Features => {
            let mut cam = open_camera(&args)?;
            features(&mut cam)?;
            Ok(ExitCode::SUCCESS)
        }
        CameraCommand::Set { feature, value } => {
            let mut cam = open_camera(&args)?;
            set(&mut cam, feature, value)?;
            Ok(ExitCode::SUCCESS)
        }
        CameraCommand::Modes => {
            let mut cam = open_camera(&args)?;
            super::camera_modes::modes(&mut cam)?;
            Ok(ExitCode::SUCCESS)
        }
        CameraCommand::SetMode {
            mode,
            fps,
            roi,
            trigger,
            trigger_source,
        } => {
            let mut cam = open_camera(&args)?;
            let a = super::camera_modes::SetModeArgs {
                mode: mode.as_deref(),
                fps: *fps,
                roi: roi.as_deref(),
                trigger: trigger.as_deref(),
                trigger_source: trigger_source.as_deref(),
            };
            super::camera_modes::set_mode(&mut cam, &a)?;
            Ok(ExitCode::SUCCESS)
        }
        CameraCommand::Focus {
            frames,
            every,
            sim_defocus,
            sim_tilt,
        } => {
            let (mut cam, mock) = open_camera_with_mock(&args)?;
            let tilt = match sim_tilt {
                Some(t) => parse_pair(t).with_context(|| format!("--sim-tilt {t}"))?,
                None => (0.0, 0.0),
            };
            let sim = (*sim_defocus != 0.0 || sim_tilt.is_some()).then_some(FocusField {
                defocus_px: *sim_defocus,
                tilt_x_px: tilt.0,
                tilt_y_px: tilt.1,
            });
            focus(&mut cam, mock.as_ref(), sim, *frames, *every)?;
            Ok(ExitCode::SUCCESS)
        }
        CameraCommand::Grab { output, frames } => {
            let (mut cam, mock) = open_camera_with_mock(&args)?;
            grab(&mut cam, mock.as_ref(), output, *frames)?;
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn features(cam: &mut CameraHandle) -> anyhow::Result<()> {
    println!("camera  {}", cam.identity());
    println!("profile {}", cam.profile().name());
    println!(
        "{:<18} {:>10} {:>14} {:>22} {:<5} {:<20} quirks",
        "feature", "raw", "value", "range", "unit", "modes"
    );
    for r in cam.features()? {
        let e = &r.effective;
        if !e.present && !r.claimed.present {
            continue;
        }
        let raw = r.raw.map(|v| v.to_string()).unwrap_or_else(|| "-".into());
        let value = r
            .absolute
            .map(|v| format!("{v:.6}"))
            .unwrap_or_else(|| "-".into());
        let (range, unit) = match e.absolute {
            Some(a) => (
                format!("{}..{}", e.raw_min, e.raw_max) + &format!(" ({:.4}..{:.4})", a.min, a.max),
                a.unit.symbol(),
            ),
            None => (format!("{}..{}", e.raw_min, e.raw_max), ""),
        };
        println!(
            "{:<18} {:>10} {:>14} {:>22} {:<5} {:<20} {}",
            r.feature.name(),
            raw,
            value,
            range,
            unit,
            e.modes_text(),
            r.quirk.as_deref().unwrap_or("")
        );
    }
    Ok(())
}

fn set(cam: &mut CameraHandle, feature: &str, value: &str) -> anyhow::Result<()> {
    let Some(f) = Feature::from_name(feature) else {
        let names: Vec<&str> = Feature::ALL.iter().map(|f| f.name()).collect();
        bail!("unknown feature `{feature}` (one of {})", names.join(", "));
    };
    let mode = match value {
        "manual" => Some(FeatureMode::Manual),
        "auto" => Some(FeatureMode::Auto),
        "one_push" | "one-push" => Some(FeatureMode::OnePush),
        _ => None,
    };
    if let Some(mode) = mode {
        cam.set_feature_mode(f, mode)?;
        println!("{f} mode = {}", mode.name());
    } else {
        // The same parser as the console and scripts: `5` is 5 ms here too.
        let info = cam.feature_info(f)?;
        let typed = TypedValue::parse(value)?;
        match typed.resolve(f, &info)? {
            Setting::Raw(raw) => {
                cam.set_raw(f, raw)?;
                println!("{f} = raw {}", cam.get_raw(f)?);
            }
            Setting::Absolute(v) => {
                cam.set_absolute(f, v)?;
                let back = cam.get_absolute(f)?;
                match TypedValue::display_unit(f, &info) {
                    TypedUnit::Time(k) => println!("{f} = {} ms", format_number(back / k)),
                    TypedUnit::Absolute(u) => {
                        println!("{f} = {} {}", format_number(back), u.symbol())
                    }
                    _ => println!("{f} = {}", format_number(back)),
                }
            }
        }
    }
    Ok(())
}

/// `X,Y` as two numbers.
fn parse_pair(s: &str) -> anyhow::Result<(f64, f64)> {
    let Some((a, b)) = s.split_once(',') else {
        bail!("expected two numbers X,Y");
    };
    let (a, b): (f64, f64) = (a.trim().parse()?, b.trim().parse()?);
    if !a.is_finite() || !b.is_finite() || a.abs() > 64.0 || b.abs() > 64.0 {
        bail!("expected two numbers from -64 to 64");
    }
    Ok((a, b))
}

fn focus(
    cam: &mut CameraHandle,
    mock: Option<&MockControl>,
    sim: Option<FocusField>,
    frames: u32,
    every: u32,
) -> anyhow::Result<()> {
    if let Some(f) = sim {
        let Some(m) = mock else {
            bail!("--sim-defocus and --sim-tilt turn the simulated lens: use --mock");
        };
        if !f.defocus_px.is_finite() || f.defocus_px.abs() > 64.0 {
            bail!("--sim-defocus {}: expected -64 to 64", f.defocus_px);
        }
        m.set_focus_field(f);
    }
    cam.start()?;
    let wait = Duration::from_secs(5);
    let mut tracker = FocusTracker::new();
    for k in 1..=frames {
        let frame = cam.next_frame(wait)?;
        let report = FocusReport::of_frame(&frame)
            .with_context(|| format!("measuring frame {}", frame.sequence))?;
        tracker.update(report);
        if k % every == 0 || k == frames {
            let (mean, best) = (
                tracker.last().map_or(0.0, |r| r.mean()),
                tracker.best_mean(),
            );
            let hint = tracker.tilt().map(|t| t.text()).unwrap_or_default();
            println!(
                "frame {:>6}  mean {mean:.3}  best {best:.3} ({:>3.0} %)  {hint}",
                frame.sequence,
                100.0 * mean / best.max(1e-12)
            );
        }
    }
    cam.stop()?;
    let Some(last) = tracker.last() else {
        bail!("no frame measured");
    };
    println!(
        "{:<13} {:>8} {:>8} {:>9}",
        "area", "last", "best", "contrast"
    );
    for (i, name) in AREA_NAMES.iter().enumerate() {
        let s = last.figures[i];
        let low = if s.contrast < MIN_CONTRAST {
            "  low contrast: focus on a textured target"
        } else {
            ""
        };
        println!(
            "{name:<13} {:>8.3} {:>8.3} {:>9.1}{low}",
            s.figure,
            tracker.best(i),
            s.contrast
        );
    }
    println!(
        "mean          {:>8.3} {:>8.3}",
        last.mean(),
        tracker.best_mean()
    );
    if let Some(t) = tracker.tilt() {
        println!("{}", t.text());
    }
    Ok(())
}

fn grab(
    cam: &mut CameraHandle,
    mock: Option<&MockControl>,
    output: &Path,
    frames: u32,
) -> anyhow::Result<()> {
    let single_png = frames <= 1
        && output
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    cam.start()?;
    let wait = Duration::from_secs(5);
    if single_png {
        let frame = cam.next_frame(wait)?;
        cam.stop()?;
        let mut pipeline = FramePipeline::new(DemosaicMethod::Bilinear, None);
        let out = pipeline.process(&frame)?;
        out.to_rgb_image()
            .save(output)
            .with_context(|| format!("writing {}", output.display()))?;
        println!(
            "wrote {} ({}x{} {}, frame {})",
            output.display(),
            frame.width,
            frame.height,
            frame.format,
            frame.sequence
        );
        return Ok(());
    }
    let mode = cam.current_mode()?;
    let info = sequence_info(&mode, mock.is_some());
    let recorder = Recorder::start(output, &info, DEFAULT_CAPACITY)
        .with_context(|| format!("creating sequence {}", output.display()))?;
    let bar = super::progress::bar(frames as u64, "frames");
    bar.set_message("grab");
    for _ in 0..frames {
        // Handed to the writer thread without waiting: a slow disk drops, capture goes on.
        recorder.offer(cam.next_frame(wait)?);
        bar.inc(1);
    }
    bar.finish_and_clear();
    cam.stop()?;
    let summary = match mock {
        Some(m) => recorder.finish_with_truth(|s| m.true_pose(s))?,
        None => recorder.finish()?,
    };
    let s = cam.stats();
    println!(
        "wrote {} frames to {} (recorder dropped {}; camera dropped {}, corrupt {})",
        summary.written,
        output.display(),
        summary.dropped,
        s.dropped,
        s.corrupt
    );
    Ok(())
}

/// The recorded-sequence header for the camera's mode, so `brushcam mosaic` can replay a
/// capture (the scale is known for the simulated cameras only).
fn sequence_info(mode: &brushcam::device::camera::VideoMode, simulated: bool) -> SequenceInfo {
    let px_per_mm = match (mode.width, mode.format) {
        (1024, brushcam::imaging::PixelFormat::Bayer8(_)) if simulated => {
            Some(CameraModel::fo323c().px_per_mm)
        }
        (320, brushcam::imaging::PixelFormat::Yuv420p) if simulated => {
            Some(CameraModel::webcam().px_per_mm)
        }
        _ => None,
    };
    SequenceInfo {
        width: mode.width,
        height: mode.height,
        pixel_format: mode.format,
        fps: mode.frame_rates.first().copied().unwrap_or(30.0),
        px_per_mm,
        lens: None,
    }
}
