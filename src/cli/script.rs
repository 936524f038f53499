//! `brushcam script`: runs device test scripts (format: `tests/scripts/README.md`) on the
//! simulated scanner or the devices of a configuration file, a line per step, optionally writing
//! a JUnit XML report. Exits non-zero on the first failed expectation (with `--keep-going`, after
//! every script has run).

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

use brushcam::mosaic::EngineConfig;
use brushcam::script::parse::ConnectTarget;
use brushcam::script::{junit, RunOptions, Runner, StepOutcome, StepStatus};

#[derive(clap::Args)]
pub struct ScriptArgs {
    /// Script files.
    #[arg(required = true, value_name = "FILE")]
    files: Vec<PathBuf>,
    /// Run on the simulated scanner (the default), optionally naming its camera: webcam, fo323c.
    #[arg(long, value_name = "MODEL", num_args = 0..=1, default_missing_value = "webcam", conflicts_with = "config")]
    mock: Option<String>,
    /// Run on the devices of this configuration file (`configs/devices/*.toml`).
    #[arg(long, value_name = "DEVICES")]
    config: Option<PathBuf>,
    /// Write a JUnit XML report here.
    #[arg(long, value_name = "FILE")]
    report: Option<PathBuf>,
    /// Carry on after a failed expectation; exit non-zero at the end.
    #[arg(long)]
    keep_going: bool,
    /// Folder that relative output paths (grab, sessions, saves) are taken from.
    #[arg(long, value_name = "DIR", default_value = ".")]
    out: PathBuf,
    /// Engine configuration (`configs/engine.toml` format).
    #[arg(long, value_name = "FILE")]
    engine_config: Option<PathBuf>,
}

fn print_step(file: &str, s: &StepOutcome) {
    let tag = match s.status {
        StepStatus::Passed => "ok  ",
        StepStatus::Failed => "FAIL",
        StepStatus::Error => "ERR ",
        StepStatus::Skipped => "skip",
    };
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{tag} {file}:{} {}  -- {}", s.line, s.text, s.message);
    let _ = out.flush();
}

pub fn run(args: ScriptArgs) -> anyhow::Result<ExitCode> {
    // Every file is parsed before anything runs: a typo in the third script must not leave the
    // devices half-way through the first.
    let mut scripts = Vec::new();
    for f in &args.files {
        scripts.push(brushcam::script::load(f)?);
    }
    let engine = match &args.engine_config {
        Some(p) => EngineConfig::load(p)?,
        None => EngineConfig::default(),
    };
    let connect = match (&args.config, &args.mock) {
        (Some(p), _) => ConnectTarget::Config(p.clone()),
        (None, Some(model)) => ConnectTarget::Mock {
            model: model.clone(),
            seed: 1,
            white: false,
        },
        (None, None) => ConnectTarget::default(),
    };
    let options = RunOptions {
        connect,
        engine,
        work_dir: args.out.clone(),
        keep_going: args.keep_going,
        ..RunOptions::default()
    };
    let mut reports = Vec::new();
    let mut ok = true;
    for script in &scripts {
        let name = script.path.display().to_string();
        let mut runner = Runner::new(options.clone());
        let report = runner.run(script, &mut |s| print_step(&name, s));
        drop(runner);
        let passed = report.passed();
        println!(
            "{} {name}: {} steps in {:.1} s",
            if passed { "PASSED" } else { "FAILED" },
            report.steps.len(),
            report.duration.as_secs_f64()
        );
        ok &= passed;
        reports.push(report);
        if !passed && !args.keep_going {
            break;
        }
    }
    if let Some(path) = &args.report {
        std::fs::write(path, junit::render(&reports))
            .with_context(|| format!("cannot write the report {}", path.display()))?;
    }
    Ok(if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}
