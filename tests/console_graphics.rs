//! The kitty / sixel preview: mode selection and its half-block fallback (no tty, a terminal that
//! answers nothing), the `b` key cycling the modes through the app, and the escape sequences the
//! preview panel puts into a frame buffer for a known small mosaic: kitty's `\x1b_G` APC with the
//! picture's size and its pixels (decoded and checked against the mosaic, the hole pattern and the
//! footprint), sixel's `\x1bP...q` DCS with its raster size, tmux passthrough wrapping, the
//! threaded encoder's fallback and its re-encode-only-on-change rule.

#[path = "support/console.rs"]
mod console_support;
use console_support::Sim;
use std::time::Duration;

use brushcam::console::app::App;
use brushcam::console::color::ColorMode;
use brushcam::console::component::Component;
use brushcam::console::graphics::{
    select, should_query, GraphicsMode, GraphicsPreview, GraphicsState, PreviewChoice,
    TerminalGraphics, DEFAULT_CELL_PX,
};
use brushcam::console::halfblock::{Palette, HALF_BLOCK};
use brushcam::console::logging::LogBuffer;
use brushcam::console::panels::preview::PreviewPanel;
use brushcam::console::state::ConsoleState;
use brushcam::console::ui::{layout, Ui};
use brushcam::mosaic::Overview;
use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;

const KITTY: TerminalGraphics = TerminalGraphics {
    kitty: true,
    sixel: false,
    cell_px: Some((2, 4)),
    tmux: false,
};
const SIXEL: TerminalGraphics = TerminalGraphics {
    kitty: false,
    sixel: true,
    cell_px: Some((2, 4)),
    tmux: false,
};
const NOTHING: TerminalGraphics = TerminalGraphics {
    kitty: false,
    sixel: false,
    cell_px: None,
    tmux: false,
};

#[test]
fn selection_falls_back_to_half_blocks() {
    use GraphicsMode::*;
    let auto = PreviewChoice::Auto;
    // No tty: half-blocks whatever was asked or answered, and no query.
    for choice in [
        auto,
        PreviewChoice::Fixed(Kitty),
        PreviewChoice::Fixed(Sixel),
    ] {
        assert_eq!(select(choice, false, Some(&KITTY)), HalfBlock);
        assert!(!should_query(choice, false));
    }
    // A terminal that answered nothing, or answered but speaks neither: half-blocks.
    assert_eq!(select(auto, true, None), HalfBlock);
    assert_eq!(select(auto, true, Some(&NOTHING)), HalfBlock);
    assert_eq!(select(auto, true, Some(&KITTY)), Kitty);
    assert_eq!(select(auto, true, Some(&SIXEL)), Sixel);
    let both = TerminalGraphics {
        sixel: true,
        ..KITTY
    };
    assert_eq!(select(auto, true, Some(&both)), Kitty, "kitty is preferred");
    // Forced modes are the operator's word on a tty.
    assert_eq!(select(PreviewChoice::Fixed(Sixel), true, None), Sixel);
    assert_eq!(
        select(PreviewChoice::Fixed(HalfBlock), true, Some(&KITTY)),
        HalfBlock
    );
    assert!(!should_query(PreviewChoice::Fixed(HalfBlock), true));
    assert!(should_query(auto, true));
    // Names on the command line.
    assert_eq!(PreviewChoice::from_name("auto"), Some(auto));
    assert_eq!(
        PreviewChoice::from_name("halfblock"),
        Some(PreviewChoice::Fixed(HalfBlock))
    );
    assert_eq!(
        PreviewChoice::from_name("kitty"),
        Some(PreviewChoice::Fixed(Kitty))
    );
    assert_eq!(
        PreviewChoice::from_name("sixel"),
        Some(PreviewChoice::Fixed(Sixel))
    );
    assert_eq!(PreviewChoice::from_name("iterm2"), None);
}

#[test]
fn toggle_cycles_what_the_terminal_speaks() {
    use GraphicsMode::*;
    let mut g = GraphicsState::new(PreviewChoice::Auto);
    assert_eq!(g.mode, HalfBlock, "half-blocks until detection ran");
    g.resolve(
        true,
        Some(TerminalGraphics {
            sixel: true,
            ..KITTY
        }),
    );
    assert_eq!(g.mode, Kitty);
    assert_eq!(g.available(), vec![HalfBlock, Kitty, Sixel]);
    assert_eq!(g.toggle(), Ok(Sixel));
    assert!(g.full_redraw, "a mode change resends the screen");
    assert_eq!(g.toggle(), Ok(HalfBlock));
    assert_eq!(g.toggle(), Ok(Kitty));
    assert_eq!(
        g.density(),
        (2.0, 4.0),
        "the cell size the terminal reported"
    );
    // Nothing reported: half-blocks only, the toggle says why and changes nothing.
    let mut g = GraphicsState::new(PreviewChoice::Auto);
    g.resolve(true, None);
    assert_eq!(g.available(), vec![HalfBlock]);
    let why = g.toggle().unwrap_err();
    assert!(why.contains("neither kitty graphics nor sixel"), "{why}");
    assert_eq!(g.mode, HalfBlock);
    assert_eq!(g.density(), (1.0, 2.0));
    // Forced sixel on a terminal that did not answer: sixel, its default cell size, and back.
    let mut g = GraphicsState::new(PreviewChoice::Fixed(Sixel));
    g.resolve(true, None);
    assert_eq!(g.mode, Sixel);
    assert_eq!(g.cell_px(), DEFAULT_CELL_PX);
    assert_eq!(g.available(), vec![HalfBlock, Sixel]);
    assert_eq!(g.toggle(), Ok(HalfBlock));
    // No tty: nothing to toggle to.
    let mut g = GraphicsState::new(PreviewChoice::Fixed(Kitty));
    g.resolve(false, None);
    assert_eq!(g.mode, HalfBlock);
    assert!(g.toggle().unwrap_err().contains("not a terminal"));
}

fn app(sessions: &std::path::Path) -> App {
    console_support::console(
        sessions.to_path_buf(),
        Sim {
            seed: 2,
            ..Sim::default()
        },
    )
}

fn press(app: &mut App, c: char) {
    app.handle_key(KeyEvent::new(KeyCode::Char(c), KeyModifiers::NONE));
}

#[test]
fn b_key_toggles_the_preview_mode_and_the_help_shows_it() {
    let dir = tempfile::tempdir().unwrap();
    let mut app = app(dir.path());
    // Default state (no detection, as on a pipe): `b` refuses and says so.
    press(&mut app, 'b');
    assert_eq!(app.state.graphics.mode, GraphicsMode::HalfBlock);
    let n = app.state.notice.clone().expect("a notice");
    assert!(n.error && n.text.contains("half-blocks only"), "{n:?}");
    // A kitty terminal: `b` goes to kitty and back, and says so on the bar.
    app.state.graphics.resolve(true, Some(KITTY));
    app.state.graphics.mode = GraphicsMode::HalfBlock;
    press(&mut app, 'b');
    assert_eq!(app.state.graphics.mode, GraphicsMode::Kitty);
    let n = app.state.notice.clone().expect("a notice");
    assert!(!n.error && n.text == "preview: kitty graphics", "{n:?}");
    // The preview panel's border names the mode; the help lists the key and the modes.
    let area = Rect::new(0, 0, 100, 30);
    let mut buf = Buffer::empty(area);
    Ui::new().draw(&mut app, area, &mut buf);
    assert!(text(&buf).contains("b: kitty graphics"), "{}", text(&buf));
    press(&mut app, '?');
    let mut buf = Buffer::empty(area);
    Ui::new().draw(&mut app, area, &mut buf);
    let t = text(&buf);
    assert!(
        t.contains("preview: kitty graphics (b cycles halfblock / kitty)"),
        "{t}"
    );
    assert!(t.contains("half-blocks / kitty / sixel"), "{t}");
    press(&mut app, 'x'); // closes the help
    press(&mut app, 'b');
    assert_eq!(app.state.graphics.mode, GraphicsMode::HalfBlock);
    // The engine is asked for an overview at the mode's density.
    let pi = layout(area).preview_inner();
    app.state.graphics.mode = GraphicsMode::Kitty;
    app.state.view.density = app.state.graphics.density();
    assert_eq!(
        app.state.view.overview_request(pi.width, pi.height),
        (2 * pi.width as u32, 4 * pi.height as u32)
    );
}

fn text(buf: &Buffer) -> String {
    let a = buf.area;
    let mut s = String::new();
    for y in a.top()..a.bottom() {
        for x in a.left()..a.right() {
            s.push_str(buf[(x, y)].symbol());
        }
        s.push('\n');
    }
    s
}

/// A 6x4 mosaic: covered everywhere except an enclosed hole at (2, 1) and (3, 1), and the corner
/// (5, 3) outside the scanned region.
fn known_overview() -> Overview {
    let (w, h) = (6u32, 4u32);
    let mut rgb = Vec::new();
    let mut covered = Vec::new();
    for y in 0..h {
        for x in 0..w {
            rgb.extend_from_slice(&[(40 * x) as u8, (60 * y) as u8, (10 * (x + y)) as u8 + 5]);
            let hole = y == 1 && (x == 2 || x == 3);
            let outside = x == 5 && y == 3;
            covered.push(if hole || outside { 0 } else { 255 });
        }
    }
    Overview {
        width: w,
        height: h,
        rgb,
        covered,
        origin_x: -3.0,
        origin_y: -2.0,
        scale: 1.0,
    }
}

/// The preview panel drawn into a 8x4 area (6x2 cells inside the border) with 2x4-pixel cells:
/// a 12x8 picture, two picture pixels per mosaic pixel each way.
fn draw_graphic(terminal: TerminalGraphics, footprint: bool) -> (PreviewPanel, Buffer) {
    let mut st = ConsoleState::new(LogBuffer::new(), ColorMode::TrueColor);
    st.overview = Some(known_overview());
    if footprint {
        // World corners of mosaic pixels (0, 0)..(1, 1): pixel coordinates 0..2.
        st.footprint = Some([(-3.0, -2.0), (-1.0, -2.0), (-1.0, 0.0), (-3.0, 0.0)]);
    }
    st.graphics = GraphicsState::new(PreviewChoice::Auto);
    st.graphics.resolve(true, Some(terminal));
    let area = Rect::new(0, 0, 8, 4);
    let mut buf = Buffer::empty(area);
    let mut panel = PreviewPanel::with_graphics(GraphicsPreview::inline());
    panel.draw(&st, area, &mut buf);
    (panel, buf)
}

/// Standard base64 (the kitty payload), written out here as the independent reference.
fn base64_decode(s: &str) -> Vec<u8> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => panic!("not base64: {c}"),
    };
    let bytes: Vec<u8> = s.bytes().filter(|&c| c != b'=').collect();
    let mut out = Vec::new();
    for chunk in bytes.chunks(4) {
        let mut n = 0u32;
        for (i, &c) in chunk.iter().enumerate() {
            n |= (val(c) as u32) << (18 - 6 * i);
        }
        for i in 0..chunk.len() - 1 {
            out.push((n >> (16 - 8 * i)) as u8);
        }
    }
    out
}

/// The kitty transmission in `symbol`: its control keys and its decoded payload.
fn kitty_transmission(symbol: &str) -> (Vec<String>, Vec<u8>) {
    let mut keys = Vec::new();
    let mut payload = String::new();
    for apc in symbol.split("\x1b_G").skip(1) {
        let body = apc.split("\x1b\\").next().unwrap();
        let (ctrl, data) = body.split_once(';').unwrap();
        keys.extend(ctrl.split(',').map(str::to_string));
        payload.push_str(data);
    }
    (keys, base64_decode(&payload))
}

#[test]
fn kitty_picture_of_a_known_mosaic() {
    let (panel, buf) = draw_graphic(KITTY, false);
    assert!(panel.drew_graphic);
    let first = buf[(1, 1)].symbol();
    assert!(first.starts_with("\x1b_G"), "{first:?}");
    let (keys, rgba) = kitty_transmission(first);
    for k in ["a=T", "U=1", "f=32", "s=12", "v=8"] {
        assert!(keys.iter().any(|x| x == k), "{k} missing from {keys:?}");
    }
    assert_eq!(rgba.len(), 12 * 8 * 4);
    let ov = known_overview();
    let pal = Palette::default();
    for py in 0..8u32 {
        for px in 0..12u32 {
            let (x, y) = (px / 2, py / 2);
            let i = (y * 6 + x) as usize;
            let want = if ov.covered[i] != 0 {
                [ov.rgb[3 * i], ov.rgb[3 * i + 1], ov.rgb[3 * i + 2]]
            } else if y == 1 && (x == 2 || x == 3) {
                // Checker squares of half a cell: 2x2 picture pixels.
                pal.hole[((px / 2 + py / 2) & 1) as usize]
            } else {
                pal.empty
            };
            let k = 4 * (py * 12 + px) as usize;
            assert_eq!(&rgba[k..k + 3], &want, "pixel ({px}, {py})");
            assert_eq!(rgba[k + 3], 255);
        }
    }
    // Two rows of unicode placeholders, one per cell row, the rest of each row skipped.
    for y in 1..3u16 {
        let s = buf[(1, y)].symbol();
        assert_eq!(s.matches('\u{10EEEE}').count(), 6, "row {y}");
        for x in 2..7 {
            assert!(buf[(x, y)].skip, "({x}, {y}) not skipped");
        }
    }
    assert!(!buf[(1, 2)].symbol().contains("\x1b_G"), "transmitted once");
}

#[test]
fn footprint_is_drawn_into_the_picture() {
    let (panel, buf) = draw_graphic(KITTY, true);
    assert!(panel.drew_graphic);
    let (_, rgba) = kitty_transmission(buf[(1, 1)].symbol());
    // The footprint's edge x = 0..4 picture pixels at y = 0 is green (track state unknown = ok).
    let at = |px: usize, py: usize| {
        let k = 4 * (py * 12 + px);
        [rgba[k], rgba[k + 1], rgba[k + 2]]
    };
    assert_eq!(at(1, 0), [0, 255, 0]);
    assert_eq!(at(0, 2), [0, 255, 0]);
    // Far from it, the mosaic itself.
    assert_eq!(at(9, 6), [160, 180, 75]);
}

#[test]
fn sixel_picture_and_tmux_passthrough() {
    let (panel, buf) = draw_graphic(SIXEL, false);
    assert!(panel.drew_graphic);
    let s = buf[(1, 1)].symbol();
    assert!(s.starts_with("\x1bP"), "{s:?}");
    let q = s.find('q').expect("sixel introducer q");
    assert!(
        s[..q]
            .bytes()
            .all(|b| b == 0x1b || b == b'P' || b.is_ascii_digit() || b == b';'),
        "{s:?}"
    );
    // Raster attributes: aspect 1:1, 12x8 pixels.
    assert!(s[q + 1..].starts_with("\"1;1;12;8"), "{s:?}");
    assert!(s.ends_with("\x1b\\"), "{s:?}");
    for y in 1..3u16 {
        for x in 1..7u16 {
            assert_eq!(buf[(x, y)].skip, (x, y) != (1, 1), "({x}, {y})");
        }
    }
    // Inside tmux both protocols go through its passthrough DCS, escapes doubled.
    for t in [KITTY, SIXEL] {
        let (_, buf) = draw_graphic(TerminalGraphics { tmux: true, ..t }, false);
        let s = buf[(1, 1)].symbol();
        assert!(s.starts_with("\x1bPtmux;\x1b\x1b"), "{s:?}");
    }
}

#[test]
fn half_blocks_until_the_threaded_encode_lands_and_no_reencode_without_change() {
    let mut st = ConsoleState::new(LogBuffer::new(), ColorMode::TrueColor);
    st.overview = Some(known_overview());
    st.graphics.resolve(true, Some(KITTY));
    let area = Rect::new(0, 0, 8, 4);
    let mut panel = PreviewPanel::default();
    panel.graphics.min_period = Duration::ZERO;
    let mut buf = Buffer::empty(area);
    panel.draw(&st, area, &mut buf);
    // The first picture is with the encoder: this frame is half-blocks.
    assert!(!panel.drew_graphic);
    assert_eq!(buf[(1, 1)].symbol(), HALF_BLOCK);
    assert!(panel.graphics.wait_encoded(Duration::from_secs(10)));
    assert_eq!(panel.graphics.encodes, 1);
    let mut buf = Buffer::empty(area);
    panel.draw(&st, area, &mut buf);
    assert!(panel.drew_graphic);
    assert!(buf[(1, 1)].symbol().starts_with("\x1b_G"));
    // The same picture again: nothing sent to the encoder, also when a new snapshot brings the
    // same mosaic (paused: live image and histogram change, the mosaic does not).
    for _ in 0..3 {
        st.snapshots += 1;
        panel.draw(&st, area, &mut Buffer::empty(area));
        assert!(!panel.graphics.pending());
    }
    assert_eq!(panel.graphics.encodes, 1);
    // A changed mosaic is encoded again; meanwhile the last picture stays on screen.
    if let Some(ov) = st.overview.as_mut() {
        ov.rgb[0] ^= 0xff;
    }
    st.snapshots += 1;
    let mut buf = Buffer::empty(area);
    panel.draw(&st, area, &mut buf);
    assert!(panel.drew_graphic);
    assert!(panel.graphics.wait_encoded(Duration::from_secs(10)));
    assert_eq!(panel.graphics.encodes, 2);
    // An overlay open over the preview: half-blocks.
    panel.suppress_graphics = true;
    let mut buf = Buffer::empty(area);
    panel.draw(&st, area, &mut buf);
    assert!(!panel.drew_graphic);
    assert_eq!(buf[(1, 1)].symbol(), HALF_BLOCK);
}
