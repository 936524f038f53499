//! `brushcam console`: the terminal instrument console, on the simulated scanner by default or on
//! the devices of a configuration file.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

use brushcam::console::app::{App, AppOptions};
use brushcam::console::color::ColorMode;
use brushcam::console::devices::{MockModel, MockSheet, Rig, RigOptions};
use brushcam::console::graphics::{GraphicsState, PreviewChoice};
use brushcam::console::session::default_sessions_dir;
use brushcam::mosaic::EngineConfig;

#[derive(clap::Args)]
pub struct ConsoleArgs {
    /// Device configuration file (`configs/devices/*.toml`); default: the simulated scanner.
    #[arg(long, value_name = "DEVICES")]
    config: Option<PathBuf>,
    /// Folder the sessions are saved in (default: <data dir>/brushcam/sessions).
    #[arg(long, value_name = "DIR")]
    sessions: Option<PathBuf>,
    /// Engine configuration (`configs/engine.toml` format); default: the built-in defaults.
    #[arg(long, value_name = "FILE")]
    engine_config: Option<PathBuf>,
    /// Simulated camera model: `fo323c` (1024x768 Bayer) or `webcam` (320x240 YUV420P).
    #[arg(long, default_value = "fo323c", value_name = "MODEL")]
    mock_camera: String,
    /// The simulated scanner's sheet: `document` (the printed page) or `relief` (embossed paper
    /// lit by each segment with the grazing-light model: the relief capture, `d`).
    #[arg(long, default_value = "document", value_name = "SHEET")]
    mock_sheet: String,
    /// Start the simulated scanner on its scripted raster path instead of key steering.
    #[arg(long)]
    scripted: bool,
    /// Colours: `auto` (truecolor if COLORTERM says so), `truecolor` or `256`.
    #[arg(long, default_value = "auto")]
    colors: String,
    /// Preview drawing: `auto` (kitty graphics or sixel if the terminal answers that it speaks
    /// one, else half-blocks), `halfblock`, `kitty` or `sixel`; `b` cycles at run time.
    #[arg(long, default_value = "auto", value_name = "MODE")]
    preview: String,
    /// Log file (default: <data dir>/brushcam/console.log).
    #[arg(long, value_name = "FILE")]
    log_file: Option<PathBuf>,
    /// Seed of the simulated surface and sensor noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Seconds between checkpoints of a scan's crash-safe session (journal and mosaic tiles in
    /// the sessions folder; `brushcam recover` or the next start restores a killed scan).
    #[arg(long, value_name = "SECONDS", default_value_t = 3.0)]
    checkpoint_every: f64,
}

pub fn run(args: ConsoleArgs, log: &str) -> anyhow::Result<ExitCode> {
    let data = dirs::data_dir()
        .unwrap_or_else(|| PathBuf::from("."))
        .join("brushcam");
    let log_file = args.log_file.unwrap_or_else(|| data.join("console.log"));
    let buffer = brushcam::console::logging::init(log, &log_file)
        .with_context(|| format!("cannot open the log file {}", log_file.display()))?;
    let color_mode = match args.colors.as_str() {
        "auto" => ColorMode::detect(),
        other => ColorMode::from_name(other)
            .with_context(|| format!("--colors {other}: expected auto, truecolor or 256"))?,
    };
    let preview = PreviewChoice::from_name(&args.preview).with_context(|| {
        format!(
            "--preview {}: expected auto, halfblock, kitty or sixel",
            args.preview
        )
    })?;
    let model = MockModel::from_name(&args.mock_camera).with_context(|| {
        format!(
            "--mock-camera {}: expected fo323c or webcam",
            args.mock_camera
        )
    })?;
    let sheet = MockSheet::from_name(&args.mock_sheet).with_context(|| {
        format!(
            "--mock-sheet {}: expected document or relief",
            args.mock_sheet
        )
    })?;
    let engine = match &args.engine_config {
        Some(p) => EngineConfig::load(p)?,
        None => EngineConfig::default(),
    };
    let options = RigOptions {
        model,
        seed: args.seed,
        paced: true,
        profiles: None,
        scripted: args.scripted,
        sheet,
    };
    let rig = match &args.config {
        Some(path) => Rig::from_config(path, &options)?,
        None => Rig::simulated(&options)?,
    };
    tracing::info!(devices = %rig.description, log = %log_file.display(), "console starting");
    let mut app = App::new(
        rig,
        AppOptions {
            sessions: args.sessions.unwrap_or_else(default_sessions_dir),
            engine,
            color_mode,
            calibration: brushcam::calibration::profile::default_dir().ok(),
        },
        buffer,
    );
    app.state.graphics = GraphicsState::new(preview);
    if !(args.checkpoint_every > 0.0 && args.checkpoint_every <= 3600.0) {
        anyhow::bail!(
            "--checkpoint-every {}: expected more than 0, at most 3600 seconds",
            args.checkpoint_every
        );
    }
    app.set_checkpoint_every(std::time::Duration::from_secs_f64(args.checkpoint_every));
    // Before the engine starts: a signal from here on is an orderly shutdown.
    let signals = brushcam::console::run::ExitSignals::install()?;
    app.start_engine()?;
    let result = brushcam::console::run::run(&mut app, Some(&signals));
    match &result {
        // Nothing the operator made is lost: unsaved work is saved before the engine stops.
        Ok(Some(sig)) => app.save_on_signal(*sig),
        // The terminal failed (a write to a closed one): no one to ask either.
        Err(e) => {
            tracing::error!("console: {e}");
            app.save_on_signal(0);
        }
        Ok(None) => {}
    }
    let last = app.state.last_save.clone();
    // Final checkpoint (the engine finishes the open session), lights to their safe levels.
    app.shutdown();
    let removed = brushcam::fsio::remove_pending_temporaries();
    if removed > 0 {
        tracing::warn!(removed, "unfinished temporaries removed on exit");
    }
    let signal = result?;
    // After a hang-up there is no terminal: the last words may go nowhere, but never panic
    // (println! would).
    let mut out = std::io::stdout();
    if let Some(dir) = last {
        let _ = writeln!(out, "last session saved in {}", dir.display());
    }
    if let Some(sig) = signal {
        let _ = writeln!(out, "stopped by signal {sig}; lights at their safe levels");
        return Ok(ExitCode::from(128u8.saturating_add(sig as u8)));
    }
    Ok(ExitCode::SUCCESS)
}
