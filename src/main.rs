//! The `brushcam` command line: one subcommand per job, each in its own module under `cli/`.

mod cli;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "brushcam",
    version,
    about = "Hand-held planar-surface scanner: console, mosaicking engine and device tools"
)]
struct Cli {
    /// Log filter (tracing env-filter syntax), e.g. `info` or `brushcam=debug`.
    #[arg(long, global = true, default_value = "info")]
    log: String,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The terminal instrument console (simulated devices unless --config is given).
    Console(cli::console::ConsoleArgs),
    /// Render a simulated sequence with its ground truth.
    Simulate(cli::simulate::SimulateArgs),
    /// Run the mosaicking engine over a recorded sequence.
    Mosaic(cli::mosaic::MosaicArgs),
    /// Talk to the LED light controller.
    Light(cli::light::LightArgs),
    /// List, inspect, set and grab from cameras.
    Camera(cli::camera::CameraArgs),
    /// Guided white-target calibration, headless.
    Calibrate(cli::calibrate::CalibrateArgs),
    /// Run device test scripts.
    Script(cli::script::ScriptArgs),
    /// A relief map (albedo, normals, heights) from frames lit by each segment in turn.
    Relief(cli::relief::ReliefArgs),
    /// Recover a scan session after a crash.
    Recover(cli::recover::RecoverArgs),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        // The console owns the terminal and routes logs to its own pane and file.
        Command::Console(args) => cli::console::run(args, &cli.log),
        command => {
            cli::init_stderr_logging(&cli.log);
            match command {
                Command::Console(_) => unreachable!("handled above"),
                Command::Simulate(a) => cli::simulate::run(a),
                Command::Mosaic(a) => cli::mosaic::run(a),
                Command::Light(a) => cli::light::run(a),
                Command::Relief(a) => cli::relief::run(a),
                Command::Camera(a) => cli::camera::run(a),
                Command::Calibrate(a) => cli::calibrate::run(a),
                Command::Script(a) => cli::script::run(a),
                Command::Recover(a) => cli::recover::run(a),
            }
        }
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
