//! `brushcam calibrate target` (the printable checkerboard) and `brushcam calibrate lens` (the
//! lens and px/mm from frames of it: the simulated scanner's, or a recorded sequence folder's),
//! stored into a calibration profile's `[lens]` and `px_per_mm` and/or a lens-only TOML file.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;

use brushcam::calibration::lens::{
    calibrate, printable, store, Checkerboard, DetectOptions, FitOptions, LensCalibration,
};
use brushcam::calibration::profile::{active, default_dir, PROFILE_FILE};
use brushcam::fsio;
use brushcam::imaging::{DemosaicMethod, FramePipeline, LensModel};
use brushcam::scanner::rig::{LockstepOptions, Rig};

/// The board, as every lens subcommand takes it.
#[derive(clap::Args, Debug, Clone)]
pub struct BoardArgs {
    /// Squares across (inner corners: one fewer).
    #[arg(long, default_value_t = Checkerboard::DEFAULT.squares_x)]
    squares_x: u32,
    /// Squares down.
    #[arg(long, default_value_t = Checkerboard::DEFAULT.squares_y)]
    squares_y: u32,
    /// Side of a square, mm.
    #[arg(long, default_value_t = Checkerboard::DEFAULT.square_mm)]
    square_mm: f64,
}

impl BoardArgs {
    fn board(&self) -> anyhow::Result<Checkerboard> {
        let b = Checkerboard {
            squares_x: self.squares_x,
            squares_y: self.squares_y,
            square_mm: self.square_mm,
        };
        b.validate()?;
        Ok(b)
    }
}

#[derive(clap::Args, Debug)]
pub struct TargetArgs {
    /// The SVG file to write (its size is in mm: print at 100 %).
    #[arg(long, value_name = "FILE")]
    output: PathBuf,
    /// Overwrite an existing file.
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    board: BoardArgs,
}

#[derive(clap::Args, Debug)]
pub struct LensArgs {
    /// Calibrate on the simulated scanner (FO323C, or `webcam`) looking at the simulated target.
    #[arg(long, num_args = 0..=1, default_missing_value = "fo323c", conflicts_with = "frames")]
    mock: Option<String>,
    /// A recorded sequence folder (`camera grab --frames N`) of the target, one view a frame.
    #[arg(long, value_name = "DIR")]
    frames: Option<PathBuf>,
    /// Views of the target on the simulated scanner.
    #[arg(long, default_value_t = 9)]
    views: usize,
    /// Calibration profile to store into (a name in the profile directory, a folder or a
    /// .toml file); default: the active profile, if any.
    #[arg(long, value_name = "PROFILE")]
    profile: Option<String>,
    /// Also (or instead) write the lens and px/mm to this lens-only TOML file.
    #[arg(long, value_name = "FILE")]
    output: Option<PathBuf>,
    /// Overwrite --output if it exists.
    #[arg(long)]
    force: bool,
    /// Focal length the coefficients are expressed against, px (default: the profile's lens, else
    /// the frame width; it changes the coefficients' scale, not the correction).
    #[arg(long, value_name = "PX")]
    focal: Option<f64>,
    /// Hold k3 at 0 (small squares, few views).
    #[arg(long)]
    no_k3: bool,
    /// Seed of the simulated scanner.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[command(flatten)]
    board: BoardArgs,
}

pub fn run_target(args: TargetArgs) -> anyhow::Result<ExitCode> {
    super::init_stderr_logging("warn");
    let board = args.board.board()?;
    if args.output.exists() && !args.force {
        anyhow::bail!(
            "--output {} exists; add --force to overwrite it",
            args.output.display()
        );
    }
    fsio::write_atomic(&args.output, printable::svg(&board).as_bytes())?;
    let (c, r) = board.inner();
    println!(
        "wrote {}: checkerboard {board}, {c} x {r} = {} inner corners; print at 100 % and check a square measures {} mm",
        args.output.display(),
        c * r,
        board.square_mm
    );
    Ok(ExitCode::SUCCESS)
}

/// Where `--profile` (or the active profile) points: the profile's TOML file.
fn profile_path(name: Option<&str>) -> anyhow::Result<Option<PathBuf>> {
    let path = match name {
        Some(n) => {
            let p = PathBuf::from(n);
            if p.exists() || n.contains('/') || n.ends_with(".toml") {
                p
            } else {
                default_dir()?.join(n)
            }
        }
        None => match default_dir().ok().and_then(|d| active(&d)) {
            Some(p) => p,
            None => return Ok(None),
        },
    };
    let toml = if path.is_dir() {
        path.join(PROFILE_FILE)
    } else {
        path
    };
    if !toml.is_file() {
        anyhow::bail!(
            "calibration profile {} does not exist (run `brushcam calibrate` first, or give --output for a lens-only file)",
            toml.display()
        );
    }
    Ok(Some(toml))
}

pub fn run_lens(args: LensArgs) -> anyhow::Result<ExitCode> {
    super::init_stderr_logging("warn");
    super::remove_temporaries_on_signal();
    let board = args.board.board()?;
    let profile = profile_path(args.profile.as_deref())?;
    if profile.is_none() && args.output.is_none() {
        anyhow::bail!("no active calibration profile: say where to store the lens with --profile PROFILE or --output FILE");
    }
    if let Some(out) = &args.output {
        if out.exists() && !args.force {
            anyhow::bail!(
                "--output {} exists; add --force to overwrite it",
                out.display()
            );
        }
    }
    let profile_text = match &profile {
        Some(p) => {
            Some(std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?)
        }
        None => None,
    };
    // The profile's own lens sets the focal length and centre the coefficients are held at.
    let prior = match (&profile, &profile_text) {
        (Some(p), Some(t)) => {
            let tables: toml::Table = t
                .parse()
                .with_context(|| format!("{} is not TOML", p.display()))?;
            store::from_tables(&tables, &p.display().to_string())
                .map_err(anyhow::Error::msg)?
                .0
        }
        _ => None,
    };
    let (frames, width, height, truth) = match (&args.mock, &args.frames) {
        (Some(model), _) => {
            let lockstep = LockstepOptions {
                white: false,
                pty_light: None,
            };
            let mut rig = Rig::lockstep_by_name(model, args.seed, &lockstep, None)?;
            let views = brushcam::scanner::lens::simulated_target_views(
                &mut rig, &board, args.views, args.seed,
            )?;
            let truth = views.true_lens.zip(views.true_px_per_mm);
            (views.frames, views.width, views.height, truth)
        }
        (None, Some(dir)) => {
            let (f, w, h) = sequence_frames(dir)?;
            (f, w, h, None)
        }
        (None, None) => {
            anyhow::bail!("say where the target's frames come from: --mock or --frames DIR")
        }
    };
    let options = FitOptions {
        focal_px: args.focal.or(prior.map(|l| l.fx)),
        principal: prior.map(|l| (l.cx, l.cy)),
        fit_k3: !args.no_k3,
        ..FitOptions::default()
    };
    let refs: Vec<&[u8]> = frames.iter().map(|f| f.as_slice()).collect();
    let cal = calibrate(
        &refs,
        width,
        height,
        &board,
        &DetectOptions::default(),
        &options,
    )?;
    print_result(&cal, truth.as_ref());
    let created = humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string();
    if let (Some(p), Some(text)) = (&profile, &profile_text) {
        let origin = p.display().to_string();
        let new = store::apply_to_profile_text(text, &cal, &created, &origin)?;
        fsio::write_atomic(p, new.as_bytes())?;
        println!("stored [lens] and px_per_mm in {}", p.display());
    }
    if let Some(out) = &args.output {
        let text = store::apply_to_profile_text("", &cal, &created, &out.display().to_string())?;
        fsio::write_atomic(out, text.as_bytes())?;
        println!("wrote {}", out.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn print_result(cal: &LensCalibration, truth: Option<&(LensModel, f64)>) {
    let l = &cal.lens;
    println!(
        "lens from {} views ({} rejected) of {}: reprojection RMS {:.3} px (max {:.3}; {:.3} px without the correction), {} iterations",
        cal.views.len(),
        cal.rejected.len(),
        cal.board,
        cal.rms_px,
        cal.max_px,
        cal.rms_uncorrected_px,
        cal.iterations
    );
    for r in &cal.rejected {
        println!("  rejected: {r}");
    }
    println!(
        "opencv_radial fx {} fy {} cx {} cy {} (held) k1 {:.6} k2 {:.6} p1 {:.7} p2 {:.7} k3 {:.6}",
        l.fx, l.fy, l.cx, l.cy, l.k1, l.k2, l.p1, l.p2, l.k3
    );
    println!(
        "standard errors: k1 {:.2e} k2 {:.2e} p1 {:.2e} p2 {:.2e} k3 {:.2e}",
        cal.std_err[0], cal.std_err[1], cal.std_err[2], cal.std_err[3], cal.std_err[4]
    );
    println!("px/mm {:.4}", cal.px_per_mm);
    if let Some((lens, px_per_mm)) = truth {
        println!(
            "simulator's truth: k1 {} k2 {} p1 {} p2 {} (fx {}), px/mm {}: the corrections differ by at most {:.3} px over the frame, px/mm by {:+.3} %",
            lens.k1,
            lens.k2,
            lens.p1,
            lens.p2,
            lens.fx,
            px_per_mm,
            cal.max_difference(lens),
            100.0 * (cal.px_per_mm / px_per_mm - 1.0)
        );
    }
}

/// Every frame of a recorded sequence folder, gray, with the frame size.
fn sequence_frames(dir: &Path) -> anyhow::Result<(Vec<Vec<u8>>, u32, u32)> {
    let seq = brushcam::sequence::Sequence::open(dir)
        .with_context(|| format!("opening sequence {}", dir.display()))?;
    let info = seq.info().clone();
    let mut pipeline = FramePipeline::new(DemosaicMethod::Bilinear, None);
    let mut frames = Vec::with_capacity(seq.len());
    for frame in seq.frames() {
        let frame = frame?;
        frames.push(pipeline.process_gray(&frame)?.gray.to_vec());
    }
    Ok((frames, info.width, info.height))
}
