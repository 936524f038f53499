//! Subcommands of the binary: argument parsing and the `anyhow` edge over the library.

pub mod calibrate;
pub mod calibrate_lens;
pub mod camera;
pub mod camera_modes;
pub mod console;
pub mod light;
pub mod linearity;
pub mod mosaic;
pub mod progress;
pub mod recover;
pub mod relief;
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

/// Installs a SIGINT/SIGTERM handler for the commands that write files: it removes every
/// temporary still being written (so an interrupted run leaves its folder as it found it) and
/// exits with 128 + the signal's number. Once per process; a failure to install is logged.
pub fn remove_temporaries_on_signal() {
    use signal_hook::consts::{SIGINT, SIGTERM};
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let mut signals = match signal_hook::iterator::Signals::new([SIGINT, SIGTERM]) {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!("no signal handler (temporaries may be left on Ctrl-C): {e}");
                return;
            }
        };
        let spawned = std::thread::Builder::new()
            .name("signals".into())
            .spawn(move || {
                if let Some(sig) = signals.forever().next() {
                    eprintln!("interrupted (signal {sig}): removing unfinished output files");
                    brushcam::fsio::remove_pending_temporaries_and_exit(128 + sig);
                }
            });
        if let Err(e) = spawned {
            tracing::warn!("no signal handler thread: {e}");
        }
    });
}
