//! `brushcam calibrate`: the guided white-target calibration, headless, printing each step's
//! result; or the list of saved profiles. The thesis' manual set-up (aperture, focus, polariser)
//! comes first: on a terminal each is confirmed with Enter; otherwise (or with `--skip-manual`)
//! each is printed and skipped with a note.

use std::io::{BufRead, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use rand::{Rng, SeedableRng};

use brushcam::calibration::profile::{default_dir, set_active};
use brushcam::calibration::{CalibrationProfile, Workflow, WorkflowOptions};
use brushcam::fsio;
use brushcam::geometry::Pose;
use brushcam::scanner::calibration::RigCamera;
use brushcam::scanner::rig::{LockstepOptions, Rig};

#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct CalibrateArgs {
    /// `target` (the printable checkerboard), `lens` (lens and px/mm from it) or `linearity`
    /// (the response test); without one, the white-target calibration.
    #[command(subcommand)]
    command: Option<CalibrateCommand>,
    /// Calibrate the simulated scanner (FO323C, or `webcam`) on a simulated paper stack.
    #[arg(long, num_args = 0..=1, default_missing_value = "fo323c", conflicts_with = "config")]
    mock: Option<String>,
    /// Device configuration file (`configs/devices/*.toml`): its [light] and [camera] tables.
    #[arg(long, value_name = "DEVICES")]
    config: Option<PathBuf>,
    /// White-target snapshots for the flat field.
    #[arg(long, default_value_t = 16)]
    snapshots: usize,
    /// The operator's fastest hand movement, mm/s (sets the exposure bound, Eq. 22).
    #[arg(long, value_name = "MM_S", default_value_t = 50.0)]
    max_speed: f64,
    /// Camera pixels per millimetre on the surface (the simulated cameras know theirs).
    #[arg(long)]
    px_per_mm: Option<f64>,
    /// Ceiling of the 99.9th percentile in step 3.
    #[arg(long, default_value_t = 250)]
    target: u8,
    /// Take a dark frame with the lights off before the snapshots.
    #[arg(long)]
    dark: bool,
    /// Seed of the simulated scanner.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Where to write the profile (a folder, or a .toml file); default: a new folder in the
    /// user's profile directory. Never overwritten.
    #[arg(long, value_name = "PROFILE")]
    output: Option<PathBuf>,
    /// Print the manual set-up steps (aperture, focus, polariser) without waiting for Enter,
    /// noting them as not confirmed (as a run without a terminal does).
    #[arg(long)]
    skip_manual: bool,
    /// Do not mark the new profile as the active one.
    #[arg(long)]
    no_activate: bool,
    /// Leave step 8 (directional light) out: the profile gets no `[directional]` table, and
    /// relief captures take their own white frames.
    #[arg(long)]
    no_directional: bool,
    /// List the profiles in the profile directory (or in --output) and exit.
    #[arg(long)]
    list: bool,
    /// Folder of camera quirk profiles, searched first; then the user's
    /// `~/.config/brushcam/cameras`, the installed `configs/cameras`, the built-in profiles.
    #[arg(long, value_name = "DIR")]
    profiles: Option<PathBuf>,
}

/// The calibrate subcommands.
#[derive(clap::Subcommand)]
enum CalibrateCommand {
    /// Write the printable checkerboard (SVG, true size in mm).
    Target(super::calibrate_lens::TargetArgs),
    /// Estimate the lens and px/mm from frames of the checkerboard and store them.
    Lens(super::calibrate_lens::LensArgs),
    /// The response-linearity test (thesis sec. 5.7): shutter doubled to saturation, light
    /// stepped; per-channel fit, onset of non-linearity, saturation; CSV and PNG plot.
    Linearity(super::linearity::LinearityArgs),
}

pub fn run(args: CalibrateArgs) -> anyhow::Result<ExitCode> {
    match args.command {
        Some(CalibrateCommand::Target(a)) => return super::calibrate_lens::run_target(a),
        Some(CalibrateCommand::Lens(a)) => return super::calibrate_lens::run_lens(a),
        Some(CalibrateCommand::Linearity(ref a)) => {
            super::init_stderr_logging("warn");
            super::linearity::run(a)?;
            return Ok(ExitCode::SUCCESS);
        }
        None => {}
    }
    super::init_stderr_logging("warn");
    if args.list {
        let dir = match &args.output {
            Some(d) => d.clone(),
            None => default_dir()?,
        };
        let active = brushcam::calibration::profile::active(&dir);
        for p in CalibrationProfile::list(&dir)? {
            let mark = if active.as_deref() == Some(p.path.as_path()) {
                "*"
            } else {
                " "
            };
            println!(
                "{mark} {}  {}  {}x{}  {}",
                p.created,
                p.camera,
                p.size.0,
                p.size.1,
                p.path.display()
            );
        }
        return Ok(ExitCode::SUCCESS);
    }
    super::remove_temporaries_on_signal();
    // The profile's files are checked before the calibration, not after it.
    if let Some(out) = &args.output {
        check_output(out, &args)?;
    }
    // The one rig, in lockstep (frames rendered when the workflow asks for them) with the
    // simulated controller in-process, looking at a white paper stack when simulated.
    let lockstep = LockstepOptions {
        white: true,
        pty_light: None,
    };
    let mut rig = match (&args.mock, &args.config) {
        (Some(model), _) => {
            Rig::lockstep_by_name(model, args.seed, &lockstep, args.profiles.as_deref())?
        }
        (None, Some(path)) => Rig::from_config_lockstep(path, false, true)?,
        (None, None) => anyhow::bail!("say which devices: --mock or --config DEVICES"),
    };
    let px_per_mm = if rig.is_simulated() {
        rig.px_per_mm
    } else {
        args.px_per_mm
            .context("a real camera needs --px-per-mm (camera pixels per mm on the surface)")?
    };
    let mock = rig.mock.clone();
    if let Some(c) = &mock {
        c.set_pose(Pose::new(1024.0, 1024.0, 0.0));
    }
    let options = WorkflowOptions {
        snapshots: args.snapshots,
        max_speed_mm_s: args.max_speed,
        px_per_mm: args.px_per_mm.unwrap_or(px_per_mm),
        p999_target: args.target,
        dark_frame: args.dark,
        output: args.output.clone(),
        // A simulated camera renders on request: nothing is in flight after a change.
        settle_frames: if mock.is_some() { 0 } else { 2 },
        directional: !args.no_directional,
        ..WorkflowOptions::default()
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.seed.wrapping_add(17));
    let mut mover = move |i: usize| match &mock {
        // The simulated operator puts the scanner somewhere new on the paper stack.
        Some(c) => c.set_pose(Pose::new(
            rng.gen_range(0.0..4096.0),
            rng.gen_range(0.0..4096.0),
            rng.gen_range(-3.1..3.1),
        )),
        None => eprintln!(
            "snapshot {}: move the scanner to a new place on the white target",
            i + 1
        ),
    };
    let mut wf = Workflow::new(options);
    manual_steps(&mut wf, &args)?;
    // One tick per workflow step (the flat field's snapshots are the long one), on a tty only.
    let bar = super::progress::bar(
        brushcam::calibration::workflow::Step::ALL.len() as u64,
        "steps",
    );
    bar.set_message("calibrate");
    let credits = RigCamera::credits_of(&rig);
    let mut camera = RigCamera::new(&mut rig.camera, credits);
    let done = wf.run_to_end(&mut camera, &mut rig.light, &mut mover, &mut |o| {
        bar.suspend(|| {
            println!("{}", o.step);
            for l in &o.lines {
                println!("    {l}");
            }
        });
        bar.inc(1);
    });
    bar.finish_and_clear();
    done.context("calibration")?;
    let saved = wf
        .data()
        .saved
        .clone()
        .context("the profile was not written")?;
    if !args.no_activate {
        let dir = default_dir()?;
        set_active(&dir, &saved)?;
        println!("active profile: {}", saved.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// The thesis' manual set-up, printed before the measured steps: each confirmed with Enter on a
/// terminal (`s` Enter skips it), or skipped with a note when nobody can answer.
fn manual_steps(wf: &mut Workflow, args: &CalibrateArgs) -> anyhow::Result<()> {
    let skip = if args.skip_manual {
        Some("--skip-manual")
    } else if !(std::io::stdin().is_terminal() && std::io::stdout().is_terminal()) {
        Some("non-interactive run")
    } else {
        None
    };
    let mut stdin = std::io::stdin().lock();
    while let Some(step) = wf.manual_step() {
        println!("{step}");
        println!("    {}", step.instruction());
        match skip {
            Some(reason) => wf.skip(reason),
            None => {
                print!("    Enter when done, s Enter to skip: ");
                std::io::stdout().flush().context("writing the prompt")?;
                let mut answer = String::new();
                let read = stdin.read_line(&mut answer).context("reading the answer")?;
                if read == 0 {
                    wf.skip("no answer: input closed");
                } else if answer.trim().eq_ignore_ascii_case("s") {
                    wf.skip("skipped by the operator");
                } else {
                    wf.confirm();
                }
            }
        }
        if let Some(r) = wf.manual_records().last() {
            println!("    {}", r.note);
        }
    }
    Ok(())
}

/// Checks, before any work, that a profile can be saved to `out`: its folder exists (or, for a
/// folder `out`, its parent does), none of its files exists, none is an input, and the folder
/// takes a file.
fn check_output(out: &Path, args: &CalibrateArgs) -> anyhow::Result<()> {
    let files = CalibrationProfile::files(out, args.dark);
    let is_toml = out.extension().is_some_and(|e| e == "toml") && !out.is_dir();
    let folder = files[0]
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
        .to_path_buf();
    let mut inputs = fsio::Inputs::default();
    inputs.files.extend(args.config.as_deref());
    if !is_toml && !folder.exists() {
        // A new profile folder, created by the save: its parent must take it.
        let parent = folder
            .parent()
            .filter(|d| !d.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        if !parent.is_dir() {
            anyhow::bail!(
                "--output {}: its folder {} does not exist",
                out.display(),
                parent.display()
            );
        }
        drop(fsio::AtomicFile::create(
            &parent.join(".brushcam-write-probe"),
        )?);
        return Ok(());
    }
    let refs: Vec<&Path> = files.iter().map(PathBuf::as_path).collect();
    fsio::check_distinct_outputs(&refs, &inputs, false).map_err(|e| {
        anyhow::anyhow!(
            "--output {}: {e}; a profile is never overwritten",
            out.display()
        )
    })?;
    drop(fsio::AtomicFile::create(&files[0])?);
    Ok(())
}
