//! Re-acquiring the track against the mosaic after a reconnect or a recovery: the first new frame
//! is registered against the canvas around the last known pose, so scanning continues onto the
//! same mosaic instead of starting a second one at a guessed place.
//!
//! Coarse to fine: the canvas is sampled into the view the camera would have at the last pose; an
//! exhaustive translation search on 4x-reduced images finds the shift (the scanner may have moved
//! while the camera was away), a full-resolution search refines it to a pixel, and a throw-away
//! [`Engine`] run on (predicted view, new frame) measures the remaining subpixel motion and
//! rotation with the engine's own trackers and RANSAC.

use crate::geometry::{frame_centre, Pose};
use crate::mosaic::{Canvas, Engine, EngineConfig};

/// The registered pose of the first frame after an interruption.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reacquired {
    /// Pose of the new frame on the existing mosaic.
    pub pose: Pose,
    /// Whole-pixel shift of the new frame against the predicted view.
    pub shift: (i32, i32),
    /// RMS gray difference at that shift, over the overlap.
    pub rms_difference: f64,
    /// Fraction of the new frame that overlaps the mosaic at that shift.
    pub overlap: f64,
    /// RANSAC inliers of the fine registration; 0 when it failed and the pose is the coarse one.
    pub inliers: u32,
}

/// What the camera would see at `pose`, sampled from the canvas: RGB, gray and coverage.
fn predicted_view(canvas: &Canvas, pose: Pose, w: u32, h: u32) -> (Vec<u8>, Vec<u8>, Vec<bool>) {
    let n = (w * h) as usize;
    let (mut rgb, mut gray, mut mask) = (vec![0u8; 3 * n], vec![0u8; n], vec![false; n]);
    let (s, c) = pose.theta.sin_cos();
    let centre = frame_centre(w, h);
    let (mut sum, mut count) = (0u64, 0u64);
    for py in 0..h {
        for px in 0..w {
            let (dx, dy) = (px as f64 - centre.x, py as f64 - centre.y);
            let wx = c * dx - s * dy + pose.x;
            let wy = s * dx + c * dy + pose.y;
            let i = (py * w + px) as usize;
            if let Some(p) = canvas.pixel(wx.floor() as i64, wy.floor() as i64) {
                rgb[3 * i..3 * i + 3].copy_from_slice(&p);
                let g = crate::imaging::bayer::gray_of(p[0], p[1], p[2]);
                gray[i] = g;
                mask[i] = true;
                sum += g as u64;
                count += 1;
            }
        }
    }
    // Uncovered pixels take the mean level: black would put strong false corners on the border.
    let fill = sum.checked_div(count).unwrap_or(0) as u8;
    for i in 0..n {
        if !mask[i] {
            gray[i] = fill;
            rgb[3 * i..3 * i + 3].fill(fill);
        }
    }
    (rgb, gray, mask)
}

/// Box-reduces gray and mask by `f` (a block is valid when fully covered).
fn reduce(
    gray: &[u8],
    mask: &[bool],
    w: usize,
    h: usize,
    f: usize,
) -> (Vec<f32>, Vec<bool>, usize, usize) {
    let (rw, rh) = (w / f, h / f);
    let mut g = vec![0f32; rw * rh];
    let mut m = vec![false; rw * rh];
    for y in 0..rh {
        for x in 0..rw {
            let (mut s, mut all) = (0u32, true);
            for yy in 0..f {
                for xx in 0..f {
                    let i = (y * f + yy) * w + x * f + xx;
                    s += gray[i] as u32;
                    all &= mask[i];
                }
            }
            g[y * rw + x] = s as f32 / (f * f) as f32;
            m[y * rw + x] = all;
        }
    }
    (g, m, rw, rh)
}

/// Mean squared difference of `new(x, y)` and `pred(x + dx, y + dy)` over valid pixels, with the
/// fraction of `new` that overlapped.
#[allow(clippy::too_many_arguments)]
fn cost(
    new: &[f32],
    pred: &[f32],
    mask: &[bool],
    w: usize,
    h: usize,
    dx: i64,
    dy: i64,
    step: usize,
) -> (f64, f64) {
    let (mut sum, mut count, mut total) = (0f64, 0u64, 0u64);
    for y in (0..h).step_by(step) {
        let py = y as i64 + dy;
        for x in (0..w).step_by(step) {
            total += 1;
            let px = x as i64 + dx;
            if py < 0 || px < 0 || py >= h as i64 || px >= w as i64 {
                continue;
            }
            let j = py as usize * w + px as usize;
            if !mask[j] {
                continue;
            }
            let d = (new[y * w + x] - pred[j]) as f64;
            sum += d * d;
            count += 1;
        }
    }
    if count == 0 {
        return (f64::INFINITY, 0.0);
    }
    (sum / count as f64, count as f64 / total.max(1) as f64)
}

/// Registers a new frame (`gray` and `rgb`, `width` x `height`) against `canvas` around `around`,
/// searching shifts up to `search_px` pixels. `None` when the mosaic under the search area is too
/// small to register against (less than a quarter of the frame overlaps).
#[allow(clippy::too_many_arguments)]
pub fn reacquire(
    canvas: &Canvas,
    gray: &[u8],
    rgb: &[u8],
    width: u32,
    height: u32,
    around: Pose,
    search_px: u32,
    config: &EngineConfig,
) -> Option<Reacquired> {
    let (w, h) = (width as usize, height as usize);
    if gray.len() != w * h || rgb.len() != 3 * w * h {
        return None;
    }
    const MIN_OVERLAP: f64 = 0.25;
    let (_, pred_gray, mask) = predicted_view(canvas, around, width, height);
    if mask.iter().filter(|&&m| m).count() < (w * h) / 10 {
        return None;
    }
    let new_mask = vec![true; w * h];
    let f = 4usize;
    let (rn, _, rw, rh) = reduce(gray, &new_mask, w, h, f);
    let (rp, rm, _, _) = reduce(&pred_gray, &mask, w, h, f);
    let r = (search_px as usize).div_ceil(f) as i64;
    let mut best = (f64::INFINITY, 0.0, 0i64, 0i64);
    for dy in -r..=r {
        for dx in -r..=r {
            let (c, overlap) = cost(&rn, &rp, &rm, rw, rh, dx, dy, 1);
            if overlap >= MIN_OVERLAP && c < best.0 {
                best = (c, overlap, dx, dy);
            }
        }
    }
    if !best.0.is_finite() {
        return None;
    }
    let fine_new: Vec<f32> = gray.iter().map(|&g| g as f32).collect();
    let fine_pred: Vec<f32> = pred_gray.iter().map(|&g| g as f32).collect();
    let (cx, cy) = (best.2 * f as i64, best.3 * f as i64);
    let mut fine = (f64::INFINITY, 0.0, cx, cy);
    for dy in cy - f as i64..=cy + f as i64 {
        for dx in cx - f as i64..=cx + f as i64 {
            let (c, overlap) = cost(&fine_new, &fine_pred, &mask, w, h, dx, dy, 2);
            if overlap >= MIN_OVERLAP && c < fine.0 {
                fine = (c, overlap, dx, dy);
            }
        }
    }
    if !fine.0.is_finite() {
        return None;
    }
    let (dx, dy) = (fine.2, fine.3);
    let centre = frame_centre(width, height);
    let (x, y) = around.pixel_to_world(centre.x + dx as f64, centre.y + dy as f64, width, height);
    let coarse = Pose::new(x, y, around.theta);
    let mut result = Reacquired {
        pose: coarse,
        shift: (dx as i32, dy as i32),
        rms_difference: fine.0.sqrt(),
        overlap: fine.1,
        inliers: 0,
    };
    // Subpixel motion and rotation: the engine's own registration of (predicted view, frame).
    let (prgb, pgray, _) = predicted_view(canvas, coarse, width, height);
    let Ok(mut engine) = Engine::new(config.clone(), width, height) else {
        return Some(result);
    };
    if engine.process(&pgray, &prgb, 1).is_err() {
        return Some(result);
    }
    match engine.process(gray, rgb, 1) {
        Ok(report) if report.status.is_tracked() => {
            result.pose = Pose::from_rigid(coarse.to_rigid().compose(&report.pose.to_rigid()));
            result.inliers = report.inliers;
        }
        _ => tracing::debug!("fine re-acquisition failed; keeping the whole-pixel pose"),
    }
    Some(result)
}
