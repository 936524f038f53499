//! A printed checkerboard calibration target as a simulated [`Surface`], the lens the simulated
//! cameras calibrate against, and the in-plane poses a lens calibration takes the target at.
//!
//! Texel values are the exact area average of the printed pattern over each texel (the pattern
//! is separable: paper minus board plus a product of two square waves), so the corners sit
//! where the pattern puts them, not on the texel grid, whatever the scale.

use std::sync::Arc;

use super::camera::{CameraModel, LensDistortion};
use super::surface::Surface;
use super::SimError;
use crate::geometry::Pose;

/// Reflectance of the paper and of the printed squares (linear, 0..=1).
pub const PAPER: f32 = 0.85;
pub const INK: f32 = 0.06;

/// Paper around the board on every side, mm: more than the widest view reaches past the board,
/// so the surface's mirrored copies stay out of the frame.
pub const MARGIN_MM: f64 = 40.0;

/// The target's layout (the simulator's own copy of the board geometry: `sim` does not depend
/// on `calibration`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetLayout {
    pub squares_x: u32,
    pub squares_y: u32,
    pub square_mm: f64,
}

/// The checkerboard surface and where its first inner corner lies on the world plane.
pub struct TargetSurface {
    pub surface: Arc<Surface>,
    /// World position (camera pixels) of the board's centre.
    pub centre: (f64, f64),
    /// World position of the first inner corner (one square in from the top-left).
    pub first_corner: (f64, f64),
    /// World pixels per mm (the camera's px/mm).
    pub px_per_mm: f64,
}

/// Integral over `[a, b]` of the board's indicator (`[0, n q]`) and of the indicator times the
/// square wave that is +1 on even squares.
fn integrals(a: f64, b: f64, n: u32, q: f64) -> (f64, f64) {
    let (lo, hi) = (a.max(0.0), b.min(n as f64 * q));
    if hi <= lo {
        return (0.0, 0.0);
    }
    let mut wave = 0.0;
    let (k0, k1) = (
        (lo / q).floor() as i64,
        ((hi / q).ceil() as i64).min(n as i64),
    );
    for k in k0..k1 {
        let (s0, s1) = ((k as f64 * q).max(lo), ((k + 1) as f64 * q).min(hi));
        if s1 > s0 {
            wave += if k % 2 == 0 { s1 - s0 } else { s0 - s1 };
        }
    }
    (hi - lo, wave)
}

/// Renders `layout` for a camera of `px_per_mm`, `texels_per_px` texels a camera pixel.
pub fn checkerboard_surface(
    layout: &TargetLayout,
    px_per_mm: f64,
    texels_per_px: f64,
) -> Result<TargetSurface, SimError> {
    let q = layout.square_mm;
    let (bw, bh) = (layout.squares_x as f64 * q, layout.squares_y as f64 * q);
    let (ww, wh) = (bw + 2.0 * MARGIN_MM, bh + 2.0 * MARGIN_MM);
    let mm_per_texel = 1.0 / (px_per_mm * texels_per_px);
    let (tw, th) = (
        (ww / mm_per_texel).ceil() as u32,
        (wh / mm_per_texel).ceil() as u32,
    );
    // Per texel column / row: the board's coverage and the signed square-wave coverage, as
    // fractions of the texel.
    let axis = |n: u32, count: u32| -> Vec<(f64, f64)> {
        (0..count)
            .map(|i| {
                let a = i as f64 * mm_per_texel - MARGIN_MM;
                let (b, s) = integrals(a, a + mm_per_texel, n, q);
                (b / mm_per_texel, s / mm_per_texel)
            })
            .collect()
    };
    let (xs, ys) = (axis(layout.squares_x, tw), axis(layout.squares_y, th));
    let (paper, ink) = (PAPER as f64, INK as f64);
    let (mid, amp) = ((paper + ink) / 2.0, (paper - ink) / 2.0);
    let mut plane = vec![0f32; tw as usize * th as usize];
    for (j, &(by, sy)) in ys.iter().enumerate() {
        for (i, &(bx, sx)) in xs.iter().enumerate() {
            // Square (0, 0) black: the product of the two waves is +1 there, so subtract it.
            let v = paper - (paper - mid) * bx * by - amp * sx * sy;
            plane[j * tw as usize + i] = v as f32;
        }
    }
    let surface = Surface::from_linear_planes(
        tw,
        th,
        [plane.clone(), plane.clone(), plane],
        1.0 / texels_per_px,
    )?;
    let mm = |v: f64| v * px_per_mm;
    Ok(TargetSurface {
        surface: Arc::new(surface),
        centre: (mm(MARGIN_MM + bw / 2.0), mm(MARGIN_MM + bh / 2.0)),
        first_corner: (mm(MARGIN_MM + q), mm(MARGIN_MM + q)),
        px_per_mm,
    })
}

/// The lens the simulated camera calibrates against: barrel distortion with a little
/// tangential decentring, about 3 % of the half-diagonal (20 px on the FO323C) at the frame's corners, principal
/// point at the frame's centre.
pub fn calibration_lens(camera: &CameraModel) -> LensDistortion {
    let (w, h) = (camera.width as f64, camera.height as f64);
    LensDistortion {
        fx: w,
        fy: w,
        cx: (w - 1.0) / 2.0,
        cy: (h - 1.0) / 2.0,
        k1: -0.09,
        k2: 0.03,
        p1: 0.0008,
        p2: -0.0006,
    }
}

/// `count` poses of the target for a calibration run, centred on the board: a grid of shifts of
/// up to +-9 x +-6 mm (so the views reach the frame's corners) with small turns of up to
/// +-0.08 rad, in a fixed order (the first view looks at the board's centre).
pub fn calibration_poses(target: &TargetSurface, count: usize) -> Vec<Pose> {
    const SHIFTS: [(f64, f64); 9] = [
        (0.0, 0.0),
        (-9.0, -6.0),
        (9.0, -6.0),
        (-9.0, 6.0),
        (9.0, 6.0),
        (0.0, -6.0),
        (-9.0, 0.0),
        (9.0, 0.0),
        (0.0, 6.0),
    ];
    (0..count)
        .map(|k| {
            let (sx, sy) = SHIFTS[k % SHIFTS.len()];
            // Later rounds shrink the shifts and turn the other way, so no two views coincide.
            let round = (k / SHIFTS.len()) as f64;
            let f = 1.0 / (1.0 + 0.35 * round);
            let theta = 0.08 * (k as f64 * 0.7).sin() * (-1f64).powi(round as i32);
            // The camera moves opposite to the board's shift in the image.
            Pose::new(
                target.centre.0 - sx * f * target.px_per_mm,
                target.centre.1 - sy * f * target.px_per_mm,
                theta,
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn texels_average_the_printed_pattern() {
        // 2 texels a mm on a 1 px/mm camera: a 1 mm square covers 2 x 2 texels exactly.
        let layout = TargetLayout {
            squares_x: 3,
            squares_y: 3,
            square_mm: 1.0,
        };
        let t = checkerboard_surface(&layout, 1.0, 2.0).unwrap();
        let m = (MARGIN_MM * 2.0) as i64;
        let ink = t.surface.texel(0, m, m);
        let paper_square = t.surface.texel(0, m + 2, m);
        let margin = t.surface.texel(0, m - 1, m);
        assert!((ink - INK).abs() < 1e-4, "{ink}");
        assert!((paper_square - PAPER).abs() < 1e-4, "{paper_square}");
        assert!((margin - PAPER).abs() < 1e-4, "{margin}");
    }
}
