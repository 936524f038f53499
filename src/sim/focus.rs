//! Focus and tilt of the simulated lens: a defocus blur whose radius varies across the frame, for
//! the focus view (thesis sec. 5.4) to be tested against a known best focus and a known tilt.
//!
//! The surface's distance from the plane in focus is linear across a tilted frame, and so is the
//! signed blur radius: `d + tx (x - cx) / (w / 2) + ty (y - cy) / (h / 2)` camera pixels at pixel
//! `(x, y)`, its magnitude the radius. Each pixel is averaged over a box of the same second moment
//! as that disk (half-width `r sqrt(3) / 2`), through a summed-area table, so a frame costs the
//! same at any radius. For raw Bayer each colour site is blurred among sites of its own colour.

/// Where the lens focuses relative to the surface, in blur radius (camera pixels).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct FocusField {
    /// Signed blur radius at the frame centre: the focus ring's distance from true focus.
    pub defocus_px: f64,
    /// Change of the signed radius from the centre to the right edge (the head tilted about the
    /// vertical axis).
    pub tilt_x_px: f64,
    /// Change of the signed radius from the centre to the bottom edge.
    pub tilt_y_px: f64,
}

/// Radii below this leave the 8-bit output as it was (the motion blur's cut-off too).
const MIN_RADIUS: f64 = 0.25;

impl FocusField {
    /// In focus and level: no blur.
    pub const SHARP: FocusField = FocusField {
        defocus_px: 0.0,
        tilt_x_px: 0.0,
        tilt_y_px: 0.0,
    };

    /// Blur radius (camera pixels) at pixel `(x, y)` of a `w` x `h` frame.
    pub fn radius_at(&self, x: f64, y: f64, w: u32, h: u32) -> f64 {
        let (hw, hh) = (0.5 * w as f64, 0.5 * h as f64);
        let cx = hw - 0.5;
        let cy = hh - 0.5;
        (self.defocus_px
            + self.tilt_x_px * (x - cx) / hw.max(1.0)
            + self.tilt_y_px * (y - cy) / hh.max(1.0))
        .abs()
    }

    /// Whether any pixel of a `w` x `h` frame is blurred (the radius is largest at a corner).
    pub fn blurs(&self, w: u32, h: u32) -> bool {
        let (xe, ye) = (w.saturating_sub(1) as f64, h.saturating_sub(1) as f64);
        [(0.0, 0.0), (xe, 0.0), (0.0, ye), (xe, ye)]
            .iter()
            .any(|&(x, y)| self.radius_at(x, y, w, h) >= MIN_RADIUS)
    }

    fn is_finite(&self) -> bool {
        self.defocus_px.is_finite() && self.tilt_x_px.is_finite() && self.tilt_y_px.is_finite()
    }

    /// Blurs a `w` x `h` plane in place, each of the `stride` x `stride` phases (2 for Bayer
    /// sites, 1 for a colour plane) among its own pixels. `sat` and `tmp` are reused scratch.
    pub(crate) fn apply(
        &self,
        plane: &mut [f32],
        (w, h): (u32, u32),
        stride: usize,
        sat: &mut Vec<f64>,
        tmp: &mut Vec<f32>,
    ) {
        if !self.is_finite() || !self.blurs(w, h) {
            return;
        }
        let (wu, hu) = (w as usize, h as usize);
        let half_width = 0.75f64.sqrt();
        for py in 0..stride.min(hu) {
            for px in 0..stride.min(wu) {
                let sw = (wu - px).div_ceil(stride);
                let sh = (hu - py).div_ceil(stride);
                // sat[(j) * (sw + 1) + i]: sum over sub-pixels [0, i) x [0, j).
                sat.clear();
                sat.resize((sw + 1) * (sh + 1), 0.0);
                for j in 0..sh {
                    let mut row = 0.0f64;
                    for i in 0..sw {
                        row += plane[(py + j * stride) * wu + px + i * stride] as f64;
                        sat[(j + 1) * (sw + 1) + i + 1] = sat[j * (sw + 1) + i + 1] + row;
                    }
                }
                let at = |x: f64, y: f64| -> f64 {
                    // Bilinear in the table: exact for a piecewise-constant image.
                    let (xi, yi) = (x.floor() as usize, y.floor() as usize);
                    let (xi, yi) = (xi.min(sw - 1), yi.min(sh - 1));
                    let (fx, fy) = (x - xi as f64, y - yi as f64);
                    let s = |i: usize, j: usize| sat[j * (sw + 1) + i];
                    let top = s(xi, yi) * (1.0 - fx) + s(xi + 1, yi) * fx;
                    let bottom = s(xi, yi + 1) * (1.0 - fx) + s(xi + 1, yi + 1) * fx;
                    top * (1.0 - fy) + bottom * fy
                };
                tmp.clear();
                tmp.resize(sw * sh, 0.0);
                for j in 0..sh {
                    let y = (py + j * stride) as f64;
                    for i in 0..sw {
                        let x = (px + i * stride) as f64;
                        let r = self.radius_at(x, y, w, h);
                        let idx = (py + j * stride) * wu + px + i * stride;
                        if r < MIN_RADIUS {
                            tmp[j * sw + i] = plane[idx];
                            continue;
                        }
                        // Pixel i covers [i, i + 1); the box is centred on i + 0.5.
                        let a = r * half_width / stride as f64 + 0.5;
                        let (ci, cj) = (i as f64 + 0.5, j as f64 + 0.5);
                        let x0 = (ci - a).max(0.0);
                        let x1 = (ci + a).min(sw as f64);
                        let y0 = (cj - a).max(0.0);
                        let y1 = (cj + a).min(sh as f64);
                        let sum = at(x1, y1) - at(x0, y1) - at(x1, y0) + at(x0, y0);
                        tmp[j * sw + i] = (sum / ((x1 - x0) * (y1 - y0))) as f32;
                    }
                }
                for j in 0..sh {
                    for i in 0..sw {
                        plane[(py + j * stride) * wu + px + i * stride] = tmp[j * sw + i];
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn radius_follows_the_tilt_and_sharp_field_changes_nothing() {
        let f = FocusField {
            defocus_px: 1.0,
            tilt_x_px: 2.0,
            tilt_y_px: 0.0,
        };
        // Left edge: 1 - 2 = -1 -> 1; right edge: 3; centre column: 1.
        assert!((f.radius_at(-0.5, 50.0, 100, 100) - 1.0).abs() < 1e-12);
        assert!((f.radius_at(99.5, 50.0, 100, 100) - 3.0).abs() < 1e-12);
        assert!((f.radius_at(49.5, 10.0, 100, 100) - 1.0).abs() < 1e-12);
        let mut plane: Vec<f32> = (0..64).map(|i| (i * 7 % 13) as f32).collect();
        let before = plane.clone();
        let (mut sat, mut tmp) = (Vec::new(), Vec::new());
        FocusField::SHARP.apply(&mut plane, (8, 8), 1, &mut sat, &mut tmp);
        assert_eq!(plane, before);
        assert!(!FocusField::SHARP.blurs(8, 8));
    }

    #[test]
    fn blur_keeps_the_mean_of_a_flat_plane_and_matches_a_box() {
        let mut flat = vec![0.5f32; 40 * 30];
        let (mut sat, mut tmp) = (Vec::new(), Vec::new());
        let f = FocusField {
            defocus_px: 3.0,
            tilt_x_px: 1.0,
            tilt_y_px: -1.0,
        };
        f.apply(&mut flat, (40, 30), 1, &mut sat, &mut tmp);
        assert!(flat.iter().all(|v| (v - 0.5).abs() < 1e-6));
        // A single bright pixel spreads over a box of the disk's second moment: radius 2 ->
        // half-width 1.732 + 0.5 = 2.232 px, so a 4.46 px wide box of 1 / 4.46^2 = 0.0502.
        let mut dot = vec![0.0f32; 21 * 21];
        dot[10 * 21 + 10] = 1.0;
        let f = FocusField {
            defocus_px: 2.0,
            ..FocusField::SHARP
        };
        f.apply(&mut dot, (21, 21), 1, &mut sat, &mut tmp);
        let total: f32 = dot.iter().sum();
        assert!((total - 1.0).abs() < 1e-4, "{total}");
        assert!(
            (dot[10 * 21 + 10] - 0.0502).abs() < 0.001,
            "{}",
            dot[10 * 21 + 10]
        );
        // Bayer: a site is averaged only with sites of its phase.
        let mut bayer = vec![0.0f32; 16 * 16];
        for y in 0..16 {
            for x in 0..16 {
                bayer[y * 16 + x] = if x % 2 == 0 && y % 2 == 0 { 1.0 } else { 0.0 };
            }
        }
        f.apply(&mut bayer, (16, 16), 2, &mut sat, &mut tmp);
        assert!(bayer[0] > 0.999 && bayer[1].abs() < 1e-6 && bayer[17].abs() < 1e-6);
    }
}
