//! Subcommands of the binary: argument parsing and the `anyhow` edge over the library.

pub mod calibrate;
pub mod camera;
pub mod console;
pub mod light;
pub mod mosaic;
pub mod progress;
pub mod recover;
pub mod script;
pub mod simulate;

/// Logs to stderr for the headless subcommands.
pub fn init_stderr_logging(filter: &str) {
    let filter = tracing_subscriber::EnvFilter::try_new(filter)
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}
