//! `brushcam mosaic`: the engine over a recorded sequence folder, writing the mosaic PNG and the
//! pose CSV, with a progress bar and a summary (and accuracy figures when the folder has truth).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context};
use brushcam::geometry::Pose;
use brushcam::imaging::{DemosaicMethod, FlatFieldProfile, FramePipeline};
use brushcam::mosaic::{export, metrics, Engine, EngineConfig, TrackStatus};
use brushcam::sequence::pose_csv::{self, PoseStatus};
use brushcam::sequence::Sequence;

#[derive(clap::Args)]
pub struct MosaicArgs {
    /// Sequence folder (sequence.toml, frames/, optional white/ and truth.csv).
    #[arg(long)]
    input: PathBuf,
    /// Pose CSV to write (frame,x,y,theta,status).
    #[arg(long)]
    poses: PathBuf,
    /// Mosaic PNG to write.
    #[arg(long)]
    output: PathBuf,
    /// Engine config (TOML); defaults to the built-in values of configs/engine.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// A named engine preset: `default` (keyframe method) or `thesis` (the thesis' method, for
    /// reproducing and comparing its results). Not together with --config.
    #[arg(long)]
    preset: Option<String>,
    /// Flat-field calibration profile (TOML) to correct the frames with.
    #[arg(long)]
    flat_field: Option<PathBuf>,
    /// Do not build a flat field from the sequence's `white/` frames.
    #[arg(long)]
    no_flat_field: bool,
    /// Demosaicing method for Bayer frames: bilinear or mhc.
    #[arg(long, default_value = "bilinear")]
    demosaic: DemosaicMethod,
    /// Overwrite existing output files.
    #[arg(long)]
    force: bool,
}

pub fn run(args: MosaicArgs) -> anyhow::Result<ExitCode> {
    for out in [&args.poses, &args.output] {
        if out.exists() && !args.force {
            bail!("{} exists; pass --force to overwrite it", out.display());
        }
    }
    let seq = Sequence::open(&args.input)?;
    let info = seq.info().clone();
    let config = match (&args.config, &args.preset) {
        (Some(_), Some(_)) => bail!("give either --config or --preset, not both"),
        (Some(p), None) => EngineConfig::load(p)?,
        (None, Some(name)) => EngineConfig::preset(name)?,
        (None, None) => EngineConfig::default(),
    };
    let flat = match &args.flat_field {
        Some(p) => {
            let profile = FlatFieldProfile::load(p)?;
            if profile.pixel_format != info.pixel_format {
                bail!(
                    "{}: the flat field is for {} frames, the sequence has {}",
                    p.display(),
                    profile.pixel_format,
                    info.pixel_format
                );
            }
            Some(profile.flat_field)
        }
        None if !args.no_flat_field && seq.white_len() > 0 => Some(white_flat_field(&seq)?),
        None => None,
    };
    let mut pipeline = FramePipeline::new(args.demosaic, flat);
    let mut engine = Engine::new(config.clone(), info.width, info.height).with_context(|| {
        format!(
            "{}: sequence of {}x{}",
            args.input.display(),
            info.width,
            info.height
        )
    })?;
    let truth = seq.truth()?;

    let bar = indicatif::ProgressBar::new(seq.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} frames {per_sec} eta {eta} {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let started = Instant::now();
    let mut rows: Vec<(Pose, PoseStatus)> = Vec::with_capacity(seq.len());
    let mut track: Vec<(Pose, TrackStatus)> = Vec::with_capacity(seq.len());
    let (mut lost, mut corrupt, mut gap) = (0usize, 0usize, 1u32);
    let mut engine_time = std::time::Duration::ZERO;
    for (k, frame) in seq.frames().enumerate() {
        bar.inc(1);
        let frame = match frame {
            Ok(f) => f,
            Err(e) => {
                // A corrupt frame is reported and skipped; the next frame's motion spans the gap.
                bar.suspend(|| tracing::warn!("frame {k} skipped: {e}"));
                corrupt += 1;
                gap += 1;
                let pose = engine.pose();
                rows.push((pose, PoseStatus::Lost));
                track.push((pose, TrackStatus::Lost));
                continue;
            }
        };
        let t0 = Instant::now();
        let converted = pipeline
            .process(&frame)
            .with_context(|| format!("frame {k} ({})", seq.frame_path(k).display()))?;
        let report = engine.process(converted.gray, converted.rgb, gap)?;
        engine_time += t0.elapsed();
        gap = 1;
        if report.status == TrackStatus::Lost {
            lost += 1;
        }
        rows.push((
            report.pose,
            if report.status.is_tracked() {
                PoseStatus::Ok
            } else {
                PoseStatus::Lost
            },
        ));
        track.push((report.pose, report.status));
        if k % 16 == 0 {
            bar.set_message(format!(
                "{:?} inliers {} alive {}",
                report.status, report.inliers, report.alive
            ));
        }
    }
    bar.finish_and_clear();
    let wall = started.elapsed();
    if rows.is_empty() {
        bail!("{}: the sequence has no frames", args.input.display());
    }
    pose_csv::write(&args.poses, &rows)?;
    let (mw, mh) = export::save_png(engine.canvas(), &args.output, info.px_per_mm)
        .with_context(|| format!("writing {}", args.output.display()))?;
    let frames = rows.len();
    println!(
        "{frames} frames ({corrupt} corrupt, skipped), {lost} lost; engine {:.1} frames/s ({:.2} ms/frame), wall {:.1} s",
        frames as f64 / engine_time.as_secs_f64().max(1e-9),
        engine_time.as_secs_f64() * 1e3 / frames as f64,
        wall.as_secs_f64()
    );
    println!(
        "mosaic {mw}x{mh} px, {} tiles; wrote {} and {}",
        engine.canvas().tile_count(),
        args.output.display(),
        args.poses.display()
    );
    if let Some(truth) = truth {
        print_accuracy(&track, &truth, info.width, info.height, &args.input);
    }
    Ok(ExitCode::SUCCESS)
}

/// The flat field from the sequence's white-target frames (robust average, as the calibration
/// workflow does). White frames of a recording may come from one spot, so the same-position
/// screening is off.
fn white_flat_field(seq: &Sequence) -> anyhow::Result<brushcam::imaging::FlatField> {
    let frames = seq
        .white_frames()
        .collect::<Result<Vec<_>, _>>()
        .with_context(|| format!("{}: reading white/", seq.dir().display()))?;
    let options = brushcam::calibration::FlatFieldOptions {
        max_same_position_correlation: None,
        ..Default::default()
    };
    let (flat, stats) = brushcam::calibration::flat_field_from_white_frames(&frames, &options)
        .with_context(|| {
            format!(
                "{}: flat field from white/ (use --no-flat-field to skip)",
                seq.dir().display()
            )
        })?;
    println!(
        "flat field from {} of {} white frames: non-uniformity R {:.1} % G {:.1} % B {:.1} %",
        stats.used,
        stats.snapshots,
        100.0 * stats.nonuniformity[0],
        100.0 * stats.nonuniformity[1],
        100.0 * stats.nonuniformity[2]
    );
    Ok(flat)
}

fn print_accuracy(track: &[(Pose, TrackStatus)], truth: &[Pose], w: u32, h: u32, dir: &Path) {
    if truth.len() != track.len() {
        tracing::warn!(
            "{}: truth.csv has {} rows for {} frames; comparing the common part",
            dir.display(),
            truth.len(),
            track.len()
        );
    }
    let m = metrics::compare(track, truth, w, h);
    println!(
        "accuracy against truth.csv: position RMSE {:.4} px, max {:.4} px, frame-corner max {:.4} px, rotation RMSE {:.4} deg",
        m.position_rmse, m.position_max, m.corner_max, m.rotation_rmse_deg
    );
    println!(
        "  final (loop-closing) error {:.4} px, drift from start {:.5} px, lost {}{}",
        m.final_error,
        m.drift,
        m.lost,
        m.first_lost
            .map(|k| format!(" (first at frame {k})"))
            .unwrap_or_default()
    );
}
