//! A simulated raster scan of a large surface, shared by the `bigscan` bench and its reduced-size
//! test (tests/export_bigscan.rs): frames of a procedural surface rendered at their true poses
//! and pasted straight onto a canvas (the tracker is not run: its memory is per frame; what this
//! exercises is the canvas, its spill store and the exporters).

use brushcam::geometry::{frame_centre, Pose};
use brushcam::mosaic::canvas::Canvas;
use brushcam::mosaic::config::BlendMode;

/// The procedural surface's colour at world point `(x, y)`: smooth print-like gradients with
/// a fine texture, so that files compress like a real scan rather than like a flat colour.
pub fn surface_rgb(x: f64, y: f64) -> [u8; 3] {
    let h = ((x as i64).wrapping_mul(73_856_093) ^ (y as i64).wrapping_mul(19_349_663)) as u64;
    let noise = (h.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 59) as f64;
    let r = 128.0 + 90.0 * (x * 0.003).sin() + noise;
    let g = 128.0 + 90.0 * (y * 0.002).cos() + noise;
    let b = 128.0 + 60.0 * ((x + y) * 0.01).sin() - noise;
    [r as u8, g as u8, b as u8]
}

/// Renders the frame seen at `pose` into `rgb` (`w` x `h` packed RGB; nearest texel).
pub fn render(pose: Pose, w: u32, h: u32, rgb: &mut [u8]) {
    let c = frame_centre(w, h);
    let (s, co) = pose.theta.sin_cos();
    for py in 0..h as usize {
        for px in 0..w as usize {
            let (dx, dy) = (px as f64 - c.x, py as f64 - c.y);
            let wx = co * dx - s * dy + pose.x;
            let wy = s * dx + co * dy + pose.y;
            let i = 3 * (py * w as usize + px);
            rgb[i..i + 3].copy_from_slice(&surface_rgb(wx.floor(), wy.floor()));
        }
    }
}

/// Boustrophedon raster poses covering `[0, side) x [0, side)` with frames of `w` x `h` at half
/// a frame's overlap, with a small deterministic wobble in rotation as a hand gives.
pub fn raster(side: u32, w: u32, h: u32) -> Vec<Pose> {
    let (sx, sy) = (w as f64 / 2.0, h as f64 / 2.0);
    let cols = ((side as f64 - w as f64) / sx).ceil().max(0.0) as usize + 1;
    let rows = ((side as f64 - h as f64) / sy).ceil().max(0.0) as usize + 1;
    let mut poses = Vec::with_capacity(cols * rows);
    for r in 0..rows {
        for k in 0..cols {
            let c = if r % 2 == 0 { k } else { cols - 1 - k };
            let x = (w as f64 / 2.0 + c as f64 * sx).min(side as f64 - w as f64 / 2.0);
            let y = (h as f64 / 2.0 + r as f64 * sy).min(side as f64 - h as f64 / 2.0);
            let theta = 0.01 * ((poses.len() as f64) * 0.7).sin();
            poses.push(Pose::new(x, y, theta));
        }
    }
    poses
}

/// Scans `poses` onto `canvas` with frames of `w` x `h`; one frame buffer for the whole scan.
pub fn scan(canvas: &mut Canvas, poses: &[Pose], w: u32, h: u32) {
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    for &p in poses {
        render(p, w, h, &mut rgb);
        canvas.paste(&rgb, w, h, p, BlendMode::Overwrite, 0);
    }
}
