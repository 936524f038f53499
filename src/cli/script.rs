//! `brushcam script`: runs device test scripts (format: `tests/scripts/README.md`) on the
//! simulated scanner or the devices of a configuration file, a line per step, optionally writing
//! a JUnit XML report. Exits non-zero on the first failed expectation (with `--keep-going`, after
//! every script has run). The report is written on every way out: a parse error, a missing file,
//! bad options, SIGINT or SIGTERM (then the exit status is 128 + the signal).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;

use anyhow::{bail, Context};

use brushcam::fsio;
use brushcam::mosaic::EngineConfig;
use brushcam::script::parse::ConnectTarget;
use brushcam::script::{
    fresh_run_dir, junit, RunOptions, Runner, ScriptReport, StepOutcome, StepStatus,
};

/// Without `--out`, each script's outputs go to a fresh `script-runs/SCRIPT-N/` in the current
/// folder, so a second run never finds the first one's files.
const RUNS_DIR: &str = "script-runs";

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
    /// Folder that relative output paths (grab, sessions, saves, calibration profiles) are
    /// taken from; default: a fresh `script-runs/SCRIPT-N/` in the current folder per script.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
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

/// Exit status of a run stopped by a signal: 128 + the signal's number, as shells report it.
fn signal_exit(signal: usize) -> ExitCode {
    ExitCode::from(128u8.saturating_add(signal.min(127) as u8))
}

/// SIGINT and SIGTERM set `cancel` to their number, so the runner stops at the next frame and
/// the report is still written; a second signal ends the process at once.
fn catch_signals(cancel: &Arc<AtomicUsize>) -> anyhow::Result<()> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let again = Arc::new(AtomicBool::new(false));
    for signal in [SIGINT, SIGTERM] {
        // Registered before the flag that arms it: the first signal only arms it.
        signal_hook::flag::register_conditional_shutdown(signal, 128 + signal, again.clone())
            .context("installing the signal handler")?;
        signal_hook::flag::register(signal, again.clone())
            .context("installing the signal handler")?;
        signal_hook::flag::register_usize(signal, cancel.clone(), signal as usize)
            .context("installing the signal handler")?;
    }
    Ok(())
}

pub fn run(args: ScriptArgs) -> anyhow::Result<ExitCode> {
    let cancel = Arc::new(AtomicUsize::new(0));
    catch_signals(&cancel)?;
    if let Some(report) = &args.report {
        // The report must never replace a script it reports on.
        for f in &args.files {
            if same_file(report, f) {
                bail!(
                    "--report {} is one of the scripts; choose another file",
                    report.display()
                );
            }
        }
    }
    let mut reports = Vec::new();
    let result = run_scripts(&args, &cancel, &mut reports);
    if let Err(e) = &result {
        // Whatever stopped the run before a script could start is in the report too.
        if !reports.iter().any(|r| !r.passed()) {
            reports.push(ScriptReport::unrunnable(
                Path::new("brushcam script"),
                0,
                format!("{e:#}"),
            ));
        }
    }
    if let Some(path) = &args.report {
        let written = fsio::write_atomic(path, junit::render(&reports).as_bytes())
            .with_context(|| format!("cannot write the report {}", path.display()));
        if let Err(e) = written {
            return Err(match result {
                Err(first) => first.context(format!("{e:#}")),
                Ok(_) => e,
            });
        }
    }
    let ok = result?;
    Ok(match cancel.load(Ordering::SeqCst) {
        0 if ok => ExitCode::SUCCESS,
        0 => ExitCode::FAILURE,
        signal => signal_exit(signal),
    })
}

fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

/// Parses every script, then runs them; the reports of the scripts run (or that failed to
/// parse) land in `reports` whatever happens. `Ok(passed)` unless something stopped the run.
fn run_scripts(
    args: &ScriptArgs,
    cancel: &Arc<AtomicUsize>,
    reports: &mut Vec<ScriptReport>,
) -> anyhow::Result<bool> {
    // Every file is parsed before anything runs: a typo in the third script must not leave the
    // devices half-way through the first.
    let mut scripts = Vec::new();
    let mut first_error = None;
    for f in &args.files {
        match brushcam::script::load(f) {
            Ok(s) => scripts.push(s),
            Err(e) => {
                reports.push(ScriptReport::unrunnable(f, e.line, e.to_string()));
                first_error.get_or_insert(e);
            }
        }
    }
    if let Some(e) = first_error {
        return Err(e.into());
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
            sheet: brushcam::scanner::rig::MockSheet::Document,
        },
        (None, None) => ConnectTarget::default(),
    };
    let options = RunOptions {
        connect,
        engine,
        keep_going: args.keep_going,
        cancel: Some(cancel.clone()),
        ..RunOptions::default()
    };
    let mut ok = true;
    for script in &scripts {
        if cancel.load(Ordering::SeqCst) != 0 {
            break;
        }
        let name = script.path.display().to_string();
        let work_dir = match &args.out {
            Some(dir) => dir.clone(),
            None => fresh_run_dir(Path::new(RUNS_DIR), &script.path).with_context(|| {
                format!("cannot create a run folder for {name} under {RUNS_DIR}/")
            })?,
        };
        println!("outputs of {name}: {}", work_dir.display());
        let mut runner = Runner::new(RunOptions {
            work_dir,
            ..options.clone()
        });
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
    Ok(ok)
}
