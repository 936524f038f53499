//! Render tests of the console's panels on ratatui's TestBackend buffers: the preview of a known
//! small mosaic cell by cell (symbols and colours, truecolor and 256-colour), and each panel's
//! content.

use brushcam::console::color::{rgb_to_xterm256, ColorMode};
use brushcam::console::component::Component;
use brushcam::console::halfblock::{HalfBlock, ImageRef, Palette, SubPixel, Viewport, HALF_BLOCK};
use brushcam::console::logging::LogBuffer;
use brushcam::console::panels::histogram::HistogramPanel;
use brushcam::console::panels::light::LightPanel;
use brushcam::console::panels::preview::PreviewPanel;
use brushcam::console::panels::status::StatusPanel;
use brushcam::console::speed::SpeedGuard;
use brushcam::console::state::ConsoleState;
use brushcam::device::light::SegmentLevels;
use brushcam::geometry::Rigid2;
use brushcam::imaging::histogram::RgbHistogram;
use brushcam::imaging::{BayerPattern, PixelFormat};
use brushcam::mosaic::{FrameReport, Overview, TrackStatus};
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::Color;

/// A 6x4 mosaic: covered everywhere except a hole at (2, 1) and (3, 1), fully enclosed, and an
/// uncovered corner (5, 3) that is outside the scanned region (no covered pixel below it).
fn known_overview() -> Overview {
    let (w, h) = (6u32, 4u32);
    let mut rgb = Vec::new();
    let mut covered = Vec::new();
    for y in 0..h {
        for x in 0..w {
            rgb.extend_from_slice(&[(40 * x) as u8, (60 * y) as u8, (10 * (x + y)) as u8]);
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

fn state() -> ConsoleState {
    ConsoleState::new(LogBuffer::new(), ColorMode::TrueColor)
}

/// The colour a sub-pixel should have, from the fixture directly (the independent reference).
fn expected_rgb(ov: &Overview, x: u32, y: u32, pal: &Palette) -> [u8; 3] {
    let i = (y * ov.width + x) as usize;
    if ov.covered[i] != 0 {
        return [ov.rgb[3 * i], ov.rgb[3 * i + 1], ov.rgb[3 * i + 2]];
    }
    if y == 1 && (x == 2 || x == 3) {
        pal.hole[((x + y) & 1) as usize]
    } else {
        pal.empty
    }
}

#[test]
fn preview_of_known_mosaic_cell_by_cell_truecolor_and_256() {
    let ov = known_overview();
    for mode in [ColorMode::TrueColor, ColorMode::Indexed256] {
        let mut st = state();
        st.color_mode = mode;
        st.overview = Some(ov.clone());
        // 6x2 cells inside the border: exactly one mosaic pixel per sub-pixel.
        let area = Rect::new(0, 0, 8, 4);
        let mut buf = Buffer::empty(area);
        let mut panel = PreviewPanel::default();
        panel.draw(&st, area, &mut buf);
        assert_eq!(
            panel.last_viewport,
            Some(Viewport {
                x0: 0.0,
                y0: 0.0,
                step: 1.0
            })
        );
        let pal = Palette::default();
        let col = |rgb: [u8; 3]| match mode {
            ColorMode::TrueColor => Color::Rgb(rgb[0], rgb[1], rgb[2]),
            ColorMode::Indexed256 => Color::Indexed(rgb_to_xterm256(rgb)),
        };
        for cy in 0..2u32 {
            for cx in 0..6u32 {
                let cell = &buf[(1 + cx as u16, 1 + cy as u16)];
                assert_eq!(cell.symbol(), HALF_BLOCK, "cell {cx},{cy}");
                assert_eq!(
                    cell.fg,
                    col(expected_rgb(&ov, cx, 2 * cy, &pal)),
                    "fg {cx},{cy} {mode:?}"
                );
                assert_eq!(
                    cell.bg,
                    col(expected_rgb(&ov, cx, 2 * cy + 1, &pal)),
                    "bg {cx},{cy} {mode:?}"
                );
            }
        }
        let r = &panel.renderer;
        assert_eq!(r.kind_at(2, 1), Some(SubPixel::Hole));
        assert_eq!(r.kind_at(3, 1), Some(SubPixel::Hole));
        assert_eq!(
            r.kind_at(5, 3),
            Some(SubPixel::Empty),
            "outside the scanned region"
        );
        assert_eq!(r.kind_at(0, 0), Some(SubPixel::Covered));
    }
}

#[test]
fn footprint_outline_and_downscale() {
    // A 40x20 gradient shown in 10x5 cells (10x10 sub-pixels): step 4, every 4th pixel sampled
    // at its centre (+2).
    let (w, h) = (40u32, 20u32);
    let rgb: Vec<u8> = (0..w * h)
        .flat_map(|i| [(i % w) as u8 * 5, (i / w) as u8 * 10, 7])
        .collect();
    let img = ImageRef::new(w, h, &rgb, None).unwrap();
    let area = Rect::new(0, 0, 10, 5);
    let vp = Viewport::fit(w, h, 10, 5);
    assert_eq!(vp.step, 4.0);
    let mut hb = HalfBlock::new();
    let mut buf = Buffer::empty(area);
    // Outline the box (0,0)-(40,20) shifted: a rectangle from source (8, 4) to (24, 12).
    let corners = [(8.0, 8.0), (24.0, 8.0), (24.0, 16.0), (8.0, 16.0)];
    hb.render(
        &img,
        &vp,
        Some((&corners, [0, 255, 0])),
        area,
        &mut buf,
        ColorMode::TrueColor,
    );
    // Sub-pixel (i, j) samples source (4i + 2 - 0, 4j + 2 - y0); y0 = 10 - 10*4/2 = -10.
    assert_eq!(vp.y0, -10.0);
    for j in 0..10usize {
        for i in 0..10usize {
            let sy = 4.0 * j as f64 + 2.0 - 10.0;
            let sx = 4 * i + 2;
            let on_outline = {
                let (x, y) = (i as f64, j as f64);
                // Corners in sub-pixels: x 2..6, y (8+10)/4 = 4.5 .. (16+10)/4 = 6.5.
                let vert = (x == 2.0 || x == 6.0) && (4.0..=6.0).contains(&y);
                let horiz = (2.0..=6.0).contains(&x) && (y == 4.0 || y == 6.0);
                vert || horiz
            };
            let got = hb.rgb_at(i, j).unwrap();
            if on_outline {
                assert_eq!(got, [0, 255, 0], "outline at {i},{j}");
            } else if (0.0..h as f64).contains(&sy) {
                let s = (sy as u32 * w) as usize + sx;
                assert_eq!(
                    got,
                    [rgb[3 * s], rgb[3 * s + 1], rgb[3 * s + 2]],
                    "at {i},{j}"
                );
            } else {
                assert_eq!(got, Palette::default().empty, "outside source at {i},{j}");
            }
        }
    }
}

#[test]
fn light_panel_shows_layout_levels_and_status() {
    let mut st = state();
    st.light.levels = SegmentLevels::new(3, 15, 0, 7, 1);
    st.light.controller = "SIM".into();
    let area = Rect::new(0, 0, 44, 7);
    let mut buf = Buffer::empty(area);
    LightPanel.draw(&st, area, &mut buf);
    let lines: Vec<String> = (0..7)
        .map(|y| (0..44).map(|x| buf[(x, y)].symbol().to_string()).collect())
        .collect();
    assert!(lines[1].contains("N █▌░░░░░░ 03"), "{}", lines[1]);
    assert!(
        lines[2].contains("W ███▌░░░░ 07") && lines[2].contains("E ███████▌ 15"),
        "{}",
        lines[2]
    );
    assert!(lines[3].contains("R ▌░░░░░░░ 01"), "{}", lines[3]);
    assert!(lines[4].contains("S ░░░░░░░░ 00"), "{}", lines[4]);
    // North sits above west/east, south below: the physical layout.
    let n = lines[1].find('N').unwrap();
    let w = lines[2].find('W').unwrap();
    let e = lines[2].find('E').unwrap();
    assert!(w < n && n < e);
}

#[test]
fn histogram_panel_shows_saturation_counts() {
    let mut st = state();
    // 10 pixels: red saturated in 3, green near-saturated (252) in 2.
    let mut rgb = Vec::new();
    for k in 0..10 {
        rgb.extend_from_slice(&[
            if k < 3 { 255 } else { 100 },
            if k < 2 { 252 } else { 50 },
            20,
        ]);
    }
    st.histogram = Some(RgbHistogram::from_rgb(&rgb, 1));
    let area = Rect::new(0, 0, 44, 10);
    let mut buf = Buffer::empty(area);
    HistogramPanel.draw(&st, area, &mut buf);
    let text: String = (0..10)
        .map(|y| {
            (0..44)
                .map(|x| buf[(x, y)].symbol().to_string())
                .collect::<String>()
                + "\n"
        })
        .collect();
    assert!(text.contains("R:3/3 p255"), "{text}");
    assert!(text.contains("G:0/2 p252"), "{text}");
    assert!(text.contains("B:0/0 p20"), "{text}");
    assert!(text.contains("linear"), "{text}");
    // The plot draws each channel in its colour.
    let colours: Vec<Color> = buf
        .content()
        .iter()
        .filter(|c| {
            c.symbol()
                .chars()
                .all(|ch| ('\u{2800}'..='\u{28ff}').contains(&ch))
                && c.symbol() != " "
        })
        .map(|c| c.fg)
        .collect();
    for c in [Color::Red, Color::Green, Color::Blue] {
        assert!(colours.contains(&c), "{c:?} missing");
    }
}

#[test]
fn status_panel_shows_rates_track_state_and_speed_warning() {
    let mut st = state();
    st.mosaicking = true;
    st.px_per_mm = 18.0;
    st.telemetry.capture_fps = 30.0;
    st.telemetry.engine_fps = 29.5;
    let mut r = FrameReport::idle(10, brushcam::geometry::Pose::new(12.0, -3.0, 0.0));
    r.status = TrackStatus::Weak;
    r.alive = 77;
    r.inliers = 9;
    st.telemetry.report = Some(r);
    let mut g = SpeedGuard::new(PixelFormat::Bayer8(BayerPattern::Rggb), 8.0, true);
    // 4 px/frame at 30 fps = 120 px/s = 6.7 mm/s against 125 px/s at 8 ms: blur warning.
    st.telemetry.speed = Some(g.update(Rigid2::new(0.0, 4.0, 0.0), 0.0, 30.0, 0.008));
    let area = Rect::new(0, 0, 70, 9);
    let mut buf = Buffer::empty(area);
    StatusPanel.draw(&st, area, &mut buf);
    let text: String = (0..9)
        .map(|y| {
            (0..70)
                .map(|x| buf[(x, y)].symbol().to_string())
                .collect::<String>()
                + "\n"
        })
        .collect();
    assert!(text.contains("MOSAICKING"), "{text}");
    assert!(text.contains("fps capture 30.0 engine 29.5"), "{text}");
    assert!(
        text.contains("trackers 77") && text.contains("inliers 9"),
        "{text}"
    );
    assert!(text.contains("speed 6.7 mm/s (limit 6.9)"), "{text}");
    assert!(text.contains("TOO FAST: blur"), "{text}");
    // WEAK in yellow.
    let weak = text.find("WEAK").unwrap();
    let row = text[..weak].matches('\n').count() as u16;
    let col = text[..weak].rsplit('\n').next().unwrap().chars().count() as u16;
    assert_eq!(buf[(col, row)].bg, Color::Yellow);
}
