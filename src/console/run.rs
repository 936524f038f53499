//! The terminal loop: raw mode and the alternate screen (restored on exit, on error and on panic),
//! input read without blocking the engine, and a redraw at most ~30 times a second, each draw
//! wrapped in synchronized output so the terminal shows whole frames only. An idle console
//! (paused, nothing open, no device work, no key for a while) is redrawn ten times a second;
//! a key brings the full rate back at once.
//!
//! SIGINT, SIGTERM and SIGHUP end the loop like a quit ([`ExitSignals`]): the caller then saves
//! unsaved work, writes the final checkpoint, sets the lights safe and the terminal is restored.
//! A second signal while that runs exits at once. A terminal that hangs up ends the loop as a
//! SIGHUP does, even when no signal reaches the console ([`super::tty`]).

use std::io::{self, Stdout, Write};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crossterm::event::{self, Event, KeyEventKind};
use crossterm::terminal::{
    self, BeginSynchronizedUpdate, EndSynchronizedUpdate, EnterAlternateScreen,
    LeaveAlternateScreen,
};
use crossterm::{cursor, execute};
use ratatui::backend::CrosstermBackend;
use ratatui::Terminal;

use super::app::App;
use super::tty::{Input, TtyWatch};
use super::ui::Ui;
use super::ConsoleError;

/// Shortest time between two draws (~30 Hz).
pub const FRAME_PERIOD: Duration = Duration::from_millis(33);

/// Time between two draws of an idle console (~10 Hz; see [`App::needs_full_rate`]): what it
/// shows then changes at most ten times a second (the paused engine's live view and histogram,
/// the rates), so drawing it thirty times was two thirds of the UI thread's work for nothing.
pub const IDLE_FRAME_PERIOD: Duration = Duration::from_millis(100);

/// How long after the last key the console keeps the full rate.
const IDLE_AFTER: Duration = Duration::from_secs(2);

fn term_err(e: io::Error) -> ConsoleError {
    ConsoleError::Terminal {
        message: e.to_string(),
    }
}

/// Puts the terminal back: raw mode off, main screen, cursor shown. Safe to call twice.
pub fn restore_terminal() {
    let _ = terminal::disable_raw_mode();
    let mut out = io::stdout();
    let _ = execute!(
        out,
        EndSynchronizedUpdate,
        LeaveAlternateScreen,
        cursor::Show
    );
    let _ = out.flush();
}

/// Restores the terminal before the default panic message is printed (bottom's pattern), so a
/// panic never leaves the operator's shell in raw mode.
pub fn install_panic_hook() {
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        restore_terminal();
        previous(info);
    }));
}

/// SIGINT, SIGTERM and SIGHUP, turned into a flag the loop polls.
#[derive(Debug, Clone)]
pub struct ExitSignals {
    raised: Arc<AtomicBool>,
    which: Arc<AtomicUsize>,
}

impl ExitSignals {
    /// Installs the handlers. The first signal sets the flag; a second one, while the console
    /// is still shutting down, exits the process at once (status 1).
    pub fn install() -> Result<Self, ConsoleError> {
        use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
        let raised = Arc::new(AtomicBool::new(false));
        let which = Arc::new(AtomicUsize::new(0));
        for sig in [SIGINT, SIGTERM, SIGHUP] {
            // Registered first, so it sees the flag as it was before this signal.
            signal_hook::flag::register_conditional_shutdown(sig, 1, raised.clone())
                .and_then(|_| signal_hook::flag::register(sig, raised.clone()))
                .and_then(|_| signal_hook::flag::register_usize(sig, which.clone(), sig as usize))
                .map_err(term_err)?;
        }
        Ok(ExitSignals { raised, which })
    }

    /// The signal received, if one was.
    pub fn received(&self) -> Option<i32> {
        self.raised
            .load(Ordering::Acquire)
            .then(|| self.which.load(Ordering::Acquire) as i32)
    }
}

/// Restores the terminal when dropped, on every exit path.
struct TerminalGuard;

impl Drop for TerminalGuard {
    fn drop(&mut self) {
        restore_terminal();
    }
}

fn setup() -> Result<(TerminalGuard, Terminal<CrosstermBackend<Stdout>>), ConsoleError> {
    terminal::enable_raw_mode().map_err(term_err)?;
    let guard = TerminalGuard;
    let mut out = io::stdout();
    execute!(out, EnterAlternateScreen, cursor::Hide).map_err(term_err)?;
    let terminal = Terminal::new(CrosstermBackend::new(out)).map_err(term_err)?;
    Ok((guard, terminal))
}

/// The terminal hung up: handled as the SIGHUP that comes with it (the kernel sends it to the
/// terminal's session, but the console must not depend on being in that session).
fn hung_up() -> i32 {
    tracing::warn!("the terminal hung up: shutting down");
    super::tty::silence_dead_terminal();
    signal_hook::consts::SIGHUP
}

/// Runs the console until the operator quits, a signal arrives or the terminal hangs up (the
/// signal returned; a hang-up is returned as SIGHUP).
pub fn run(app: &mut App, signals: Option<&ExitSignals>) -> Result<Option<i32>, ConsoleError> {
    install_panic_hook();
    let (_guard, mut terminal) = setup()?;
    // The graphics query reads its answer from stdin: before any input is read.
    super::graphics::detect(&mut app.state.graphics, super::graphics::QUERY_TIMEOUT);
    let tty = TtyWatch::new().map_err(term_err)?;
    match run_loop(app, signals, &mut terminal, &tty) {
        // A write to the terminal failed because it hung up between two looks at it.
        Err(e) if matches!(tty.wait(Duration::ZERO), Ok(Input::HungUp)) => {
            tracing::warn!("{e}");
            Ok(Some(hung_up()))
        }
        other => other,
    }
}

/// The time from a draw at `now` to the next: the full rate while the app needs it or a key
/// came less than [`IDLE_AFTER`] ago, the idle rate otherwise.
fn draw_period(full_rate: bool, last_key: Option<Instant>, now: Instant) -> Duration {
    let typing = last_key.is_some_and(|k| now.saturating_duration_since(k) < IDLE_AFTER);
    if full_rate || typing {
        FRAME_PERIOD
    } else {
        IDLE_FRAME_PERIOD
    }
}

fn run_loop(
    app: &mut App,
    signals: Option<&ExitSignals>,
    terminal: &mut Terminal<CrosstermBackend<Stdout>>,
    tty: &TtyWatch,
) -> Result<Option<i32>, ConsoleError> {
    let mut ui = Ui::new();
    let mut next_draw = Instant::now();
    let mut last_draw = Instant::now();
    let mut last_key: Option<Instant> = None;
    loop {
        if let Some(sig) = signals.and_then(ExitSignals::received) {
            tracing::info!(signal = sig, "signal received: shutting down");
            return Ok(Some(sig));
        }
        // Read every pending key before drawing, waiting no longer than the next frame is due.
        // The terminal is asked first: crossterm would spin on a hung-up one (see `tty`).
        let wait = next_draw.saturating_duration_since(Instant::now());
        match tty.wait(wait).map_err(term_err)? {
            Input::HungUp => return Ok(Some(hung_up())),
            Input::Quiet => {}
            Input::Pending => loop {
                if !event::poll(Duration::ZERO).map_err(term_err)? {
                    break;
                }
                match event::read().map_err(term_err)? {
                    Event::Key(k) if k.kind != KeyEventKind::Release => {
                        app.handle_key(k);
                        // Shown with the next full-rate frame, however idle the console was.
                        last_key = Some(Instant::now());
                        next_draw = next_draw.min(last_draw + FRAME_PERIOD);
                    }
                    // The next draw picks up the new size.
                    Event::Resize(_, _) => next_draw = Instant::now(),
                    _ => {}
                }
                if app.should_quit() {
                    break;
                }
                // Before crossterm reads again (it keeps parsed events of its own as well).
                if tty.wait(Duration::ZERO).map_err(term_err)? == Input::HungUp {
                    return Ok(Some(hung_up()));
                }
            },
        }
        if app.should_quit() {
            break;
        }
        let now = Instant::now();
        if now < next_draw {
            continue;
        }
        next_draw = now + draw_period(app.needs_full_rate(), last_key, now);
        last_draw = now;
        app.tick(now);
        execute!(terminal.backend_mut(), BeginSynchronizedUpdate).map_err(term_err)?;
        if std::mem::take(&mut app.state.graphics.full_redraw) {
            // A kitty / sixel picture was overdrawn; the buffer diff would not send it again.
            terminal.clear().map_err(term_err)?;
        }
        let drawn = terminal
            .draw(|f| {
                let area = f.area();
                ui.draw(app, area, f.buffer_mut());
            })
            .map(|_| ());
        execute!(terminal.backend_mut(), EndSynchronizedUpdate).map_err(term_err)?;
        drawn.map_err(term_err)?;
        if std::mem::take(&mut app.state.bell) {
            // BEL: the terminal beeps or flags the window (tmux: the bell flag), nothing drawn.
            use std::io::Write;
            let out = terminal.backend_mut();
            out.write_all(b"\x07").map_err(term_err)?;
            out.flush().map_err(term_err)?;
        }
    }
    Ok(None)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_idle_console_is_drawn_at_the_idle_rate_and_a_key_brings_the_full_rate_back() {
        let t0 = Instant::now();
        let later = |s: f64| t0 + Duration::from_secs_f64(s);
        // Nothing pressed yet, nothing going on: idle.
        assert_eq!(draw_period(false, None, later(5.0)), IDLE_FRAME_PERIOD);
        // Mosaicking, an overlay or device work: always the full rate.
        assert_eq!(draw_period(true, None, later(5.0)), FRAME_PERIOD);
        assert_eq!(draw_period(true, Some(t0), later(60.0)), FRAME_PERIOD);
        // A key: the full rate for IDLE_AFTER, then idle again.
        assert_eq!(draw_period(false, Some(t0), later(0.0)), FRAME_PERIOD);
        assert_eq!(draw_period(false, Some(t0), later(1.9)), FRAME_PERIOD);
        assert_eq!(draw_period(false, Some(t0), later(2.0)), IDLE_FRAME_PERIOD);
        // The idle rate is still ten draws a second at least, the full one thirty.
        assert!(IDLE_FRAME_PERIOD <= Duration::from_millis(100));
        assert!(FRAME_PERIOD < IDLE_FRAME_PERIOD);
    }
}
