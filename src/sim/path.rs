//! Camera paths over the surface: the true poses of the thesis' experiments (raster sweep, closed
//! loop, stationary, speed ramp, rotation ramp) and a figure-eight for the webcam.
//!
//! Poses are in world (surface) coordinates, camera pixels, centred on each path's `centre`. Hand-like
//! jitter is smooth seeded noise: a sum of sinusoids with random periods and phases, never a per-frame
//! random step (a hand does not teleport).

use std::f64::consts::{PI, TAU};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::geometry::Pose;

/// Smooth noise in -1..=1: a normalised sum of sinusoids.
struct Wobble {
    terms: Vec<(f64, f64, f64)>,
}

impl Wobble {
    /// Periods between `min_period` and `max_period` frames.
    fn new(rng: &mut ChaCha8Rng, terms: usize, min_period: f64, max_period: f64) -> Self {
        let raw: Vec<(f64, f64, f64)> = (0..terms)
            .map(|_| {
                (
                    rng.gen_range(0.5..1.0),
                    TAU / rng.gen_range(min_period..max_period),
                    rng.gen_range(0.0..TAU),
                )
            })
            .collect();
        let total: f64 = raw.iter().map(|t| t.0).sum();
        Wobble {
            terms: raw.into_iter().map(|(a, f, p)| (a / total, f, p)).collect(),
        }
    }

    /// Periodic over `period` frames: every frequency a whole number of cycles, so a closed loop
    /// ends exactly where it began.
    fn periodic(
        rng: &mut ChaCha8Rng,
        terms: usize,
        period: f64,
        min_cycles: u32,
        max_cycles: u32,
    ) -> Self {
        let raw: Vec<(f64, f64, f64)> = (0..terms)
            .map(|_| {
                (
                    rng.gen_range(0.5..1.0),
                    TAU * rng.gen_range(min_cycles..=max_cycles) as f64 / period,
                    rng.gen_range(0.0..TAU),
                )
            })
            .collect();
        let total: f64 = raw.iter().map(|t| t.0).sum();
        Wobble {
            terms: raw.into_iter().map(|(a, f, p)| (a / total, f, p)).collect(),
        }
    }

    fn at(&self, t: f64) -> f64 {
        self.terms
            .iter()
            .map(|(a, f, p)| a * (f * t + p).sin())
            .sum()
    }
}

/// A serpentine raster sweep, as an operator scans a page row by row.
#[derive(Debug, Clone, PartialEq)]
pub struct Raster {
    pub frames: usize,
    /// Camera frame size (sets the row spacing and length).
    pub view: (u32, u32),
    /// Area covered, in views, at most (the row length is fitted to `frames` at the given speeds).
    pub views_x: f64,
    pub views_y: f64,
    pub rows: usize,
    /// Speed range in px/frame: fastest along the rows, slowest in the turns.
    pub min_step: f64,
    pub max_step: f64,
    pub max_rotation_deg: f64,
    /// Sideways hand wobble, px.
    pub wobble_px: f64,
    pub centre: (f64, f64),
    pub seed: u64,
}

impl Default for Raster {
    /// The sweep of issue 2: 756 frames, about 3.6 x 2.5 views of the FO323C, 6-12 px/frame, +-2 deg.
    fn default() -> Self {
        Raster {
            frames: 756,
            view: (1024, 768),
            views_x: 3.6,
            views_y: 2.5,
            rows: 3,
            min_step: 6.0,
            max_step: 12.0,
            max_rotation_deg: 2.0,
            wobble_px: 6.0,
            centre: (2048.0, 1536.0),
            seed: 1,
        }
    }
}

/// The raster sweep's poses.
pub fn raster(p: &Raster) -> Vec<Pose> {
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let rows = p.rows.max(1);
    let (vw, vh) = (p.view.0 as f64, p.view.1 as f64);
    let row_len_max = ((p.views_x - 1.0) * vw).max(vw * 0.25);
    let dy = if rows > 1 {
        (p.views_y - 1.0).max(0.0) * vh / (rows - 1) as f64
    } else {
        0.0
    };
    let speed_wobble = Wobble::new(&mut rng, 3, 40.0, 160.0);
    let side = Wobble::new(&mut rng, 3, 60.0, 300.0);
    let turn = Wobble::new(&mut rng, 4, 50.0, 250.0);
    let frames = p.frames.max(2);
    // Fit the row length so that the sweep takes exactly `frames` frames: bisection on the length.
    let build = |len: f64| -> Vec<(f64, f64)> {
        let poly = serpentine(rows, len, dy);
        let radius = (dy * 0.5).min(len * 0.25).max(1.0);
        let dense = round_corners(&poly, radius);
        walk(&dense, usize::MAX, |s, dist_to_corner| {
            let slow = (1.0 - dist_to_corner / (3.0 * radius)).clamp(0.0, 1.0);
            let v = p.max_step - (p.max_step - p.min_step) * (0.5 - 0.5 * (PI * slow).cos());
            (v * (1.0 + 0.08 * speed_wobble.at(s / p.max_step))).clamp(p.min_step, p.max_step)
        })
    };
    let (mut lo, mut hi) = (1.0, row_len_max);
    if build(hi).len() > frames {
        for _ in 0..50 {
            let mid = 0.5 * (lo + hi);
            if build(mid).len() > frames {
                hi = mid;
            } else {
                lo = mid;
            }
        }
    } else {
        lo = hi;
    }
    let mut pts = build(lo);
    pts.truncate(frames);
    while pts.len() < frames {
        let last = *pts.last().unwrap_or(&(0.0, 0.0));
        pts.push(last);
    }
    let len = lo;
    let (ox, oy) = (
        p.centre.0 - len / 2.0,
        p.centre.1 - dy * (rows - 1) as f64 / 2.0,
    );
    let rot = p.max_rotation_deg.to_radians();
    pts.iter()
        .enumerate()
        .map(|(k, &(x, y))| {
            let t = k as f64;
            Pose::new(
                ox + x + 0.3 * p.wobble_px * side.at(t + 1000.0),
                oy + y + p.wobble_px * side.at(t),
                rot * turn.at(t),
            )
        })
        .collect()
}

fn serpentine(rows: usize, len: f64, dy: f64) -> Vec<(f64, f64)> {
    let mut poly = Vec::new();
    for r in 0..rows {
        let y = r as f64 * dy;
        if r % 2 == 0 {
            poly.push((0.0, y));
            poly.push((len, y));
        } else {
            poly.push((len, y));
            poly.push((0.0, y));
        }
    }
    poly
}

/// A dense polyline (0.25 px steps) with each interior corner replaced by a circular arc of
/// `radius`, and for each point its distance along the path to the nearest corner.
fn round_corners(poly: &[(f64, f64)], radius: f64) -> Vec<((f64, f64), f64)> {
    let step = 0.25;
    let mut pts: Vec<(f64, f64)> = Vec::new();
    let mut corner_at: Vec<usize> = Vec::new();
    let n = poly.len();
    let sub = |a: (f64, f64), b: (f64, f64)| (a.0 - b.0, a.1 - b.1);
    let norm = |a: (f64, f64)| (a.0 * a.0 + a.1 * a.1).sqrt();
    let mut start = poly[0];
    for i in 1..n {
        let end = poly[i];
        let seg = sub(end, start);
        let l = norm(seg);
        let dir = if l > 0.0 {
            (seg.0 / l, seg.1 / l)
        } else {
            (1.0, 0.0)
        };
        let has_next = i + 1 < n;
        let r = if has_next { radius.min(l * 0.5) } else { 0.0 };
        let stop = (end.0 - dir.0 * r, end.1 - dir.1 * r);
        let run = norm(sub(stop, start));
        let k = (run / step).ceil().max(1.0) as usize;
        for j in 0..k {
            let f = j as f64 / k as f64;
            pts.push((
                start.0 + (stop.0 - start.0) * f,
                start.1 + (stop.1 - start.1) * f,
            ));
        }
        if has_next {
            let next = poly[i + 1];
            let seg2 = sub(next, end);
            let l2 = norm(seg2);
            let dir2 = if l2 > 0.0 {
                (seg2.0 / l2, seg2.1 / l2)
            } else {
                dir
            };
            let r2 = radius.min(l2 * 0.5).min(r);
            let from = stop;
            let to = (end.0 + dir2.0 * r2, end.1 + dir2.1 * r2);
            // Quadratic Bezier through the corner: smooth, tangent to both segments.
            let k = ((2.0 * r.max(r2)) / step).ceil().max(2.0) as usize;
            corner_at.push(pts.len() + k / 2);
            for j in 0..k {
                let t = j as f64 / k as f64;
                let a = (1.0 - t) * (1.0 - t);
                let b = 2.0 * t * (1.0 - t);
                let c = t * t;
                pts.push((
                    a * from.0 + b * end.0 + c * to.0,
                    a * from.1 + b * end.1 + c * to.1,
                ));
            }
            start = to;
        } else {
            pts.push(end);
        }
    }
    // Arc length of every point and distance to the nearest corner along the path.
    let mut s = vec![0.0; pts.len()];
    for i in 1..pts.len() {
        s[i] = s[i - 1] + norm(sub(pts[i], pts[i - 1]));
    }
    let corners: Vec<f64> = corner_at.iter().map(|&i| s[i.min(pts.len() - 1)]).collect();
    pts.iter()
        .zip(&s)
        .map(|(&p, &si)| {
            let d = corners
                .iter()
                .map(|c| (c - si).abs())
                .fold(f64::INFINITY, f64::min);
            (p, d)
        })
        .collect()
}

/// Walks a dense path at `speed(arc_length, distance_to_corner)` px/frame, one point a frame,
/// until its end (or `max_frames`).
fn walk(
    dense: &[((f64, f64), f64)],
    max_frames: usize,
    speed: impl Fn(f64, f64) -> f64,
) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    if dense.is_empty() {
        return out;
    }
    let mut s_acc = vec![0.0; dense.len()];
    for i in 1..dense.len() {
        let (a, b) = (dense[i - 1].0, dense[i].0);
        s_acc[i] = s_acc[i - 1] + ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
    }
    let total = s_acc[dense.len() - 1];
    let mut s = 0.0;
    let mut i = 0;
    while out.len() < max_frames {
        while i + 1 < dense.len() && s_acc[i + 1] < s {
            i += 1;
        }
        if i + 1 >= dense.len() {
            out.push(dense[dense.len() - 1].0);
            break;
        }
        let f = (s - s_acc[i]) / (s_acc[i + 1] - s_acc[i]).max(1e-12);
        let (a, b) = (dense[i].0, dense[i + 1].0);
        out.push((a.0 + (b.0 - a.0) * f, a.1 + (b.1 - a.1) * f));
        let d = dense[i].1;
        s += speed(s, d).max(1e-3);
        if s > total {
            out.push(dense[dense.len() - 1].0);
            break;
        }
    }
    out
}

/// A closed loop: an ellipse walked once at varying speed with wobble that is periodic over the
/// loop, so the last frame is exactly the first.
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoop {
    pub frames: usize,
    pub radius_x: f64,
    pub radius_y: f64,
    pub max_rotation_deg: f64,
    pub wobble_px: f64,
    pub centre: (f64, f64),
    pub seed: u64,
}

impl Default for ClosedLoop {
    /// 400 frames around a 1200 x 840 px ellipse: about 8 px/frame.
    fn default() -> Self {
        ClosedLoop {
            frames: 400,
            radius_x: 600.0,
            radius_y: 420.0,
            max_rotation_deg: 2.0,
            wobble_px: 6.0,
            centre: (2048.0, 1536.0),
            seed: 2,
        }
    }
}

pub fn closed_loop(p: &ClosedLoop) -> Vec<Pose> {
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let frames = p.frames.max(2);
    let period = (frames - 1) as f64;
    let side = Wobble::periodic(&mut rng, 3, period, 2, 7);
    let turn = Wobble::periodic(&mut rng, 3, period, 2, 6);
    let pace = rng.gen_range(0.0..TAU);
    let rot = p.max_rotation_deg.to_radians();
    let mut poses: Vec<Pose> = (0..frames)
        .map(|k| {
            let u = k as f64 / period;
            // A speed that varies by about +-25 % around the loop, still ending at 2 pi.
            let phi = TAU * u + 0.25 * ((TAU * u + pace).sin() - pace.sin());
            let r = p.wobble_px * side.at(k as f64);
            let (s, c) = phi.sin_cos();
            Pose::new(
                p.centre.0 + (p.radius_x + r) * c,
                p.centre.1 + (p.radius_y + r) * s,
                rot * (turn.at(k as f64) - turn.at(0.0)) * 0.5,
            )
        })
        .collect();
    poses[frames - 1] = poses[0];
    poses
}

/// The camera held still: every pose the same.
pub fn stationary(frames: usize, centre: (f64, f64)) -> Vec<Pose> {
    vec![Pose::new(centre.0, centre.1, 0.0); frames]
}

/// A straight run whose speed grows linearly from `start_speed` to `end_speed` px/frame. Long ramps
/// run off the surface into its mirror image, which the renderer continues seamlessly.
#[derive(Debug, Clone, PartialEq)]
pub struct SpeedRamp {
    pub frames: usize,
    pub start_speed: f64,
    pub end_speed: f64,
    /// Direction of motion in degrees (0 = +x).
    pub direction_deg: f64,
    pub wobble_px: f64,
    pub centre: (f64, f64),
    pub seed: u64,
}

impl Default for SpeedRamp {
    /// 2 -> 60 px/frame over 240 frames (0.24 px/frame per frame).
    fn default() -> Self {
        SpeedRamp {
            frames: 240,
            start_speed: 2.0,
            end_speed: 60.0,
            direction_deg: 0.0,
            wobble_px: 3.0,
            centre: (2048.0, 1536.0),
            seed: 3,
        }
    }
}

pub fn speed_ramp(p: &SpeedRamp) -> Vec<Pose> {
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let side = Wobble::new(&mut rng, 3, 40.0, 200.0);
    let frames = p.frames.max(2);
    let (s, c) = p.direction_deg.to_radians().sin_cos();
    let mut along = Vec::with_capacity(frames);
    let mut pos = 0.0;
    for k in 0..frames {
        along.push(pos);
        let f = k as f64 / (frames - 1) as f64;
        pos += p.start_speed + (p.end_speed - p.start_speed) * f;
    }
    let half = along[frames - 1] / 2.0;
    along
        .iter()
        .enumerate()
        .map(|(k, &a)| {
            let a = a - half;
            let off = p.wobble_px * side.at(k as f64);
            Pose::new(
                p.centre.0 + a * c - off * s,
                p.centre.1 + a * s + off * c,
                0.0,
            )
        })
        .collect()
}

/// A straight run at a given speed for every frame: `speeds[k]` px/frame from frame `k` to `k + 1`
/// (so `speeds` has one entry fewer than the poses). Starts from standstill (`0, 0, ..., 28`) and
/// bursts of fast motion are built from it. The run is centred on `centre`; `wobble_px` of smooth
/// sideways hand wobble.
#[derive(Debug, Clone, PartialEq)]
pub struct StraightRun {
    pub speeds: Vec<f64>,
    /// Direction of motion in degrees (0 = +x).
    pub direction_deg: f64,
    pub wobble_px: f64,
    pub centre: (f64, f64),
    pub seed: u64,
}

impl StraightRun {
    /// `still` frames at rest, then `moving` frames at `speed` px/frame from one frame to the next:
    /// motion that starts at full speed, with no prediction to go by.
    pub fn from_standstill(still: usize, speed: f64, moving: usize) -> Self {
        let mut speeds = vec![0.0; still.saturating_sub(1)];
        speeds.extend(std::iter::repeat_n(speed, moving));
        StraightRun {
            speeds,
            direction_deg: 0.0,
            wobble_px: 0.0,
            centre: (2048.0, 1536.0),
            seed: 5,
        }
    }

    /// `cruise` px/frame, then a burst: up to `burst` px/frame within `ramp` frames, held for
    /// `held` frames, and back down to `cruise`; `before` and `after` frames of cruising around it.
    pub fn burst(
        cruise: f64,
        burst: f64,
        ramp: usize,
        held: usize,
        before: usize,
        after: usize,
    ) -> Self {
        let ramp = ramp.max(1);
        let mut speeds = vec![cruise; before];
        let step = |i: usize| cruise + (burst - cruise) * (i + 1) as f64 / ramp as f64;
        speeds.extend((0..ramp).map(step));
        speeds.extend(std::iter::repeat_n(burst, held));
        speeds.extend((0..ramp).rev().map(step));
        speeds.extend(std::iter::repeat_n(cruise, after));
        StraightRun {
            speeds,
            direction_deg: 0.0,
            wobble_px: 2.0,
            centre: (2048.0, 1536.0),
            seed: 6,
        }
    }
}

pub fn straight_run(p: &StraightRun) -> Vec<Pose> {
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let side = Wobble::new(&mut rng, 3, 40.0, 200.0);
    let (s, c) = p.direction_deg.to_radians().sin_cos();
    let mut along = Vec::with_capacity(p.speeds.len() + 1);
    let mut pos = 0.0;
    along.push(pos);
    for v in &p.speeds {
        pos += v;
        along.push(pos);
    }
    let half = pos / 2.0;
    along
        .iter()
        .enumerate()
        .map(|(k, &a)| {
            let a = a - half;
            let off = p.wobble_px * side.at(k as f64);
            Pose::new(
                p.centre.0 + a * c - off * s,
                p.centre.1 + a * s + off * c,
                0.0,
            )
        })
        .collect()
}

/// Rotation whose rate grows linearly from 0 to `max_rate_deg` per frame while the camera moves at
/// `speed` px/frame along x.
#[derive(Debug, Clone, PartialEq)]
pub struct RotationRamp {
    pub frames: usize,
    pub max_rate_deg: f64,
    pub speed: f64,
    pub centre: (f64, f64),
}

impl Default for RotationRamp {
    fn default() -> Self {
        RotationRamp {
            frames: 300,
            max_rate_deg: 5.0,
            speed: 2.0,
            centre: (2048.0, 1536.0),
        }
    }
}

pub fn rotation_ramp(p: &RotationRamp) -> Vec<Pose> {
    let frames = p.frames.max(2);
    let x0 = p.centre.0 - p.speed * (frames - 1) as f64 / 2.0;
    let mut theta = 0.0;
    (0..frames)
        .map(|k| {
            let pose = Pose::new(
                x0 + p.speed * k as f64,
                p.centre.1,
                crate::geometry::wrap_angle(theta),
            );
            let rate = p.max_rate_deg.to_radians() * k as f64 / (frames - 1) as f64;
            theta += rate;
            pose
        })
        .collect()
}

/// A figure-eight (Lissajous 1:2) for the webcam, with gentle periodic rotation.
#[derive(Debug, Clone, PartialEq)]
pub struct FigureEight {
    pub frames: usize,
    pub half_width: f64,
    pub half_height: f64,
    pub max_rotation_deg: f64,
    pub centre: (f64, f64),
    pub seed: u64,
}

impl Default for FigureEight {
    /// 600 frames over a 600 x 400 px eight: about 3 px/frame for the 320x240 webcam.
    fn default() -> Self {
        FigureEight {
            frames: 600,
            half_width: 300.0,
            half_height: 200.0,
            max_rotation_deg: 3.0,
            centre: (2048.0, 1536.0),
            seed: 4,
        }
    }
}

pub fn figure_eight(p: &FigureEight) -> Vec<Pose> {
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let frames = p.frames.max(2);
    let period = (frames - 1) as f64;
    let turn = Wobble::periodic(&mut rng, 3, period, 1, 4);
    let rot = p.max_rotation_deg.to_radians();
    (0..frames)
        .map(|k| {
            let phi = TAU * k as f64 / period;
            Pose::new(
                p.centre.0 + p.half_width * phi.sin(),
                p.centre.1 + p.half_height * (2.0 * phi).sin(),
                rot * (turn.at(k as f64) - turn.at(0.0)) * 0.5,
            )
        })
        .collect()
}

/// Surface poses re-expressed so that frame 0 is (0, 0, 0): the truth an engine estimates.
pub fn relative_truth(poses: &[Pose]) -> Vec<Pose> {
    match poses.first() {
        Some(&origin) => poses.iter().map(|p| p.relative_to(origin)).collect(),
        None => Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn steps(poses: &[Pose]) -> Vec<f64> {
        poses
            .windows(2)
            .map(|w| ((w[1].x - w[0].x).powi(2) + (w[1].y - w[0].y).powi(2)).sqrt())
            .collect()
    }

    #[test]
    fn raster_matches_issue_spec() {
        let p = Raster::default();
        let poses = raster(&p);
        assert_eq!(poses.len(), 756);
        let st = steps(&poses);
        // Wobble adds a little to the nominal 6-12 px/frame.
        let max = st.iter().cloned().fold(0.0, f64::max);
        let min = st.iter().cloned().fold(f64::INFINITY, f64::min);
        assert!(max < 13.5 && min > 4.0, "steps {min}..{max}");
        let rot_max = poses.iter().map(|p| p.theta.abs()).fold(0.0, f64::max);
        assert!(rot_max <= 2f64.to_radians() + 1e-12);
        let (x0, x1) = poses
            .iter()
            .fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.x), a.1.max(p.x)));
        let (y0, y1) = poses
            .iter()
            .fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.y), a.1.max(p.y)));
        let views_x = (x1 - x0) / 1024.0 + 1.0;
        let views_y = (y1 - y0) / 768.0 + 1.0;
        assert!(views_x > 2.8 && views_x < 3.7, "views_x {views_x}");
        assert!(views_y > 2.35 && views_y < 2.65, "views_y {views_y}");
        assert_eq!(poses, raster(&p), "deterministic");
    }

    #[test]
    fn closed_loop_returns_exactly() {
        let poses = closed_loop(&ClosedLoop::default());
        assert_eq!(poses.len(), 400);
        assert_eq!(poses[0], poses[399]);
        let st = steps(&poses);
        let mean = st.iter().sum::<f64>() / st.len() as f64;
        assert!(mean > 5.0 && mean < 12.0, "{mean}");
        // The one-before-last step is as small as the others: no jump to close the loop.
        assert!(st[398] < 2.0 * mean);
    }

    #[test]
    fn ramps_reach_their_rates() {
        let p = SpeedRamp {
            end_speed: 200.0,
            wobble_px: 0.0,
            ..SpeedRamp::default()
        };
        let st = steps(&speed_ramp(&p));
        assert!((st[0] - 2.0).abs() < 1e-9);
        assert!((st[st.len() - 1] - 200.0).abs() < 1.0);
        let r = rotation_ramp(&RotationRamp::default());
        let last = crate::geometry::wrap_angle(r[299].theta - r[298].theta).to_degrees();
        assert!((last - 5.0 * 298.0 / 299.0).abs() < 1e-9, "{last}");
        assert!((r[1].x - r[0].x - 2.0).abs() < 1e-12);
        let s = stationary(300, (10.0, 20.0));
        assert!(s.iter().all(|p| *p == Pose::new(10.0, 20.0, 0.0)));
    }

    #[test]
    fn straight_runs_keep_their_speeds() {
        let p = StraightRun::from_standstill(5, 28.0, 10);
        let poses = straight_run(&p);
        assert_eq!(poses.len(), 15);
        let st = steps(&poses);
        assert!(st[..4].iter().all(|&v| v == 0.0), "{st:?}");
        assert!(st[4..].iter().all(|&v| (v - 28.0).abs() < 1e-9), "{st:?}");
        let b = straight_run(&StraightRun {
            wobble_px: 0.0,
            ..StraightRun::burst(10.0, 150.0, 5, 4, 20, 20)
        });
        let st = steps(&b);
        let max = st.iter().cloned().fold(0.0, f64::max);
        assert!((max - 150.0).abs() < 1e-9 && (st[0] - 10.0).abs() < 1e-9);
        assert_eq!(st.iter().filter(|&&v| v == 150.0).count(), 6);
    }

    #[test]
    fn relative_truth_starts_at_origin_and_preserves_motion() {
        let poses = figure_eight(&FigureEight::default());
        let rel = relative_truth(&poses);
        assert_eq!(rel[0], Pose::ORIGIN);
        // Frame-to-frame motion is the same in both frames of reference.
        for k in [1usize, 100, 599] {
            let a = poses[k].relative_to(poses[k - 1]);
            let b = rel[k].relative_to(rel[k - 1]);
            assert!(
                (a.x - b.x).abs() < 1e-9
                    && (a.y - b.y).abs() < 1e-9
                    && (a.theta - b.theta).abs() < 1e-12
            );
        }
    }
}
