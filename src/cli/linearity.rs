//! `brushcam calibrate linearity`: the response-linearity test (thesis sec. 5.7, Fig. 16) on
//! the white target. The shutter is doubled from a short start until the response saturates,
//! then the light level is stepped at a fixed shutter; each channel's mean response is fitted
//! ([`brushcam::calibration::linearity`]; the run is [`brushcam::scanner::linearity`]) and
//! `linearity.csv` and `linearity.png` are written to the output folder
//! ([`brushcam::output::linearity`], never over existing files without `--force`).

use std::path::PathBuf;

use anyhow::{bail, Context};

use brushcam::calibration::linearity::Sample;
use brushcam::geometry::Pose;
use brushcam::output::linearity::{self as linearity_files, LinearityData};
use brushcam::scanner::linearity::{self, LinearityPlan, Sweep};
use brushcam::scanner::rig::{LockstepOptions, Rig};

#[derive(clap::Args)]
pub struct LinearityArgs {
    /// The simulated scanner (FO323C, or `webcam`) on its white target.
    #[arg(long, num_args = 0..=1, default_missing_value = "fo323c")]
    mock: Option<String>,
    /// Device configuration file (`configs/devices/*.toml`); put the scanner on a white target.
    #[arg(long, value_name = "DEVICES", conflicts_with = "mock")]
    config: Option<PathBuf>,
    /// Folder for linearity.csv and linearity.png.
    #[arg(long)]
    output: PathBuf,
    /// Replace linearity.csv and linearity.png if they exist.
    #[arg(long)]
    force: bool,
    /// The first exposure, microseconds; each step doubles it.
    #[arg(long, default_value_t = 50.0)]
    start_us: f64,
    /// Light level (0..15) of the four square segments during the shutter sweep.
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u8).range(1..=15))]
    level: u8,
    /// Seed of the simulated scanner.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

pub fn run(args: &LinearityArgs) -> anyhow::Result<()> {
    if !(args.start_us.is_finite() && args.start_us > 0.0) {
        bail!("--start-us {}: expected a positive exposure", args.start_us);
    }
    // Refused before anything is measured.
    linearity_files::check(&args.output, args.force)?;
    let lockstep = LockstepOptions {
        white: true,
        pty_light: None,
    };
    let mut rig = match (&args.mock, &args.config) {
        (Some(model), _) => Rig::lockstep_by_name(model, args.seed, &lockstep, None)?,
        (None, Some(path)) => Rig::from_config_lockstep(path, false, true)?,
        (None, None) => bail!("say which devices: --mock or --config DEVICES"),
    };
    if let Some(c) = &rig.mock {
        c.set_pose(Pose::new(1024.0, 1024.0, 0.0));
    }
    let plan = LinearityPlan {
        level: args.level,
        start_s: args.start_us * 1e-6,
    };
    println!("shutter sweep at light level {}:", plan.level);
    let mut last = Sweep::Shutter;
    let run = linearity::run(&mut rig, &plan, &mut |sweep, s| {
        if sweep != last {
            println!("light steps:");
            last = sweep;
        }
        println!("  {}", sample_text(s));
    })
    .context("the linearity test")?;
    println!(
        "light steps were taken at shutter {:.3} ms",
        run.light_shutter_s * 1e3
    );
    println!("shutter (s):");
    for l in run.report.lines("s") {
        println!("  {l}");
    }
    match &run.light_report {
        Ok(r) => {
            println!("light (level):");
            for l in r.lines("level") {
                println!("  {l}");
            }
        }
        Err(e) => println!("light steps not analysed: {e}"),
    }
    let data = LinearityData {
        shutter: &run.shutter,
        report: &run.report,
        light: &run.light,
        light_report: run.light_report.as_ref().ok(),
    };
    let [csv, png] = linearity_files::write(&args.output, &data, args.force)?;
    println!("wrote {} and {}", csv.display(), png.display());
    Ok(())
}

fn sample_text(s: &Sample) -> String {
    let m: Vec<String> = s
        .means
        .iter()
        .map(|m| m.map_or("-".into(), |v| format!("{v:6.1}")))
        .collect();
    format!("{:>10.6}  R {}  G {}  B {}", s.x, m[0], m[1], m[2])
}
