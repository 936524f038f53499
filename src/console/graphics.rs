//! The sharper mosaic preview for terminals that speak the kitty graphics protocol or sixel: which
//! mode the preview uses (`--preview`, the terminal's answer to a capability query, the operator's
//! toggle key), and the renderer that composes the preview at the terminal's pixel resolution
//! (holes and the camera footprint drawn into the pixels, as in the half-block preview), hands it
//! to an encoder thread only when the picture changed, and puts the finished escape sequence into
//! the frame buffer. Half-blocks are always available and are the fallback whenever graphics are
//! not (no tty, a terminal that answers neither protocol, an encode still pending).
//!
//! The escape sequences come from `ratatui-image` (9.0, the last release on ratatui 0.29, built
//! without its `chafa` feature, which needs a system library). Its own picker query is used for
//! detection; its protocol types are built directly from the composed picture, so no resize pass
//! runs, and kitty images reuse one id per preview so each new picture replaces the last in the
//! terminal's memory instead of piling up.

use std::io::IsTerminal;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, TryRecvError};
use image::{DynamicImage, RgbImage};
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::widgets::Widget;
use ratatui_image::picker::cap_parser::QueryStdioOptions;
use ratatui_image::picker::{Capability, Picker};
use ratatui_image::protocol::kitty::Kitty;
use ratatui_image::protocol::sixel::Sixel;
use ratatui_image::protocol::Protocol;
use ratatui_image::Image;

use super::halfblock::HalfBlock;

/// How the preview is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum GraphicsMode {
    /// `▀` cells with two colours: every terminal with colour.
    HalfBlock,
    /// The kitty graphics protocol (kitty, WezTerm, Ghostty, Konsole), unicode placeholders.
    Kitty,
    /// DEC sixel (xterm -ti vt340, foot, mlterm, WezTerm, tmux 3.4 built with sixel).
    Sixel,
}

impl GraphicsMode {
    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            GraphicsMode::HalfBlock => "halfblock",
            GraphicsMode::Kitty => "kitty",
            GraphicsMode::Sixel => "sixel",
        }
    }

    /// What the preview title and the help say.
    pub fn label(self) -> &'static str {
        match self {
            GraphicsMode::HalfBlock => "half-blocks",
            GraphicsMode::Kitty => "kitty graphics",
            GraphicsMode::Sixel => "sixel",
        }
    }
}

/// What `--preview` asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PreviewChoice {
    /// Kitty if the terminal answers the kitty query, else sixel if it reports sixel, else
    /// half-blocks.
    Auto,
    /// This mode, whatever the terminal says (except with no tty: half-blocks).
    Fixed(GraphicsMode),
}

impl PreviewChoice {
    /// `auto`, `halfblock`, `kitty` or `sixel`.
    pub fn from_name(name: &str) -> Option<Self> {
        Some(match name {
            "auto" => PreviewChoice::Auto,
            "halfblock" | "half-block" | "halfblocks" => {
                PreviewChoice::Fixed(GraphicsMode::HalfBlock)
            }
            "kitty" => PreviewChoice::Fixed(GraphicsMode::Kitty),
            "sixel" => PreviewChoice::Fixed(GraphicsMode::Sixel),
            _ => return None,
        })
    }
}

/// What the terminal answered to the capability query.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TerminalGraphics {
    /// It answered the kitty graphics query.
    pub kitty: bool,
    /// Its primary device attributes list sixel (4).
    pub sixel: bool,
    /// Pixel size of one cell, when it told.
    pub cell_px: Option<(u16, u16)>,
    /// Inside tmux: escapes go through tmux' passthrough.
    pub tmux: bool,
}

/// Cell size assumed when the terminal does not tell (a common 10x20 font).
pub const DEFAULT_CELL_PX: (u16, u16) = (10, 20);
/// How long the capability query waits for each part of the answer. Every terminal answers the
/// final status request at once, so this only matters for one that answers nothing at all.
pub const QUERY_TIMEOUT: Duration = Duration::from_millis(800);
/// Longest side of a kitty picture, pixels: bounds the encoder's work (3 to 7 ns a pixel) and
/// the terminal's bandwidth on huge terminals (the picture then covers fewer cells).
pub const MAX_GRAPHIC_SIDE: usize = 2048;
/// Longest side of a sixel picture: its palette quantiser costs 0.4 to 1.1 us a pixel (a 1000x600
/// picture takes a quarter of a second), so sixel pictures stay smaller than the panel on large
/// terminals.
pub const MAX_SIXEL_SIDE: usize = 1024;
/// Shortest time between two encodes: kitty sends the whole picture every time, so a snapshot
/// stream at 30 Hz would cost the terminal tens of MB/s; ten pictures a second feel live.
pub const MIN_ENCODE_PERIOD: Duration = Duration::from_millis(100);

/// The preview mode for a choice, whether stdin and stdout are a terminal, and what the terminal
/// answered (`None`: not asked or no answer). No tty always means half-blocks: escapes would go
/// into a file or a pipe.
pub fn select(
    choice: PreviewChoice,
    tty: bool,
    terminal: Option<&TerminalGraphics>,
) -> GraphicsMode {
    if !tty {
        return GraphicsMode::HalfBlock;
    }
    match choice {
        PreviewChoice::Fixed(m) => m,
        PreviewChoice::Auto => match terminal {
            Some(t) if t.kitty => GraphicsMode::Kitty,
            Some(t) if t.sixel => GraphicsMode::Sixel,
            _ => GraphicsMode::HalfBlock,
        },
    }
}

/// Whether to query the terminal at all: only on a tty, and not when half-blocks are forced (the
/// query writes to the terminal and reads its answer from stdin).
pub fn should_query(choice: PreviewChoice, tty: bool) -> bool {
    tty && choice != PreviewChoice::Fixed(GraphicsMode::HalfBlock)
}

/// The tmux test `ratatui-image`'s picker uses, for the passthrough wrapping.
fn in_tmux() -> bool {
    std::env::var("TERM").is_ok_and(|t| t.starts_with("tmux"))
        || std::env::var("TERM_PROGRAM").is_ok_and(|t| t == "tmux")
}

/// Whether the console runs inside tmux or screen.
fn in_multiplexer() -> bool {
    in_tmux()
        || std::env::var_os("TMUX").is_some()
        || std::env::var("TERM").is_ok_and(|t| t.starts_with("screen"))
}

/// Ends a capability query whose answer never came. The picker's reader thread stays blocked on
/// stdin after its timeout (as inside a detached tmux, whose passthrough has no outer terminal to
/// answer) and reads until a device status report; ask tmux or the terminal itself for one, not
/// wrapped for passthrough, so that thread ends before the console reads keys. If the thread had
/// already ended, crossterm reads the report and discards it.
fn release_query_reader() {
    use std::io::Write;
    let mut out = std::io::stdout();
    let _ = out.write_all(b"\x1b[5n");
    let _ = out.flush();
}

/// Asks the terminal (stdout, answer on stdin) what graphics it speaks; `None` when it did not
/// answer in time. Call it with the terminal in raw mode before input is read.
pub fn query_terminal(timeout: Duration) -> Option<TerminalGraphics> {
    let picker = match Picker::from_query_stdio_with_options(QueryStdioOptions {
        timeout,
        text_sizing_protocol: false,
    }) {
        Ok(p) => p,
        Err(e) => {
            tracing::info!("terminal graphics query: {e}");
            release_query_reader();
            return None;
        }
    };
    let caps = picker.capabilities();
    if caps.is_empty() {
        // No answer, or one with nothing in it: the picker may have timed out with its reader
        // thread still blocked on stdin, where it would eat the operator's keys.
        release_query_reader();
    }
    let cell_px = caps.iter().find_map(|c| match c {
        Capability::CellSize(Some((w, h))) if *w > 0 && *h > 0 => Some((*w, *h)),
        _ => None,
    });
    // The picker falls back to the window's pixel size over its cells when the terminal did not
    // answer the cell-size query; take that too, but not its arbitrary default.
    let cell_px = cell_px.or_else(|| {
        let f = picker.font_size();
        (!caps.is_empty() && f != DEFAULT_CELL_PX && f.0 > 0 && f.1 > 0).then_some(f)
    });
    let t = TerminalGraphics {
        kitty: caps.contains(&Capability::Kitty),
        sixel: caps.contains(&Capability::Sixel),
        cell_px,
        tmux: in_tmux(),
    };
    tracing::info!(
        kitty = t.kitty,
        sixel = t.sixel,
        cell = ?t.cell_px,
        tmux = t.tmux,
        "terminal graphics"
    );
    Some(t)
}

/// The preview's graphics mode as the console state holds it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GraphicsState {
    pub choice: PreviewChoice,
    pub mode: GraphicsMode,
    /// The terminal's answer (`None`: not asked, or no answer).
    pub terminal: Option<TerminalGraphics>,
    /// Stdin and stdout are a terminal.
    pub tty: bool,
    /// The whole screen must be sent again at the next draw: a graphic was overdrawn (an
    /// overlay closed, the mode changed) and the buffer diff would not resend it.
    pub full_redraw: bool,
}

impl Default for GraphicsState {
    fn default() -> Self {
        Self::new(PreviewChoice::Auto)
    }
}

impl GraphicsState {
    /// Half-blocks until [`GraphicsState::resolve`] (or [`detect`]) has run.
    pub fn new(choice: PreviewChoice) -> Self {
        GraphicsState {
            choice,
            mode: GraphicsMode::HalfBlock,
            terminal: None,
            tty: false,
            full_redraw: false,
        }
    }

    /// Settles the mode from the tty test and the terminal's answer.
    pub fn resolve(&mut self, tty: bool, terminal: Option<TerminalGraphics>) {
        self.tty = tty;
        self.terminal = terminal;
        self.mode = select(self.choice, tty, terminal.as_ref());
    }

    /// The modes the toggle key cycles through: half-blocks, then what the terminal reported or
    /// the command line forced.
    pub fn available(&self) -> Vec<GraphicsMode> {
        let mut v = vec![GraphicsMode::HalfBlock];
        if !self.tty {
            return v;
        }
        let t = self.terminal.unwrap_or_default();
        let forced = |m| self.choice == PreviewChoice::Fixed(m);
        if t.kitty || forced(GraphicsMode::Kitty) {
            v.push(GraphicsMode::Kitty);
        }
        if t.sixel || forced(GraphicsMode::Sixel) {
            v.push(GraphicsMode::Sixel);
        }
        v
    }

    /// The next available mode; the error says why there is none.
    pub fn toggle(&mut self) -> Result<GraphicsMode, String> {
        let modes = self.available();
        if modes.len() < 2 {
            return Err(if self.tty {
                "preview: half-blocks only; the terminal reported neither kitty graphics nor \
                 sixel (--preview kitty|sixel forces one)"
                    .to_string()
            } else {
                "preview: half-blocks only; not a terminal".to_string()
            });
        }
        let i = modes.iter().position(|&m| m == self.mode).unwrap_or(0);
        self.mode = modes[(i + 1) % modes.len()];
        self.full_redraw = true;
        Ok(self.mode)
    }

    /// Pixels of one terminal cell.
    pub fn cell_px(&self) -> (u16, u16) {
        self.terminal
            .and_then(|t| t.cell_px)
            .unwrap_or(DEFAULT_CELL_PX)
    }

    pub fn tmux(&self) -> bool {
        self.terminal.map_or_else(in_tmux, |t| t.tmux)
    }

    /// Image pixels a cell shows in this mode (for the overview asked of the engine).
    pub fn density(&self) -> (f64, f64) {
        match self.mode {
            GraphicsMode::HalfBlock => (1.0, 2.0),
            _ => {
                let (w, h) = self.cell_px();
                (w as f64, h as f64)
            }
        }
    }
}

/// Tests the tty, queries the terminal when the choice needs it, and settles the mode. Run it
/// once after the terminal is in raw mode on the alternate screen, before input is read.
pub fn detect(state: &mut GraphicsState, timeout: Duration) {
    let tty = std::io::stdout().is_terminal() && std::io::stdin().is_terminal();
    let terminal = if !should_query(state.choice, tty) {
        None
    } else if in_multiplexer() {
        // Inside tmux (or screen) the query is answered by the multiplexer, or by nobody when no
        // client is attached; then the picker's reader thread is left on stdin and the console
        // never drew (5 starts in 24 in a detached tmux). Forced modes still apply.
        tracing::info!(
            "inside a terminal multiplexer: graphics not queried (--preview kitty|sixel forces one)"
        );
        None
    } else {
        query_terminal_bounded(timeout)
    };
    state.resolve(tty, terminal);
    tracing::info!(mode = state.mode.name(), "preview graphics");
}

/// [`query_terminal`] on a thread of its own, given up after a hard deadline, so that the console
/// comes up whatever the terminal does with the query.
fn query_terminal_bounded(timeout: Duration) -> Option<TerminalGraphics> {
    let (tx, rx) = crossbeam_channel::bounded(1);
    let spawned = std::thread::Builder::new()
        .name("terminal-query".into())
        .spawn(move || {
            let _ = tx.send(query_terminal(timeout));
        });
    if let Err(e) = spawned {
        tracing::warn!("terminal graphics query not started: {e}");
        return None;
    }
    match rx.recv_timeout(3 * timeout + Duration::from_millis(500)) {
        Ok(answer) => answer,
        Err(_) => {
            tracing::warn!("the terminal did not answer the graphics query in time: half-blocks");
            release_query_reader();
            None
        }
    }
}

/// Errors of the graphics preview.
#[derive(Debug, Clone, thiserror::Error, PartialEq, Eq)]
#[non_exhaustive]
pub enum GraphicsError {
    /// The encoder refused the picture (the message is `ratatui-image`'s).
    #[error("{mode} encode of a {width}x{height} preview: {message}")]
    Encode {
        mode: &'static str,
        width: usize,
        height: usize,
        message: String,
    },
}

/// A composed picture on its way to the encoder.
#[derive(Debug)]
pub struct EncodeJob {
    pub mode: GraphicsMode,
    pub grid: (usize, usize),
    /// Packed RGB8, `grid.0 * grid.1` pixels.
    pub rgb: Vec<u8>,
    /// Cells the picture covers.
    pub cells: (u16, u16),
    pub tmux: bool,
    pub kitty_id: u32,
}

/// A finished picture: the escape sequence and what it covers.
#[derive(Clone)]
pub struct Encoded {
    pub mode: GraphicsMode,
    pub grid: (usize, usize),
    pub cells: (u16, u16),
    pub protocol: Protocol,
}

impl std::fmt::Debug for Encoded {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Encoded")
            .field("mode", &self.mode)
            .field("grid", &self.grid)
            .field("cells", &self.cells)
            .finish_non_exhaustive()
    }
}

/// Encodes one picture (kitty: base64 RGBA in 4 KiB chunks with a virtual placement; sixel:
/// libsixel's quantiser ported to Rust).
pub fn encode(job: EncodeJob) -> Result<Encoded, GraphicsError> {
    let err = |message: String| GraphicsError::Encode {
        mode: job.mode.name(),
        width: job.grid.0,
        height: job.grid.1,
        message,
    };
    let img = RgbImage::from_raw(job.grid.0 as u32, job.grid.1 as u32, job.rgb)
        .ok_or_else(|| err("pixel buffer shorter than the picture".into()))?;
    let img = DynamicImage::ImageRgb8(img);
    let area = Rect::new(0, 0, job.cells.0, job.cells.1);
    let protocol = match job.mode {
        GraphicsMode::Kitty => Protocol::Kitty(
            Kitty::new(img, area, job.kitty_id, job.tmux).map_err(|e| err(e.to_string()))?,
        ),
        GraphicsMode::Sixel => {
            Protocol::Sixel(Sixel::new(img, area, job.tmux).map_err(|e| err(e.to_string()))?)
        }
        GraphicsMode::HalfBlock => return Err(err("half-blocks are not encoded".into())),
    };
    Ok(Encoded {
        mode: job.mode,
        grid: job.grid,
        cells: job.cells,
        protocol,
    })
}

/// Where encoding runs.
enum Encoder {
    /// The worker thread starts with the first picture (most consoles never leave half-blocks).
    NotStarted,
    /// In the draw call (tests, benches).
    Inline,
    /// On a worker thread; the draw path only hands pictures over and picks results up.
    Thread {
        jobs: Option<Sender<EncodeJob>>,
        results: Receiver<Result<Encoded, GraphicsError>>,
        worker: Option<JoinHandle<()>>,
    },
}

fn spawn_encoder() -> Encoder {
    let (jobs, job_rx) = crossbeam_channel::bounded::<EncodeJob>(1);
    let (result_tx, results) = crossbeam_channel::bounded(1);
    let worker = std::thread::Builder::new()
        .name("brushcam-preview-encode".into())
        .spawn(move || {
            for job in job_rx {
                if result_tx.send(encode(job)).is_err() {
                    break;
                }
            }
        });
    match worker {
        Ok(w) => Encoder::Thread {
            jobs: Some(jobs),
            results,
            worker: Some(w),
        },
        Err(e) => {
            tracing::warn!("cannot start the preview encoder thread ({e}); encoding inline");
            Encoder::Inline
        }
    }
}

/// Mode, grid and cells of a picture.
type PictureKey = (GraphicsMode, (usize, usize), (u16, u16));

/// The graphics preview of one panel: composer, change test, encoder and the last picture.
pub struct GraphicsPreview {
    /// Samples the mosaic at pixel resolution, marks holes, draws the footprint.
    pub composer: HalfBlock,
    encoder: Encoder,
    in_flight: bool,
    /// The picture last handed to the encoder, to skip unchanged ones.
    sent: Vec<[u8; 3]>,
    sent_key: Option<PictureKey>,
    last_submit: Option<Instant>,
    /// Shortest time between two encodes ([`MIN_ENCODE_PERIOD`]; zero in tests).
    pub min_period: Duration,
    current: Option<Encoded>,
    /// Pictures encoded so far.
    pub encodes: u64,
    kitty_id: u32,
    /// The last encoder failure (the preview then stays on half-blocks).
    pub last_error: Option<GraphicsError>,
}

impl std::fmt::Debug for GraphicsPreview {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GraphicsPreview")
            .field("in_flight", &self.in_flight)
            .field("encodes", &self.encodes)
            .field("current", &self.current)
            .finish_non_exhaustive()
    }
}

impl Default for GraphicsPreview {
    fn default() -> Self {
        Self::threaded()
    }
}

/// Kitty image id of the preview. Any fixed id works (the terminal replaces the image under
/// it); its bytes go into the placeholder colour, so keep all four non-zero and distinctive.
const KITTY_ID: u32 = 0x0b_72_63_6d;

impl GraphicsPreview {
    fn with(encoder: Encoder, min_period: Duration) -> Self {
        GraphicsPreview {
            composer: HalfBlock::new(),
            encoder,
            in_flight: false,
            sent: Vec::new(),
            sent_key: None,
            last_submit: None,
            min_period,
            current: None,
            encodes: 0,
            kitty_id: KITTY_ID,
            last_error: None,
        }
    }

    /// Encodes on a worker thread (started with the first picture), at most every
    /// [`MIN_ENCODE_PERIOD`].
    pub fn threaded() -> Self {
        Self::with(Encoder::NotStarted, MIN_ENCODE_PERIOD)
    }

    /// Encodes inside [`GraphicsPreview::render`], with no rate limit (tests, benches).
    pub fn inline() -> Self {
        Self::with(Encoder::Inline, Duration::ZERO)
    }

    /// The composed grid (pixels) for a panel `area` and cell size, and the cells it covers: the
    /// panel's pixel size, scaled down to [`MAX_GRAPHIC_SIDE`] on huge terminals.
    pub fn grid_for(area: Rect, cell_px: (u16, u16)) -> ((usize, usize), (u16, u16)) {
        Self::grid_for_mode(GraphicsMode::Kitty, area, cell_px)
    }

    /// As [`GraphicsPreview::grid_for`], with the mode's cap ([`MAX_SIXEL_SIDE`] for sixel).
    pub fn grid_for_mode(
        mode: GraphicsMode,
        area: Rect,
        cell_px: (u16, u16),
    ) -> ((usize, usize), (u16, u16)) {
        let max = match mode {
            GraphicsMode::Sixel => MAX_SIXEL_SIDE,
            _ => MAX_GRAPHIC_SIDE,
        };
        let (fw, fh) = (cell_px.0.max(1) as usize, cell_px.1.max(1) as usize);
        let (mut gw, mut gh) = (area.width as usize * fw, area.height as usize * fh);
        let side = gw.max(gh);
        if side > max {
            gw = gw * max / side;
            gh = gh * max / side;
        }
        let (gw, gh) = (gw.max(1), gh.max(1));
        let cells = (gw.div_ceil(fw) as u16, gh.div_ceil(fh) as u16);
        ((gw, gh), cells)
    }

    /// The picture on screen, if any.
    pub fn current(&self) -> Option<&Encoded> {
        self.current.as_ref()
    }

    /// An encode is running.
    pub fn pending(&self) -> bool {
        self.in_flight
    }

    /// Waits up to `timeout` for the running encode (tests; the console never waits).
    pub fn wait_encoded(&mut self, timeout: Duration) -> bool {
        if let Encoder::Thread { results, .. } = &self.encoder {
            if self.in_flight {
                if let Ok(r) = results.recv_timeout(timeout) {
                    self.finish(r);
                }
            }
        }
        !self.in_flight
    }

    fn finish(&mut self, r: Result<Encoded, GraphicsError>) {
        self.in_flight = false;
        match r {
            Ok(e) => {
                self.encodes += 1;
                self.last_error = None;
                self.current = Some(e);
            }
            Err(e) => {
                tracing::warn!("{e}");
                self.last_error = Some(e);
            }
        }
    }

    /// Picks up a finished encode, if any. Never blocks.
    pub fn poll(&mut self) {
        if let Encoder::Thread { results, .. } = &self.encoder {
            match results.try_recv() {
                Ok(r) => self.finish(r),
                Err(TryRecvError::Empty) => {}
                Err(TryRecvError::Disconnected) => self.in_flight = false,
            }
        }
    }

    /// The encoder is idle and the rate allows another picture: only then is composing one
    /// worth its cost.
    pub fn can_submit(&self, now: Instant) -> bool {
        !self.in_flight
            && self
                .last_submit
                .is_none_or(|t| now.duration_since(t) >= self.min_period)
    }

    /// Hands the composer's picture to the encoder if it differs from the last one sent (the
    /// caller checked [`GraphicsPreview::can_submit`]).
    pub fn submit_if_changed(&mut self, mode: GraphicsMode, cells: (u16, u16), tmux: bool) {
        if mode == GraphicsMode::HalfBlock {
            return;
        }
        let key = (mode, self.composer.grid(), cells);
        if self.sent_key != Some(key) || self.sent != self.composer.pixels() {
            self.submit(key, tmux);
        }
    }

    /// Draws the newest finished picture of this mode, grid and cells at `area`'s corner; false
    /// when there is none: the caller draws half-blocks instead.
    pub fn draw(
        &self,
        mode: GraphicsMode,
        grid: (usize, usize),
        cells: (u16, u16),
        area: Rect,
        buf: &mut Buffer,
    ) -> bool {
        let Some(enc) = &self.current else {
            return false;
        };
        if enc.mode != mode || enc.grid != grid || enc.cells != cells {
            return false;
        }
        let at = Rect::new(area.x, area.y, cells.0, cells.1).intersection(area);
        Image::new(&enc.protocol).render(at, buf);
        true
    }

    /// Poll, submit the composer's picture if it changed and the rate allows, draw: the whole
    /// step for a caller that composes every frame (tests, benches).
    pub fn render(
        &mut self,
        mode: GraphicsMode,
        cells: (u16, u16),
        tmux: bool,
        area: Rect,
        buf: &mut Buffer,
        now: Instant,
    ) -> bool {
        self.poll();
        if self.can_submit(now) {
            self.submit_if_changed(mode, cells, tmux);
        }
        self.draw(mode, self.composer.grid(), cells, area, buf)
    }

    fn submit(&mut self, key: PictureKey, tmux: bool) {
        let (mode, grid, cells) = key;
        self.sent.clear();
        self.sent.extend_from_slice(self.composer.pixels());
        self.sent_key = Some(key);
        self.last_submit = Some(Instant::now());
        // The encoder owns its picture (the image types take it by value).
        let rgb: Vec<u8> = self.sent.iter().flatten().copied().collect();
        let job = EncodeJob {
            mode,
            grid,
            rgb,
            cells,
            tmux,
            kitty_id: self.kitty_id,
        };
        if matches!(self.encoder, Encoder::NotStarted) {
            self.encoder = spawn_encoder();
        }
        match &self.encoder {
            Encoder::NotStarted => {}
            Encoder::Inline => {
                let r = encode(job);
                self.finish(r);
            }
            Encoder::Thread { jobs: Some(tx), .. } => {
                if tx.try_send(job).is_ok() {
                    self.in_flight = true;
                }
            }
            Encoder::Thread { jobs: None, .. } => {}
        }
    }
}

impl Drop for GraphicsPreview {
    fn drop(&mut self) {
        if let Encoder::Thread { jobs, worker, .. } = &mut self.encoder {
            // Closing the job channel ends the worker after its current picture.
            jobs.take();
            if let Some(w) = worker.take() {
                let _ = w.join();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_covers_the_panel_and_caps_huge_ones() {
        let ((w, h), cells) = GraphicsPreview::grid_for(Rect::new(0, 0, 40, 10), (8, 16));
        assert_eq!((w, h, cells), (320, 160, (40, 10)));
        let ((w, h), cells) = GraphicsPreview::grid_for(Rect::new(0, 0, 400, 100), (10, 20));
        assert_eq!((w, h), (2048, 1024));
        assert_eq!(cells, (205, 52));
    }
}
