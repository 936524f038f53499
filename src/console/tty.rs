//! Watching the console's terminal for input and for a hang-up, before crossterm is asked.
//!
//! Why this exists: crossterm's Unix event source (0.28, the `mio` one) spins forever once its
//! terminal is gone: a hung-up tty stays readable while `read` gives 0 bytes or EIO, and its read
//! loop retries at once, inside `event::poll` whatever the timeout (crossterm-rs/crossterm#793,
//! fix proposed in #1067, not released). A console whose terminal closed (a tmux pane killed, an
//! ssh link lost) then never returned to its loop: it did not see the SIGHUP flag, kept a core
//! busy and left the lights to the controller's watchdog. So the loop waits on the terminal
//! itself with `poll(2)`, which reports the hang-up, and calls crossterm only on a live terminal.

use std::io;
use std::time::Duration;

/// What the terminal has for the console.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Input {
    /// Bytes are waiting: crossterm can read them without blocking.
    Pending,
    /// Nothing within the wait (or a signal cut it short).
    Quiet,
    /// The terminal is gone: hung up, closed or invalid.
    HungUp,
}

/// The terminal crossterm reads from: stdin when it is a terminal, else `/dev/tty` (kept open
/// here only to be polled, as crossterm opens its own).
pub struct TtyWatch {
    #[cfg(unix)]
    fd: std::os::fd::RawFd,
    #[cfg(unix)]
    _tty: Option<std::fs::File>,
}

impl TtyWatch {
    /// Watches the console's terminal.
    #[cfg(unix)]
    pub fn new() -> io::Result<Self> {
        use std::os::fd::AsRawFd;
        // SAFETY: isatty only inspects the descriptor.
        if unsafe { libc::isatty(libc::STDIN_FILENO) } == 1 {
            return Ok(TtyWatch {
                fd: libc::STDIN_FILENO,
                _tty: None,
            });
        }
        let tty = std::fs::File::open("/dev/tty")?;
        Ok(TtyWatch {
            fd: tty.as_raw_fd(),
            _tty: Some(tty),
        })
    }

    /// Watches nothing: every wait is [`Input::Pending`] (crossterm decides).
    #[cfg(not(unix))]
    pub fn new() -> io::Result<Self> {
        Ok(TtyWatch {})
    }

    /// Waits up to `timeout` for input or a hang-up.
    #[cfg(unix)]
    pub fn wait(&self, timeout: Duration) -> io::Result<Input> {
        let mut pfd = libc::pollfd {
            fd: self.fd,
            events: libc::POLLIN,
            revents: 0,
        };
        // Rounded up: a wait of 0.4 ms must not become a busy 0 ms poll.
        let ms = timeout.as_micros().div_ceil(1000).min(i32::MAX as u128) as i32;
        // SAFETY: one valid pollfd, its count 1.
        let n = unsafe { libc::poll(&mut pfd, 1, ms) };
        if n < 0 {
            let e = io::Error::last_os_error();
            // A signal (SIGWINCH, or the exit signals) cuts the wait short: the loop looks again.
            return if e.kind() == io::ErrorKind::Interrupted {
                Ok(Input::Quiet)
            } else {
                Err(e)
            };
        }
        Ok(classify(n, pfd.revents))
    }

    /// Waits up to `timeout`; without `poll(2)` crossterm is asked directly.
    #[cfg(not(unix))]
    pub fn wait(&self, timeout: Duration) -> io::Result<Input> {
        Ok(if crossterm::event::poll(timeout)? {
            Input::Pending
        } else {
            Input::Quiet
        })
    }
}

/// After a hang-up: standard input, output and error are pointed at `/dev/null`. Writes to the
/// dead terminal fail with EIO, and `println!`/`eprintln!` panic on a failed write (ratatui's
/// terminal prints "Failed to show the cursor" that way when it is dropped): a panic there
/// unwound past the save of the operator's mosaic. The terminal is gone; nothing is lost by this.
#[cfg(unix)]
pub fn silence_dead_terminal() {
    use std::os::fd::AsRawFd;
    let Ok(null) = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open("/dev/null")
    else {
        return;
    };
    for fd in [libc::STDIN_FILENO, libc::STDOUT_FILENO, libc::STDERR_FILENO] {
        // SAFETY: dup2 onto the standard descriptors; `null` stays open for the call.
        unsafe { libc::dup2(null.as_raw_fd(), fd) };
    }
}

/// Nothing to do without Unix descriptors.
#[cfg(not(unix))]
pub fn silence_dead_terminal() {}

#[cfg(unix)]
fn classify(ready: i32, revents: libc::c_short) -> Input {
    // A hung-up tty is also readable (EOF): the hang-up wins.
    if revents & (libc::POLLHUP | libc::POLLERR | libc::POLLNVAL) != 0 {
        Input::HungUp
    } else if ready > 0 && revents & libc::POLLIN != 0 {
        Input::Pending
    } else {
        Input::Quiet
    }
}

#[cfg(all(test, unix))]
mod tests {
    use super::*;
    use std::os::fd::AsRawFd;

    /// A pseudo-terminal pair: (master, slave) files.
    fn pty() -> (std::fs::File, std::fs::File) {
        use std::os::fd::FromRawFd;
        let (mut master, mut slave) = (0, 0);
        // SAFETY: openpty writes two descriptors; no name, termios or size passed.
        let rc = unsafe {
            libc::openpty(
                &mut master,
                &mut slave,
                std::ptr::null_mut(),
                std::ptr::null(),
                std::ptr::null(),
            )
        };
        assert_eq!(rc, 0, "openpty: {}", io::Error::last_os_error());
        // SAFETY: both descriptors are fresh and owned here.
        unsafe {
            (
                std::fs::File::from_raw_fd(master),
                std::fs::File::from_raw_fd(slave),
            )
        }
    }

    fn watch(f: &std::fs::File) -> TtyWatch {
        TtyWatch {
            fd: f.as_raw_fd(),
            _tty: None,
        }
    }

    #[test]
    fn a_live_terminal_is_quiet_then_has_input() {
        use std::io::Write;
        let (mut master, slave) = pty();
        let w = watch(&slave);
        assert_eq!(w.wait(Duration::ZERO).unwrap(), Input::Quiet);
        assert_eq!(w.wait(Duration::from_millis(1)).unwrap(), Input::Quiet);
        master.write_all(b"q\n").unwrap();
        // The line discipline hands it over at once; the bounded wait only guards a slow kernel.
        assert_eq!(w.wait(Duration::from_secs(5)).unwrap(), Input::Pending);
    }

    #[test]
    fn a_closed_master_is_a_hang_up_not_input() {
        let (master, slave) = pty();
        let w = watch(&slave);
        drop(master);
        assert_eq!(w.wait(Duration::from_secs(5)).unwrap(), Input::HungUp);
        // And it stays so: the loop never mistakes it for keys.
        assert_eq!(w.wait(Duration::ZERO).unwrap(), Input::HungUp);
    }

    #[test]
    fn the_classification_prefers_the_hang_up() {
        assert_eq!(classify(1, libc::POLLIN | libc::POLLHUP), Input::HungUp);
        assert_eq!(classify(1, libc::POLLNVAL), Input::HungUp);
        assert_eq!(classify(1, libc::POLLIN), Input::Pending);
        assert_eq!(classify(0, 0), Input::Quiet);
    }
}
