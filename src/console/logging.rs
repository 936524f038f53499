//! `tracing` for the console: events go to an in-memory ring shown in the log pane and to a log
//! file, never to the terminal the TUI owns.

use std::collections::VecDeque;
use std::fmt::Write as _;
use std::fs::{File, OpenOptions};
use std::path::Path;
use std::sync::{Arc, Mutex};

use tracing::field::{Field, Visit};
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::layer::{Context, Layer, SubscriberExt};
use tracing_subscriber::util::SubscriberInitExt;

/// Lines kept for the pane.
pub const LOG_CAPACITY: usize = 500;

/// One event as the pane shows it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogLine {
    pub level: Level,
    pub text: String,
}

/// The pane's ring of recent events. Clone freely.
#[derive(Debug, Clone, Default)]
pub struct LogBuffer {
    lines: Arc<Mutex<VecDeque<LogLine>>>,
}

impl LogBuffer {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn push(&self, level: Level, text: String) {
        let mut l = self.lines.lock().unwrap_or_else(|e| e.into_inner());
        if l.len() >= LOG_CAPACITY {
            l.pop_front();
        }
        l.push_back(LogLine { level, text });
    }

    /// The newest `n` lines, oldest first.
    pub fn tail(&self, n: usize) -> Vec<LogLine> {
        let l = self.lines.lock().unwrap_or_else(|e| e.into_inner());
        l.iter().skip(l.len().saturating_sub(n)).cloned().collect()
    }

    pub fn len(&self) -> usize {
        self.lines.lock().unwrap_or_else(|e| e.into_inner()).len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A `tracing` layer that appends each event to a [`LogBuffer`].
pub struct PaneLayer {
    buffer: LogBuffer,
}

impl PaneLayer {
    pub fn new(buffer: LogBuffer) -> Self {
        PaneLayer { buffer }
    }
}

#[derive(Default)]
struct Fields {
    message: String,
    rest: String,
}

impl Visit for Fields {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            let _ = write!(self.message, "{value:?}");
        } else {
            let _ = write!(self.rest, " {}={value:?}", field.name());
        }
    }

    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "message" {
            self.message.push_str(value);
        } else {
            let _ = write!(self.rest, " {}={value}", field.name());
        }
    }
}

impl<S: Subscriber> Layer<S> for PaneLayer {
    fn on_event(&self, event: &Event<'_>, _ctx: Context<'_, S>) {
        let mut f = Fields::default();
        event.record(&mut f);
        self.buffer.push(
            *event.metadata().level(),
            format!("{}{}", f.message, f.rest),
        );
    }
}

/// Installs the console's subscriber: `filter` (env-filter syntax) to the pane and to `log_file`
/// (appended). Fails only when the file cannot be opened; a second install is ignored.
pub fn init(filter: &str, log_file: &Path) -> std::io::Result<LogBuffer> {
    if let Some(dir) = log_file.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let file: File = OpenOptions::new()
        .create(true)
        .append(true)
        .open(log_file)?;
    let buffer = LogBuffer::new();
    let env = tracing_subscriber::EnvFilter::try_new(filter)
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let file_layer = tracing_subscriber::fmt::layer()
        .with_ansi(false)
        .with_writer(Mutex::new(file));
    let _ = tracing_subscriber::registry()
        .with(env)
        .with(PaneLayer::new(buffer.clone()))
        .with(file_layer)
        .try_init();
    Ok(buffer)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layer_fills_ring_and_caps_it() {
        let buffer = LogBuffer::new();
        let sub = tracing_subscriber::registry().with(PaneLayer::new(buffer.clone()));
        tracing::subscriber::with_default(sub, || {
            tracing::warn!(feature = "gain", "set failed");
            for i in 0..LOG_CAPACITY + 5 {
                tracing::info!("line {i}");
            }
        });
        assert_eq!(buffer.len(), LOG_CAPACITY);
        let tail = buffer.tail(1);
        assert_eq!(tail[0].text, format!("line {}", LOG_CAPACITY + 4));
        let buffer2 = LogBuffer::new();
        let sub = tracing_subscriber::registry().with(PaneLayer::new(buffer2.clone()));
        tracing::subscriber::with_default(sub, || tracing::warn!(feature = "gain", "set failed"));
        assert_eq!(buffer2.tail(5)[0].text, "set failed feature=gain");
        assert_eq!(buffer2.tail(5)[0].level, Level::WARN);
    }
}
