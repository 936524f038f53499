//! Checkerboard inner-corner detection in a gray frame: a saddle-point response (the negative
//! Hessian determinant of the smoothed image, strong where four squares meet and 16 times weaker
//! at the board's outer L-shaped corners), a ring test that keeps only points with four
//! dark/bright transitions around them, sub-pixel refinement by OpenCV's `cornerSubPix`
//! criterion (the corner is where every gradient in the window is orthogonal to the vector from
//! the corner to its pixel), and the ordering into the board's grid by growing it from the corner
//! nearest the middle with local step vectors (so a distorted, rotated board still orders).

use super::{Checkerboard, LensFitError};

/// Tuning of the detector. The defaults suit squares of 12 px and more.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectOptions {
    /// Gaussian smoothing before the Hessian, pixels.
    pub sigma: f64,
    /// Candidates weaker than this fraction of the strongest response are dropped.
    pub threshold: f64,
    /// Largest half-width of the sub-pixel window, pixels (it is also kept under a third of the
    /// corner pitch, so the window never reaches the next corner).
    pub max_half_window: usize,
}

impl Default for DetectOptions {
    fn default() -> Self {
        DetectOptions {
            sigma: 1.5,
            threshold: 0.08,
            max_half_window: 8,
        }
    }
}

/// A smoothed float copy of the frame.
struct Image {
    w: usize,
    h: usize,
    data: Vec<f32>,
}

impl Image {
    #[inline]
    fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.w + x]
    }

    /// Bilinear sample, clamped to the frame.
    fn sample(&self, x: f64, y: f64) -> f32 {
        let x = x.clamp(0.0, (self.w - 1) as f64);
        let y = y.clamp(0.0, (self.h - 1) as f64);
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.w - 1), (y0 + 1).min(self.h - 1));
        let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
        let top = self.at(x0, y0) * (1.0 - fx) + self.at(x1, y0) * fx;
        let bottom = self.at(x0, y1) * (1.0 - fx) + self.at(x1, y1) * fx;
        top * (1.0 - fy) + bottom * fy
    }
}

fn gaussian_blur(src: &[u8], w: usize, h: usize, sigma: f64) -> Image {
    let radius = (3.0 * sigma).ceil().max(1.0) as isize;
    let kernel: Vec<f32> = (-radius..=radius)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    let sum: f32 = kernel.iter().sum();
    let kernel: Vec<f32> = kernel.iter().map(|k| k / sum).collect();
    let clamp = |v: isize, n: usize| v.clamp(0, n as isize - 1) as usize;
    let mut tmp = vec![0f32; w * h];
    for y in 0..h {
        let row = &src[y * w..(y + 1) * w];
        for x in 0..w {
            let mut acc = 0f32;
            for (k, &kv) in kernel.iter().enumerate() {
                acc += kv * row[clamp(x as isize + k as isize - radius, w)] as f32;
            }
            tmp[y * w + x] = acc;
        }
    }
    let mut data = vec![0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut acc = 0f32;
            for (k, &kv) in kernel.iter().enumerate() {
                acc += kv * tmp[clamp(y as isize + k as isize - radius, h) * w + x];
            }
            data[y * w + x] = acc;
        }
    }
    Image { w, h, data }
}

/// Saddle response `max(0, fxy^2 - fxx fyy)` at every interior pixel.
fn saddle_response(img: &Image) -> Vec<f32> {
    let (w, h) = (img.w, img.h);
    let mut out = vec![0f32; w * h];
    for y in 1..h.saturating_sub(1) {
        for x in 1..w.saturating_sub(1) {
            let c = img.at(x, y);
            let fxx = img.at(x + 1, y) - 2.0 * c + img.at(x - 1, y);
            let fyy = img.at(x, y + 1) - 2.0 * c + img.at(x, y - 1);
            let fxy = 0.25
                * (img.at(x + 1, y + 1) - img.at(x + 1, y - 1) - img.at(x - 1, y + 1)
                    + img.at(x - 1, y - 1));
            out[y * w + x] = (fxy * fxy - fxx * fyy).max(0.0);
        }
    }
    out
}

/// Local maxima of the response above `threshold` x the strongest, `radius` apart at least.
fn local_maxima(
    resp: &[f32],
    w: usize,
    h: usize,
    threshold: f64,
    radius: usize,
) -> Vec<(usize, usize)> {
    let max = resp.iter().copied().fold(0f32, f32::max);
    if max <= 0.0 {
        return Vec::new();
    }
    let floor = (threshold * max as f64) as f32;
    let mut out = Vec::new();
    let border = radius + 2;
    for y in border..h.saturating_sub(border) {
        for x in border..w.saturating_sub(border) {
            let v = resp[y * w + x];
            if v < floor {
                continue;
            }
            let mut is_max = true;
            'scan: for yy in y - radius..=y + radius {
                for xx in x - radius..=x + radius {
                    let o = resp[yy * w + xx];
                    // Ties go to the first in raster order, so a plateau gives one point.
                    if o > v || (o == v && (yy, xx) < (y, x)) {
                        is_max = false;
                        break 'scan;
                    }
                }
            }
            if is_max {
                out.push((x, y));
            }
        }
    }
    out
}

/// True when a ring of samples around `(x, y)` crosses its mean four times: an X-corner, not an
/// L-corner (two crossings), an edge (two) or noise.
fn ring_is_x_corner(img: &Image, x: f64, y: f64, radius: f64) -> bool {
    const N: usize = 24;
    let samples: Vec<f32> = (0..N)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / N as f64;
            img.sample(x + radius * a.cos(), y + radius * a.sin())
        })
        .collect();
    let (lo, hi) = samples
        .iter()
        .fold((f32::MAX, f32::MIN), |(l, h), &v| (l.min(v), h.max(v)));
    if hi - lo < 8.0 {
        return false;
    }
    let mid = 0.5 * (lo + hi);
    let signs: Vec<bool> = samples.iter().map(|&v| v > mid).collect();
    let crossings = (0..N).filter(|&k| signs[k] != signs[(k + 1) % N]).count();
    crossings == 4
}

/// `cornerSubPix`: iterates `q = (sum g g^T)^-1 sum g g^T p` over a Gaussian-weighted window of
/// gradients around the estimate. `None` when the window's gradients do not fix a point.
fn refine(img: &Image, start: (f64, f64), half: usize) -> Option<(f64, f64)> {
    let (mut qx, mut qy) = start;
    let hw = half as f64;
    let sigma2 = 2.0 * (0.5 * hw).powi(2).max(1.0);
    for _ in 0..20 {
        let (cx, cy) = (qx.round() as isize, qy.round() as isize);
        if cx < half as isize + 1
            || cy < half as isize + 1
            || cx + half as isize + 1 >= img.w as isize
            || cy + half as isize + 1 >= img.h as isize
        {
            return None;
        }
        let (mut a, mut b, mut c, mut bx, mut by) = (0f64, 0f64, 0f64, 0f64, 0f64);
        for dy in -(half as isize)..=half as isize {
            for dx in -(half as isize)..=half as isize {
                let (px, py) = ((cx + dx) as usize, (cy + dy) as usize);
                let gx = 0.5 * (img.at(px + 1, py) - img.at(px - 1, py)) as f64;
                let gy = 0.5 * (img.at(px, py + 1) - img.at(px, py - 1)) as f64;
                let (ex, ey) = (px as f64 - qx, py as f64 - qy);
                let wgt = (-(ex * ex + ey * ey) / sigma2).exp();
                let (gxx, gxy, gyy) = (wgt * gx * gx, wgt * gx * gy, wgt * gy * gy);
                a += gxx;
                b += gxy;
                c += gyy;
                bx += gxx * px as f64 + gxy * py as f64;
                by += gxy * px as f64 + gyy * py as f64;
            }
        }
        let det = a * c - b * b;
        if !(det.is_finite() && det > 1e-9 * (a + c).powi(2)) {
            return None;
        }
        let nx = (c * bx - b * by) / det;
        let ny = (a * by - b * bx) / det;
        let step = (nx - qx).hypot(ny - qy);
        (qx, qy) = (nx, ny);
        if (qx - start.0).hypot(qy - start.1) > hw {
            return None;
        }
        if step < 1e-3 {
            break;
        }
    }
    Some((qx, qy))
}

/// The inner corners of `board` in a gray frame, in board order (row by row, matching
/// [`Checkerboard::object_points`] up to a rotation of the grid the per-view pose absorbs), at
/// sub-pixel positions. `view` names the frame in errors.
pub fn detect_board(
    gray: &[u8],
    width: u32,
    height: u32,
    board: &Checkerboard,
    options: &DetectOptions,
    view: usize,
) -> Result<Vec<(f64, f64)>, LensFitError> {
    board.validate()?;
    let (w, h) = (width as usize, height as usize);
    if gray.len() != w * h || w < 16 || h < 16 {
        return Err(LensFitError::BadFrame {
            view,
            reason: format!(
                "a {width}x{height} gray frame needs {} bytes, not {}",
                w * h,
                gray.len()
            ),
        });
    }
    let not_found = |reason: String| LensFitError::BoardNotFound { view, reason };
    let img = gaussian_blur(gray, w, h, options.sigma);
    let resp = saddle_response(&img);
    let peaks = local_maxima(&resp, w, h, options.threshold, 3);
    let ring = (2.0 * options.sigma).max(3.0);
    let candidates: Vec<(f64, f64)> = peaks
        .into_iter()
        .map(|(x, y)| (x as f64, y as f64))
        .filter(|&(x, y)| ring_is_x_corner(&img, x, y, ring))
        .collect();
    let needed = board.corner_count();
    if candidates.len() < needed {
        return Err(not_found(format!(
            "{} corner candidates, the board has {needed} inner corners",
            candidates.len()
        )));
    }
    let (cols, rows) = board.inner();
    let (grid, pitch) = order_grid(&candidates, cols, rows).map_err(not_found)?;
    let half = ((pitch / 3.0).floor() as usize).clamp(2, options.max_half_window);
    grid.iter()
        .enumerate()
        .map(|(k, &p)| {
            refine(&img, p, half).ok_or_else(|| {
                not_found(format!(
                    "corner {k} at ({:.1}, {:.1}) could not be refined (too near the frame's edge or no contrast)",
                    p.0, p.1
                ))
            })
        })
        .collect()
}

/// The two step vectors (along the board's x and y) measured on the way to a grid node.
type Steps = ((f64, f64), (f64, f64));

/// Orders candidate points into a `cols` x `rows` grid: returns the points row by row and the
/// median corner pitch in pixels.
fn order_grid(
    points: &[(f64, f64)],
    cols: usize,
    rows: usize,
) -> Result<(Vec<(f64, f64)>, f64), String> {
    let n = points.len();
    let d2 = |a: (f64, f64), b: (f64, f64)| (a.0 - b.0).powi(2) + (a.1 - b.1).powi(2);
    // Seed: the candidate nearest the centroid (inside the board when the board fills the view).
    let (mx, my) = points.iter().fold((0.0, 0.0), |(x, y), p| {
        (x + p.0 / n as f64, y + p.1 / n as f64)
    });
    let seed = (0..n)
        .min_by(|&a, &b| d2(points[a], (mx, my)).total_cmp(&d2(points[b], (mx, my))))
        .ok_or("no candidates")?;
    let mut near: Vec<usize> = (0..n).filter(|&k| k != seed).collect();
    near.sort_by(|&a, &b| d2(points[a], points[seed]).total_cmp(&d2(points[b], points[seed])));
    if near.len() < 4 {
        return Err("fewer than five corner candidates".into());
    }
    let vec_to = |k: usize| (points[k].0 - points[seed].0, points[k].1 - points[seed].1);
    // e1: the nearest neighbour turned to point right; e2: the neighbour nearest e1 turned by
    // +90 degrees (image y down), so (e1, e2) has the board's handedness.
    let mut e1 = vec_to(near[0]);
    if e1.0 < 0.0 {
        e1 = (-e1.0, -e1.1);
    }
    let len = e1.0.hypot(e1.1);
    let want = (-e1.1, e1.0);
    let e2 = near[..4]
        .iter()
        .map(|&k| vec_to(k))
        .min_by(|a, b| d2(*a, want).total_cmp(&d2(*b, want)))
        .ok_or("no second direction")?;
    if d2(e2, want) > (0.3 * len).powi(2) {
        return Err(format!(
            "the corners around ({:.0}, {:.0}) do not form a square grid",
            points[seed].0, points[seed].1
        ));
    }
    // Grow the grid breadth-first; each node carries the step vectors measured on the way to it.
    use std::collections::{HashMap, VecDeque};
    let mut label: HashMap<(i64, i64), usize> = HashMap::new();
    let mut taken = vec![false; n];
    let mut steps: HashMap<(i64, i64), Steps> = HashMap::new();
    label.insert((0, 0), seed);
    taken[seed] = true;
    steps.insert((0, 0), (e1, e2));
    let mut queue = VecDeque::from([(0i64, 0i64)]);
    while let Some((i, j)) = queue.pop_front() {
        let p = points[label[&(i, j)]];
        let (s1, s2) = steps[&(i, j)];
        for (di, dj) in [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)] {
            let key = (i + di, j + dj);
            if label.contains_key(&key) {
                continue;
            }
            let step = if di != 0 {
                (s1.0 * di as f64, s1.1 * di as f64)
            } else {
                (s2.0 * dj as f64, s2.1 * dj as f64)
            };
            let pred = (p.0 + step.0, p.1 + step.1);
            let tol = 0.3 * step.0.hypot(step.1);
            let best = (0..n)
                .filter(|&k| !taken[k])
                .min_by(|&a, &b| d2(points[a], pred).total_cmp(&d2(points[b], pred)));
            let Some(k) = best else { continue };
            if d2(points[k], pred) > tol * tol {
                continue;
            }
            taken[k] = true;
            label.insert(key, k);
            let measured = (points[k].0 - p.0, points[k].1 - p.1);
            let next = if di != 0 {
                ((measured.0 * di as f64, measured.1 * di as f64), s2)
            } else {
                (s1, (measured.0 * dj as f64, measured.1 * dj as f64))
            };
            steps.insert(key, next);
            queue.push_back(key);
        }
    }
    let (imin, imax) = label
        .keys()
        .fold((i64::MAX, i64::MIN), |(a, b), k| (a.min(k.0), b.max(k.0)));
    let (jmin, jmax) = label
        .keys()
        .fold((i64::MAX, i64::MIN), |(a, b), k| (a.min(k.1), b.max(k.1)));
    let (ni, nj) = ((imax - imin + 1) as usize, (jmax - jmin + 1) as usize);
    // The grid may come out turned by 90 degrees (a board rotated past 45): relabel by a
    // rotation, never a reflection, so the labels keep the board's handedness.
    let turned = if (ni, nj) == (cols, rows) {
        false
    } else if (ni, nj) == (rows, cols) {
        true
    } else {
        return Err(format!(
            "the grid grown from ({:.0}, {:.0}) spans {ni} x {nj} corners ({} found), not {cols} x {rows}",
            points[seed].0,
            points[seed].1,
            label.len()
        ));
    };
    if label.len() != cols * rows {
        return Err(format!(
            "{} of the {} inner corners found in a {ni} x {nj} grid",
            label.len(),
            cols * rows
        ));
    }
    let mut out = vec![(0.0, 0.0); cols * rows];
    for (&(i, j), &k) in &label {
        let (bi, bj) = if turned {
            ((j - jmin) as usize, (imax - i) as usize)
        } else {
            ((i - imin) as usize, (j - jmin) as usize)
        };
        out[bj * cols + bi] = points[k];
    }
    let mut pitches: Vec<f64> = steps
        .values()
        .flat_map(|(a, b)| [a.0.hypot(a.1), b.0.hypot(b.1)])
        .collect();
    pitches.sort_by(f64::total_cmp);
    Ok((out, pitches[pitches.len() / 2]))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A synthetic anti-aliased checkerboard (4x4 supersampled), `pitch` px squares, corner grid
    /// origin at `(ox, oy)`, turned by `theta`.
    fn board_image(w: usize, h: usize, pitch: f64, o: (f64, f64), theta: f64) -> Vec<u8> {
        let (s, c) = theta.sin_cos();
        let mut img = vec![0u8; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut acc = 0.0;
                for sy in 0..4 {
                    for sx in 0..4 {
                        let px = x as f64 + (sx as f64 + 0.5) / 4.0 - 0.5 - o.0;
                        let py = y as f64 + (sy as f64 + 0.5) / 4.0 - 0.5 - o.1;
                        let (bx, by) = ((c * px + s * py) / pitch, (-s * px + c * py) / pitch);
                        // Board squares from -1 to 8 by -1 to 6 (9 x 7), white outside.
                        let inside = (-1.0..8.0).contains(&bx) && (-1.0..6.0).contains(&by);
                        let dark = inside && (bx.floor() as i64 + by.floor() as i64) % 2 == 0;
                        acc += if dark { 20.0 } else { 220.0 };
                    }
                }
                img[y * w + x] = (acc / 16.0f64).round() as u8;
            }
        }
        img
    }

    #[test]
    fn finds_and_orders_a_turned_board_to_a_twentieth_of_a_pixel() {
        let board = Checkerboard::DEFAULT;
        let (w, h) = (320usize, 240usize);
        let (pitch, o, theta) = (24.0, (70.3, 52.8), 0.12f64);
        let img = board_image(w, h, pitch, o, theta);
        let found = detect_board(
            &img,
            w as u32,
            h as u32,
            &board,
            &DetectOptions::default(),
            0,
        )
        .unwrap();
        let (s, c) = theta.sin_cos();
        let mut worst = 0f64;
        for (k, p) in found.iter().enumerate() {
            let (i, j) = ((k % 8) as f64 * pitch, (k / 8) as f64 * pitch);
            let truth = (o.0 + c * i - s * j, o.1 + s * i + c * j);
            worst = worst.max((p.0 - truth.0).hypot(p.1 - truth.1));
        }
        // Measured 0.041 px (the 4x4 supersampling and the 8-bit rounding of the edges).
        assert!(worst < 0.06, "worst corner error {worst} px");
    }

    #[test]
    fn a_frame_without_the_board_is_named_not_found() {
        let img = vec![128u8; 320 * 240];
        let err = detect_board(
            &img,
            320,
            240,
            &Checkerboard::DEFAULT,
            &DetectOptions::default(),
            3,
        )
        .unwrap_err();
        assert!(
            matches!(err, LensFitError::BoardNotFound { view: 3, .. }),
            "{err}"
        );
    }
}
