//! `brushcam mosaic`: the engine over a recorded sequence folder, writing the mosaic (streamed
//! tile by tile: PNG, or tiled pyramidal BigTIFF for .tif/.tiff) and the pose CSV, with a progress
//! bar and a summary (and accuracy figures when the folder has truth).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context};
use brushcam::fsio;
use brushcam::geometry::Pose;
use brushcam::imaging::{DemosaicMethod, FlatFieldProfile, FramePipeline, LensModel, UndistortMap};
use brushcam::mosaic::refine::{RefineConfig, Refiner};
use brushcam::mosaic::{metrics, Engine, EngineConfig, TrackStatus};
use brushcam::scanner::batch::{run_sequence, RunMode, RunObserver};
use brushcam::scanner::{ScanStep, Scanned, ScannerError, StepOutcome};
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
    /// Mosaic file to write: `.png` (streaming PNG) or `.tif`/`.tiff` (tiled pyramidal BigTIFF).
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
    /// Do not correct lens distortion (by default the `[lens]` table of the --flat-field
    /// profile, or else of sequence.toml, corrects every frame before the engine sees it).
    #[arg(long)]
    no_lens: bool,
    /// Demosaicing method for Bayer frames: bilinear or mhc.
    #[arg(long, default_value = "bilinear")]
    demosaic: DemosaicMethod,
    /// Overwrite existing output files (never an input, nor one output with the other).
    #[arg(long)]
    force: bool,
    /// Exit with a failure status when more frames than this are lost (not tracked, or
    /// corrupt and skipped); the mosaic and poses are written all the same. Default: 5 % of
    /// the sequence's frames, at least 1.
    #[arg(long, value_name = "FRAMES")]
    max_lost: Option<usize>,
    /// After the run, refine all poses together: register every overlapping keyframe pair,
    /// solve the pose graph, re-render the mosaic; --poses and --output get the refined result.
    #[arg(long)]
    refine: bool,
    /// Read, convert and mosaic each frame in turn on one thread (by default the stages run
    /// on threads of their own, with the same result).
    #[arg(long)]
    sequential: bool,
}

/// What `brushcam mosaic` keeps of each frame of the run: pose rows, the track for the accuracy
/// figures, the refiner's input, the progress bar.
struct MosaicRun<'a> {
    seq: &'a Sequence,
    bar: &'a indicatif::ProgressBar,
    rows: Vec<(Pose, PoseStatus)>,
    track: Vec<(Pose, TrackStatus)>,
    corrupt: usize,
    refiner: Option<Refiner>,
}

impl RunObserver for MosaicRun<'_> {
    fn unreadable(
        &mut self,
        k: usize,
        e: &brushcam::sequence::SequenceError,
        step: &ScanStep,
    ) -> Result<(), ScannerError> {
        // A corrupt frame is reported and skipped; the next frame's motion spans the gap (the
        // step sees the jump in sequence numbers).
        self.bar.inc(1);
        self.bar
            .suspend(|| tracing::warn!("frame {k} skipped: {e}"));
        self.corrupt += 1;
        let pose = step.engine().pose();
        self.rows.push((pose, PoseStatus::Lost));
        self.track.push((pose, TrackStatus::Lost));
        if let Some(r) = self.refiner.as_mut() {
            r.push(None, pose, false, None).map_err(sink_error)?;
        }
        Ok(())
    }

    fn scanned(&mut self, s: &Scanned<'_>, _: &mut Engine) -> Result<(), ScannerError> {
        // The refiner takes every mosaicked frame's gray plane and pose.
        let (Some(r), Some(report)) = (self.refiner.as_mut(), s.report) else {
            return Ok(());
        };
        let keyframe = report.keyframe.map(|id| (id, report.new_keyframe));
        r.push(
            Some(s.gray),
            report.pose,
            report.status.is_tracked(),
            keyframe,
        )
        .map_err(sink_error)
    }

    fn outcome(
        &mut self,
        k: usize,
        outcome: StepOutcome,
        _: &ScanStep,
    ) -> Result<(), ScannerError> {
        self.bar.inc(1);
        let report = match outcome {
            StepOutcome::Processed(r) => r,
            StepOutcome::Rejected(why) => {
                return Err(sink_error(format!(
                    "frame {k} ({}): {why}",
                    self.seq.frame_path(k).display()
                )))
            }
            // Every frame is handed to the engine here.
            StepOutcome::Converted => {
                return Err(sink_error(format!(
                    "frame {k} ({}): not mosaicked",
                    self.seq.frame_path(k).display()
                )))
            }
        };
        self.rows.push((
            report.pose,
            if report.status.is_tracked() {
                PoseStatus::Ok
            } else {
                PoseStatus::Lost
            },
        ));
        self.track.push((report.pose, report.status));
        if k.is_multiple_of(16) {
            self.bar.set_message(format!(
                "{:?} inliers {} alive {}",
                report.status, report.inliers, report.alive
            ));
        }
        Ok(())
    }
}

fn sink_error(e: impl std::fmt::Display) -> ScannerError {
    ScannerError::Sink {
        message: e.to_string(),
    }
}

/// Exit status of a run that wrote its outputs but lost more frames than `--max-lost`.
const EXIT_TOO_MANY_LOST: u8 = 3;

/// A path "closes" when its last true pose is within this fraction of the frame's smaller side
/// of its first: only then is the final error a loop-closing figure.
const CLOSING_FRACTION: f64 = 0.1;

pub fn run(args: MosaicArgs) -> anyhow::Result<ExitCode> {
    super::remove_temporaries_on_signal();
    let seq = Sequence::open(&args.input)?;
    let mut info = seq.info().clone();
    // Every output is checked against every input and the other output before any work, and
    // its temporary is opened now: a folder that is missing or not writable fails here, not
    // after the engine run.
    let mut inputs = fsio::Inputs::default();
    inputs.folders.push(args.input.as_path());
    inputs.files.extend(args.config.as_deref());
    inputs.files.extend(args.flat_field.as_deref());
    fsio::check_distinct_outputs(&[&args.poses, &args.output], &inputs, args.force).map_err(
        |e| match e {
            fsio::OutputError::Exists { .. } => {
                anyhow::anyhow!("{e}; pass --force to overwrite it")
            }
            e => e.into(),
        },
    )?;
    // The mosaic's format comes from its extension (.png, .tif, .tiff): a wrong one fails now.
    brushcam::output::MosaicFormat::from_path(&args.output)?;
    let mut poses_file = fsio::AtomicFile::create(&args.poses)?;
    let mut mosaic_file = fsio::AtomicFile::create(&args.output)?;
    let config = match (&args.config, &args.preset) {
        (Some(_), Some(_)) => bail!("give either --config or --preset, not both"),
        (Some(p), None) => EngineConfig::load(p)?,
        (None, Some(name)) => EngineConfig::preset(name)?,
        (None, None) => EngineConfig::default(),
    };
    let mut profile_lens = None;
    let flat = match &args.flat_field {
        Some(p) => {
            let profile = FlatFieldProfile::load(p)?;
            profile_lens =
                LensModel::from_profile_tables(&profile.metadata, &p.display().to_string())?
                    .map(|l| (l, p.display().to_string()));
            // A lens calibration's px/mm stands in where the recording does not know its scale.
            if info.px_per_mm.is_none() {
                info.px_per_mm = brushcam::calibration::lens::store::scale_from_tables(
                    &profile.metadata,
                    &p.display().to_string(),
                )?;
            }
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
    let lens = lens_correction(args.no_lens, profile_lens, &info, &args.input)?;
    let pipeline = FramePipeline::new(args.demosaic, flat).with_undistort(lens);
    let engine = Engine::new(config.clone(), info.width, info.height).with_context(|| {
        format!(
            "{}: sequence of {}x{}",
            args.input.display(),
            info.width,
            info.height
        )
    })?;
    let truth = seq.truth()?;
    // The one scan step every front-end uses: gaps, pipeline, engine, counters.
    let mut step = ScanStep::new(engine, pipeline);
    // Cold tiles spill beside the output (a scratch file, removed at exit): bounded memory.
    let spill_dir = match args.output.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let budget = brushcam::session::spill::DEFAULT_RESIDENT_BYTES;
    brushcam::session::spill::spill_to(step.engine_mut().canvas_mut(), spill_dir, budget)
        .with_context(|| format!("creating a tile spill file in {}", spill_dir.display()))?;

    println!(
        "mosaicking {} frames of {}",
        seq.len(),
        args.input.display()
    );
    let _ = std::io::Write::flush(&mut std::io::stdout());
    let bar = indicatif::ProgressBar::new(seq.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} frames {per_sec} eta {eta} {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let started = Instant::now();
    let refiner = args.refine.then(|| {
        let rc = RefineConfig {
            direct: config.direct.clone(),
            ..RefineConfig::default()
        };
        Refiner::new(info.width, info.height, rc)
    });
    let mut run = MosaicRun {
        seq: &seq,
        bar: &bar,
        rows: Vec::with_capacity(seq.len()),
        track: Vec::with_capacity(seq.len()),
        corrupt: 0,
        refiner,
    };
    let mode = if args.sequential {
        RunMode::Sequential
    } else {
        RunMode::Pipelined
    };
    let times = run_sequence(&seq, &mut step, mode, &mut run)?;
    let engine_time = times.register + times.paste;
    let MosaicRun {
        mut rows,
        track,
        corrupt,
        mut refiner,
        ..
    } = run;
    let counts = step.counters();
    let (lost, doubtful) = (counts.lost as usize, counts.doubtful as usize);
    bar.finish_and_clear();
    let wall = started.elapsed();
    if rows.is_empty() {
        bail!("{}: the sequence has no frames", args.input.display());
    }
    let refined = match refiner.as_mut() {
        Some(r) => {
            // Only the re-rendered mosaic is written: the run's tiles go first, so that the two
            // canvases' resident budgets are never held together.
            step.engine_mut().canvas_mut().clear();
            Some(refine_run(
                r,
                &seq,
                step.pipeline_mut(),
                &config,
                &track,
                spill_dir,
            )?)
        }
        None => None,
    };
    if let Some((refined_track, _)) = &refined {
        for (row, r) in rows.iter_mut().zip(refined_track) {
            row.0 = r.0;
        }
    }
    let canvas = refined.as_ref().map_or(step.canvas(), |r| &r.1);
    // Both files are written and fsynced before either is put in place.
    std::io::Write::write_all(&mut poses_file, pose_csv::format(&rows).as_bytes())
        .with_context(|| format!("writing {}", args.poses.display()))?;
    let (mw, mh) = brushcam::output::encode_mosaic(canvas, &mut mosaic_file, info.px_per_mm)
        .with_context(|| format!("writing {}", args.output.display()))?;
    fsio::commit_all(vec![mosaic_file, poses_file])?;
    let frames = rows.len();
    println!(
        "{frames} frames ({corrupt} corrupt, skipped), {lost} lost, {doubtful} pasted at a doubtful pose; engine {:.1} frames/s ({:.2} ms/frame), wall {:.1} s",
        frames as f64 / engine_time.as_secs_f64().max(1e-9),
        engine_time.as_secs_f64() * 1e3 / frames as f64,
        wall.as_secs_f64()
    );
    println!(
        "mosaic {mw}x{mh} px, {} tiles; wrote {} and {}",
        canvas.tile_count(),
        args.output.display(),
        args.poses.display()
    );
    if let Some(truth) = truth {
        print_accuracy(&track, &truth, info.width, info.height, &args.input);
        if let Some((refined_track, _)) = &refined {
            print_refined_accuracy(&track, refined_track, &truth, info.width, info.height);
        }
    }
    let max_lost = args.max_lost.unwrap_or((frames / 20).max(1));
    let missing = lost + corrupt;
    if missing > max_lost {
        eprintln!(
            "error: {missing} of {frames} frames lost or skipped, more than --max-lost {max_lost}: the mosaic is incomplete"
        );
        return Ok(ExitCode::from(EXIT_TOO_MANY_LOST));
    }
    Ok(ExitCode::SUCCESS)
}

/// Whether the true path ends where it began (within [`CLOSING_FRACTION`] of the frame's smaller
/// side), so that the final error measures how well a loop was closed.
fn path_closes(truth: &[Pose], w: u32, h: u32) -> bool {
    match (truth.first(), truth.last()) {
        (Some(a), Some(b)) if truth.len() > 1 => {
            (b.x - a.x).hypot(b.y - a.y) <= CLOSING_FRACTION * w.min(h) as f64
        }
        _ => false,
    }
}

/// The flat field from the sequence's white-target frames (robust average, as the calibration
/// workflow does). White frames of a recording may come from one spot, so the same-position
/// screening is off.
fn white_flat_field(seq: &Sequence) -> anyhow::Result<brushcam::imaging::FlatField> {
    let frames = seq
        .white_frames()
        .collect::<Result<Vec<_>, _>>()
        .with_context(|| format!("{}: reading white/", seq.dir().display()))?;
    // The white target is white: the map also balances the channels against it, so paper
    // renders neutral instead of keeping the sensor's raw channel gains.
    let options = brushcam::calibration::FlatFieldOptions {
        max_same_position_correlation: None,
        normalisation: brushcam::calibration::flatfield::Normalisation::Neutral,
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
    println!(
        "white balance against the white target: R x{:.4} G x{:.4} B x{:.4} (white channel means R {:.1} G {:.1} B {:.1})",
        stats.balance[0],
        stats.balance[1],
        stats.balance[2],
        stats.channel_mean[0],
        stats.channel_mean[1],
        stats.channel_mean[2]
    );
    Ok(flat)
}

/// The lens correction of the run: the `[lens]` of the --flat-field profile (named on the command
/// line, so it wins; `model = "none"` there means no correction) or of sequence.toml, unless
/// `no_lens`. Says on stdout what it did.
fn lens_correction(
    no_lens: bool,
    profile: Option<(Option<LensModel>, String)>,
    info: &brushcam::sequence::SequenceInfo,
    input: &Path,
) -> anyhow::Result<Option<UndistortMap>> {
    let recorded = info.lens;
    let recorded_origin = input
        .join(brushcam::sequence::INFO_FILE)
        .display()
        .to_string();
    let (lens, origin) = match (profile, recorded) {
        (Some((lens, origin)), recorded) => {
            if recorded != lens {
                println!(
                    "note: {recorded_origin} has a different [lens]; using the one of {origin}"
                );
            }
            (lens, origin)
        }
        (None, lens) => (lens, recorded_origin),
    };
    let Some(lens) = lens else {
        return Ok(None);
    };
    if no_lens {
        println!("lens correction off (--no-lens): ignoring the [lens] of {origin}");
        return Ok(None);
    }
    let map = UndistortMap::new(&lens, info.width, info.height)
        .with_context(|| format!("lens correction from {origin}"))?;
    println!(
        "lens correction from {origin}: opencv_radial fx {} fy {} cx {} cy {} k1 {} k2 {} k3 {} p1 {} p2 {}, pixels move up to {:.2} px",
        lens.fx, lens.fy, lens.cx, lens.cy, lens.k1, lens.k2, lens.k3, lens.p1, lens.p2, map.max_shift()
    );
    if map.outside() > 0 {
        println!(
            "  {} pixels of the corrected frame lie outside the camera's and repeat its edge",
            map.outside()
        );
    }
    Ok(Some(map))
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
    let closes = path_closes(&truth[..truth.len().min(track.len())], w, h);
    println!(
        "accuracy against truth.csv: position RMSE {:.4} px, max {:.4} px, frame-corner max {:.4} px, rotation RMSE {:.4} deg{}",
        m.position_rmse,
        m.position_max,
        m.corner_max,
        m.rotation_rmse_deg,
        if closes {
            format!(", loop-closing error {:.4} px", m.final_error)
        } else {
            String::new()
        }
    );
    println!(
        "  {}, lost {}{}",
        if closes {
            format!("drift from start {:.5} px", m.drift)
        } else {
            format!(
                "final-frame error {:.4} px (the path does not close: no loop-closing figure)",
                m.final_error
            )
        },
        m.lost,
        m.first_lost
            .map(|k| format!(" (first at frame {k})"))
            .unwrap_or_default()
    );
}

/// `--refine`: the pose graph over the run's keyframes, then the mosaic re-rendered from every
/// frame at its refined pose (same pasting rule as the engine: tracked frames, every
/// `paste_every`-th, the first always).
fn refine_run(
    refiner: &mut Refiner,
    seq: &Sequence,
    pipeline: &mut FramePipeline,
    config: &EngineConfig,
    track: &[(Pose, TrackStatus)],
    spill_dir: &Path,
) -> anyhow::Result<(Vec<(Pose, TrackStatus)>, brushcam::mosaic::Canvas)> {
    let t0 = Instant::now();
    let refinement = refiner
        .refine()
        .with_context(|| format!("{}: refinement", seq.dir().display()))?;
    let solved = t0.elapsed();
    let refined: Vec<(Pose, TrackStatus)> = refinement
        .poses
        .iter()
        .zip(track)
        .map(|(p, t)| (*p, t.1))
        .collect();
    let t1 = Instant::now();
    let info = seq.info();
    let mosaic = &config.mosaic;
    let mut canvas = brushcam::mosaic::Canvas::new(mosaic.tile_size);
    // The re-rendered mosaic is as large as the run's: its cold tiles spill too.
    let budget = brushcam::session::spill::DEFAULT_RESIDENT_BYTES;
    brushcam::session::spill::spill_to(&mut canvas, spill_dir, budget)
        .with_context(|| format!("creating a tile spill file in {}", spill_dir.display()))?;
    let mut since_paste = 0u32;
    for (k, frame) in seq.frames().enumerate() {
        let Some(&(pose, status)) = refined.get(k) else {
            break;
        };
        // Corrupt frames were reported during the run.
        let Ok(frame) = frame else { continue };
        if !status.is_tracked() {
            continue;
        }
        since_paste += 1;
        if since_paste >= mosaic.paste_every || k == 0 {
            let converted = pipeline
                .process(&frame)
                .with_context(|| format!("frame {k} ({})", seq.frame_path(k).display()))?;
            canvas.paste(
                converted.rgb,
                info.width,
                info.height,
                pose,
                mosaic.blend,
                mosaic.feather_width,
            );
            since_paste = 0;
        }
    }
    println!(
        "refinement: {}; solved in {:.2} s, mosaic re-rendered in {:.2} s",
        refinement.report,
        solved.as_secs_f64(),
        t1.elapsed().as_secs_f64()
    );
    Ok((refined, canvas))
}

fn print_refined_accuracy(
    before: &[(Pose, TrackStatus)],
    after: &[(Pose, TrackStatus)],
    truth: &[Pose],
    w: u32,
    h: u32,
) {
    let (b, a) = (
        metrics::compare(before, truth, w, h),
        metrics::compare(after, truth, w, h),
    );
    let closes = path_closes(&truth[..truth.len().min(after.len())], w, h);
    println!(
        "refined against truth.csv: position RMSE {:.4} -> {:.4} px, max {:.4} -> {:.4} px, frame-corner max {:.4} -> {:.4} px, {} {:.4} -> {:.4} px",
        b.position_rmse,
        a.position_rmse,
        b.position_max,
        a.position_max,
        b.corner_max,
        a.corner_max,
        if closes { "loop-closing error" } else { "final-frame error" },
        b.final_error,
        a.final_error
    );
}
