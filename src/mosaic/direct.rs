//! Direct rigid registration of a frame against a keyframe, coarse to fine: the inverse-
//! compositional Gauss-Newton method (Baker and Matthews) on the keyframe's high-gradient pixels,
//! with a global gain/offset for exposure changes and Huber weights against outliers.
//!
//! This replaces the thesis' integer SSE search plus inverse-SSE weighting as the accuracy stage:
//! every textured pixel votes, interpolation is continuous (no pull towards integer positions),
//! and the keyframe's templates are never refreshed, so error accumulates only when the keyframe
//! changes. Written by hand because no crate offers IC alignment on `u8` frames without
//! allocation; the Hessian is precomputed once per keyframe.

use nalgebra::{Matrix3, Vector3};

#[cfg(target_arch = "x86_64")]
use super::direct_avx2 as avx2;
use super::pyramid::{Level, Plane, Pyramid};
use crate::geometry::Rigid2;

/// One selected keyframe pixel at one pyramid level.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KeyPoint {
    /// Centred coordinates at this level.
    pub x: f32,
    pub y: f32,
    /// Keyframe value.
    pub value: f32,
    /// Steepest-descent image: d value / d (theta, tx, ty).
    pub jac: [f32; 3],
}

/// The points of a level as columns, for the vectorised solver (`super::direct_avx2`): padded
/// to a multiple of [`COLUMN_LANES`] with points at NaN, which land outside every frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointColumns {
    pub x: Vec<f32>,
    pub y: Vec<f32>,
    pub value: Vec<f32>,
    pub j0: Vec<f32>,
    pub j1: Vec<f32>,
    pub j2: Vec<f32>,
}

/// The vector width the columns are padded to (eight `f32` lanes of AVX2).
pub const COLUMN_LANES: usize = 8;

impl PointColumns {
    fn new(points: &[KeyPoint]) -> Self {
        let len = points.len().div_ceil(COLUMN_LANES) * COLUMN_LANES;
        let column = |f: fn(&KeyPoint) -> f32, pad: f32| {
            let mut c: Vec<f32> = points.iter().map(f).collect();
            c.resize(len, pad);
            c
        };
        PointColumns {
            x: column(|p| p.x, f32::NAN),
            y: column(|p| p.y, f32::NAN),
            value: column(|p| p.value, 0.0),
            j0: column(|p| p.jac[0], 0.0),
            j1: column(|p| p.jac[1], 0.0),
            j2: column(|p| p.jac[2], 0.0),
        }
    }
}

/// A keyframe level: points, the Gauss-Newton Hessian and the level geometry.
#[derive(Debug, Clone, Default)]
pub struct KeyLevel {
    pub points: Vec<KeyPoint>,
    /// The same points as columns.
    pub columns: PointColumns,
    pub width: usize,
    pub height: usize,
    /// Frame centre at this level, `((w-1)/2, (h-1)/2)`.
    pub cx: f32,
    pub cy: f32,
    /// Scale of this level relative to level 0 (1, 1/2, 1/4, ...).
    pub scale: f64,
}

/// The registration template of one keyframe: selected points at every level.
#[derive(Debug, Clone, Default)]
pub struct KeyTemplate {
    pub levels: Vec<KeyLevel>,
}

/// Parameters of point selection and the solver.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DirectConfig {
    /// Pyramid levels (1 = full resolution only).
    pub levels: u32,
    /// At most one point per cell of this side at level 0.
    pub cell: u32,
    /// Points per coarser level at most, roughly: there the cell (halving with each level, down
    /// to 2) grows until the level has no more cells than this. Coarse levels only bring the
    /// motion into the finer level's reach; with the halving alone, level 1 of a 1024x768 frame
    /// had as many points as level 0 and cost as much. Small frames (the webcam) keep the halving.
    pub coarse_points: u32,
    /// Minimum squared gradient magnitude of a selected pixel (gray levels^2 per pixel^2).
    pub min_gradient2: f32,
    /// Gauss-Newton iterations per level at most.
    pub iterations: u32,
    /// Stop iterating at level 0 when the update moves a point by less than this (pixels).
    pub epsilon: f64,
    /// The same on the coarser levels, in that level's pixels: the next finer level refines
    /// anyway, and converging them to `epsilon` took three times the iterations.
    pub coarse_epsilon: f64,
    /// Huber threshold in gray levels.
    pub huber: f32,
    /// Ignore this many pixels at the frame border (vignetting and demosaic edges).
    pub border: u32,
}

impl Default for DirectConfig {
    fn default() -> Self {
        DirectConfig {
            levels: 4,
            cell: 6,
            coarse_points: 16_000,
            min_gradient2: 36.0,
            iterations: 10,
            epsilon: 1e-3,
            coarse_epsilon: 0.02,
            huber: 8.0,
            border: 8,
        }
    }
}

/// Result of one registration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alignment {
    /// Keyframe-centred points to frame-centred points, level 0.
    pub motion: Rigid2,
    /// RMS photometric residual at level 0 over the points inside, gray levels.
    pub rms: f32,
    /// Fraction of those points whose residual is within three Huber thresholds (the ones that
    /// agree: a frame half on blank paper has half its points outside), and their RMS residual.
    pub agreeing: f32,
    pub agreeing_rms: f32,
    /// Fraction of the level-0 points that landed inside the frame.
    pub inside: f32,
    /// Level-0 points used.
    pub points: u32,
    /// Total iterations over all levels.
    pub iterations: u32,
    /// Photometric gain and offset: frame ≈ gain * keyframe + offset.
    pub gain: f32,
    pub offset: f32,
}

impl KeyTemplate {
    /// Selects points and precomputes Jacobians from the keyframe's pyramid.
    pub fn build(pyramid: &Pyramid, config: &DirectConfig) -> Self {
        let mut levels = Vec::with_capacity(pyramid.len());
        for l in 0..pyramid.len() {
            let cell = match l {
                0 => config.cell as usize,
                _ => {
                    let level = match l {
                        0 => (pyramid.base.width, pyramid.base.height),
                        _ => (pyramid.coarse[l - 1].width, pyramid.coarse[l - 1].height),
                    };
                    coarse_cell(config.cell, l, level, config.coarse_points)
                }
            }
            .max(1);
            let border = ((config.border as usize) >> l).max(2);
            let scale = 1.0 / (1u64 << l) as f64;
            let g2 = config.min_gradient2;
            levels.push(match l {
                0 => select_points(&pyramid.base, cell, border, g2, scale),
                _ => select_points(&pyramid.coarse[l - 1], cell, border, g2, scale),
            });
        }
        KeyTemplate { levels }
    }

    /// Level-0 point count.
    pub fn len(&self) -> usize {
        self.levels.first().map_or(0, |l| l.points.len())
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Fraction of level-0 points that `motion` maps inside a frame of the keyframe's size.
    pub fn overlap(&self, motion: &Rigid2) -> f32 {
        let Some(l) = self.levels.first() else {
            return 0.0;
        };
        if l.points.is_empty() {
            return 0.0;
        }
        let (s, c) = (motion.theta.sin() as f32, motion.theta.cos() as f32);
        let (tx, ty) = (motion.t.x as f32, motion.t.y as f32);
        let (wmax, hmax) = ((l.width - 1) as f32, (l.height - 1) as f32);
        // Over the columns (the padding's NaN is never inside), a loop the compiler vectorises;
        // over the points it was as costly as a Gauss-Newton pass (perf, `benches/wholerun.rs`).
        let inside: usize = l
            .columns
            .x
            .iter()
            .zip(&l.columns.y)
            .map(|(&px, &py)| {
                let x = c * px - s * py + tx + l.cx;
                let y = s * px + c * py + ty + l.cy;
                (x >= 0.0 && y >= 0.0 && x < wmax && y < hmax) as usize
            })
            .sum();
        inside as f32 / l.points.len() as f32
    }
}

/// Cell side on coarse level `l` (of `width` x `height`): the level-0 cell halved per level, down
/// to 2, and large enough that the level has at most about `budget` cells.
fn coarse_cell(cell: u32, l: usize, (width, height): (usize, usize), budget: u32) -> usize {
    let halved = ((cell as usize) >> l).max(2);
    let area = (width * height) as f64;
    let for_budget = (area / budget.max(1) as f64).sqrt().ceil() as usize;
    halved.max(for_budget)
}

fn select_points<P: Plane>(
    level: &P,
    cell: usize,
    border: usize,
    min_g2: f32,
    scale: f64,
) -> KeyLevel {
    let (w, h) = (level.width(), level.height());
    let (cx, cy) = ((w as f32 - 1.0) / 2.0, (h as f32 - 1.0) / 2.0);
    let d = |i: usize| level.at(i);
    let mut points = Vec::new();
    let b = border.max(1);
    let mut y0 = b;
    while y0 + 1 < h.saturating_sub(b) {
        let y1 = (y0 + cell).min(h - b);
        let mut x0 = b;
        while x0 + 1 < w.saturating_sub(b) {
            let x1 = (x0 + cell).min(w - b);
            let mut best = (min_g2, usize::MAX, 0.0f32, 0.0f32);
            for y in y0..y1 {
                for x in x0..x1 {
                    let i = y * w + x;
                    let gx = 0.5 * (d(i + 1) - d(i - 1));
                    let gy = 0.5 * (d(i + w) - d(i - w));
                    let g2 = gx * gx + gy * gy;
                    if g2 > best.0 {
                        best = (g2, i, gx, gy);
                    }
                }
            }
            if best.1 != usize::MAX {
                let i = best.1;
                let (px, py) = ((i % w) as f32 - cx, (i / w) as f32 - cy);
                let (gx, gy) = (best.2, best.3);
                points.push(KeyPoint {
                    x: px,
                    y: py,
                    value: d(i),
                    jac: [gy * px - gx * py, gx, gy],
                });
            }
            x0 = x1;
        }
        y0 = y1;
    }
    KeyLevel {
        columns: PointColumns::new(&points),
        points,
        width: w,
        height: h,
        cx,
        cy,
        scale,
    }
}

/// Scratch of the solver, reused between calls.
#[derive(Debug, Clone, Default)]
pub struct Aligner {
    samples: Vec<(f32, u32)>,
    /// The vectorised solver's samples, one a column entry (NaN: outside).
    values: Vec<f32>,
}

impl Aligner {
    /// Registers `frame` (its pyramid) against `key`, starting from `initial` (keyframe points to
    /// frame points, level 0). `None` when too few points land inside the frame at some level.
    pub fn align(
        &mut self,
        key: &KeyTemplate,
        frame: &Pyramid,
        initial: Rigid2,
        config: &DirectConfig,
    ) -> Option<Alignment> {
        let nlev = key.levels.len().min(frame.len());
        if nlev == 0 {
            return None;
        }
        let mut m = initial;
        let mut total_iter = 0;
        let mut result = None;
        for l in (0..nlev).rev() {
            let kl = &key.levels[l];
            let (fw, fh) = match l {
                0 => (frame.base.width, frame.base.height),
                _ => (frame.coarse[l - 1].width, frame.coarse[l - 1].height),
            };
            if kl.points.len() < 8 || fw != kl.width || fh != kl.height {
                continue;
            }
            let s = kl.scale;
            // Work in this level's units: translation scales, rotation does not.
            let mut ml = Rigid2::new(m.theta, m.t.x * s, m.t.y * s);
            let eps = if l == 0 {
                config.epsilon
            } else {
                config.coarse_epsilon
            };
            let mut last = None;
            let mut converged = false;
            for _ in 0..config.iterations {
                total_iter += 1;
                let Some((delta, stats)) = self.step_at(kl, frame, l, &ml, config.huber) else {
                    break;
                };
                last = Some(stats);
                // Inverse compositional update: W(p) <- W(p) o W(dp)^-1.
                ml = ml.compose(&delta.inverse());
                let moved = delta.t.norm() + delta.theta.abs() * (kl.width as f64);
                if moved < eps {
                    converged = true;
                    break;
                }
            }
            m = Rigid2::new(ml.theta, ml.t.x / s, ml.t.y / s);
            if l == 0 {
                // After a converged step the residuals of its start point describe the result
                // (it moved less than `epsilon`); only an unconverged result is measured again.
                let stats = match (converged, last) {
                    (true, Some(st)) => st,
                    _ => self
                        .step_at(kl, frame, l, &ml, config.huber)
                        .map(|(_, st)| st)
                        .or(last)?,
                };
                result = Some(Alignment {
                    motion: m,
                    rms: stats.rms,
                    agreeing: stats.agreeing as f32 / stats.used.max(1) as f32,
                    agreeing_rms: stats.agreeing_rms,
                    inside: stats.used as f32 / kl.points.len().max(1) as f32,
                    points: stats.used,
                    iterations: total_iter,
                    gain: stats.gain,
                    offset: stats.offset,
                });
            }
        }
        result
    }

    /// [`Self::step`] on level `l` of `frame`.
    fn step_at(
        &mut self,
        kl: &KeyLevel,
        frame: &Pyramid,
        l: usize,
        m: &Rigid2,
        huber: f32,
    ) -> Option<(Rigid2, StepStats)> {
        match l {
            0 => self.step(kl, &frame.base, m, huber),
            _ => self.step(kl, &frame.coarse[l - 1], m, huber),
        }
    }

    /// One Gauss-Newton step at one level: the update `dp` and the residual statistics. In the
    /// AVX2 build where the CPU has it ([`super::direct_avx2`]), else [`Self::step_scalar`].
    fn step<P: Plane + Sampled>(
        &mut self,
        kl: &KeyLevel,
        fl: &P,
        m: &Rigid2,
        huber: f32,
    ) -> Option<(Rigid2, StepStats)> {
        #[cfg(target_arch = "x86_64")]
        if fl.vectorisable() && avx2::available() {
            return self.step_avx2(kl, fl, m, huber);
        }
        self.step_scalar(kl, fl, m, huber)
    }

    /// [`Self::step`] eight points at a time.
    #[cfg(target_arch = "x86_64")]
    fn step_avx2<P: Sampled>(
        &mut self,
        kl: &KeyLevel,
        fl: &P,
        m: &Rigid2,
        huber: f32,
    ) -> Option<(Rigid2, StepStats)> {
        let warp = avx2::Warp {
            c: m.theta.cos() as f32,
            s: m.theta.sin() as f32,
            tx: m.t.x as f32 + kl.cx,
            ty: m.t.y as f32 + kl.cy,
        };
        let cols = &kl.columns;
        self.values.resize(cols.x.len(), 0.0);
        // SAFETY: the CPU has AVX2 and FMA (checked by the caller), the level is vectorisable
        // (its size checked) and `values` is as long as the columns.
        let mo = unsafe { fl.sample_pass(cols, warp, &mut self.values) };
        let moments = Moments {
            n: mo.n,
            st: mo.st,
            si: mo.si,
            stt: mo.stt,
            sti: mo.sti,
        };
        let (gain, offset) = photometric(&moments)?;
        // SAFETY: as above.
        let s = unsafe { avx2::residual_pass(cols, &self.values, gain, offset, huber) };
        let mut h = Matrix3::<f64>::zeros();
        let mut b = Vector3::<f64>::zeros();
        h[(0, 0)] = s.h[0];
        h[(0, 1)] = s.h[1];
        h[(0, 2)] = s.h[2];
        h[(1, 1)] = s.h[3];
        h[(1, 2)] = s.h[4];
        h[(2, 2)] = s.h[5];
        h[(1, 0)] = s.h[1];
        h[(2, 0)] = s.h[2];
        h[(2, 1)] = s.h[4];
        b[0] = s.b[0];
        b[1] = s.b[1];
        b[2] = s.b[2];
        solve(
            h,
            b,
            Residuals {
                n: moments.n,
                sum_r2: s.sum_r2,
                agree_r2: s.agree_r2,
                agreeing: s.agreeing,
                gain,
                offset,
            },
        )
    }

    /// [`Self::step`] one point at a time: the reference of the vectorised build, and the
    /// fallback.
    fn step_scalar<P: Plane>(
        &mut self,
        kl: &KeyLevel,
        fl: &P,
        m: &Rigid2,
        huber: f32,
    ) -> Option<(Rigid2, StepStats)> {
        let (s, c) = (m.theta.sin() as f32, m.theta.cos() as f32);
        let (tx, ty) = (m.t.x as f32 + kl.cx, m.t.y as f32 + kl.cy);
        self.samples.clear();
        let (mut st, mut si, mut stt, mut sti) = (0f64, 0f64, 0f64, 0f64);
        for (k, p) in kl.points.iter().enumerate() {
            let x = c * p.x - s * p.y + tx;
            let y = s * p.x + c * p.y + ty;
            if !fl.contains(x, y) {
                continue;
            }
            let v = fl.sample(x, y);
            self.samples.push((v, k as u32));
            let t = p.value as f64;
            st += t;
            si += v as f64;
            stt += t * t;
            sti += t * v as f64;
        }
        let moments = Moments {
            n: self.samples.len(),
            st,
            si,
            stt,
            sti,
        };
        let (gain, offset) = photometric(&moments)?;
        let inv_gain = 1.0 / gain;
        let mut h = Matrix3::<f64>::zeros();
        let mut b = Vector3::<f64>::zeros();
        let mut sum_r2 = 0f64;
        let (mut agree_r2, mut agreeing) = (0f64, 0u32);
        let agree = 3.0 * huber;
        // Accumulate in f32 blocks for speed, flushed to f64 to keep precision.
        let mut hf = [0f32; 6];
        let mut bf = [0f32; 3];
        for (j, &(v, k)) in self.samples.iter().enumerate() {
            let p = &kl.points[k as usize];
            let r = (v - offset) * inv_gain - p.value;
            sum_r2 += (r * r) as f64;
            if r.abs() <= agree {
                agree_r2 += (r * r) as f64;
                agreeing += 1;
            }
            let w = if r.abs() <= huber {
                1.0
            } else {
                huber / r.abs()
            };
            let [j0, j1, j2] = p.jac;
            let (wj0, wj1, wj2) = (w * j0, w * j1, w * j2);
            hf[0] += wj0 * j0;
            hf[1] += wj0 * j1;
            hf[2] += wj0 * j2;
            hf[3] += wj1 * j1;
            hf[4] += wj1 * j2;
            hf[5] += wj2 * j2;
            bf[0] += wj0 * r;
            bf[1] += wj1 * r;
            bf[2] += wj2 * r;
            if j % 256 == 255 {
                flush(&mut h, &mut b, &mut hf, &mut bf);
            }
        }
        flush(&mut h, &mut b, &mut hf, &mut bf);
        solve(
            h,
            b,
            Residuals {
                n: moments.n,
                sum_r2,
                agree_r2,
                agreeing,
                gain,
                offset,
            },
        )
    }
}

/// A level the step samples: its vectorised sample pass where there is one.
pub(crate) trait Sampled: Plane {
    /// Whether the vectorised sample pass may read this level (32-bit indices, the sizes the
    /// gathers assume).
    fn vectorisable(&self) -> bool;
    /// See `direct_avx2::Gather::sample_pass`.
    ///
    /// # Safety
    /// As there.
    #[cfg(target_arch = "x86_64")]
    unsafe fn sample_pass(
        &self,
        cols: &PointColumns,
        warp: avx2::Warp,
        values: &mut [f32],
    ) -> avx2::Moments;
}

macro_rules! sampled {
    ($ty:ty) => {
        impl Sampled for Level<$ty> {
            fn vectorisable(&self) -> bool {
                self.width >= 2
                    && self.height >= 2
                    && self.data.len() >= self.width * self.height
                    && self.width * self.height < i32::MAX as usize
            }
            #[cfg(target_arch = "x86_64")]
            unsafe fn sample_pass(
                &self,
                cols: &PointColumns,
                warp: avx2::Warp,
                values: &mut [f32],
            ) -> avx2::Moments {
                avx2::Gather::sample_pass(self, cols, warp, values)
            }
        }
    };
}
sampled!(u8);
sampled!(f32);

/// The sample pass's sums: points inside and the moments of keyframe values `t` and samples.
#[derive(Debug, Clone, Copy)]
struct Moments {
    n: usize,
    st: f64,
    si: f64,
    stt: f64,
    sti: f64,
}

/// The photometric fit `frame ≈ gain * key + offset` by least squares (a flat template keeps
/// gain 1); `None` with fewer than 8 points inside.
fn photometric(m: &Moments) -> Option<(f32, f32)> {
    let n = m.n;
    if n < 8 {
        return None;
    }
    let nf = n as f64;
    let var_t = m.stt / nf - (m.st / nf).powi(2);
    let cov = m.sti / nf - (m.st / nf) * (m.si / nf);
    let gain = if var_t > 1e-6 {
        (cov / var_t).clamp(0.25, 4.0)
    } else {
        1.0
    };
    let offset = m.si / nf - gain * m.st / nf;
    Some((gain as f32, offset as f32))
}

/// The residual pass's sums besides the Hessian and gradient.
#[derive(Debug, Clone, Copy)]
struct Residuals {
    n: usize,
    sum_r2: f64,
    agree_r2: f64,
    agreeing: u32,
    gain: f32,
    offset: f32,
}

/// The Gauss-Newton update from the normal equations, with the step's statistics.
fn solve(h: Matrix3<f64>, b: Vector3<f64>, r: Residuals) -> Option<(Rigid2, StepStats)> {
    let dp = h.try_inverse()? * b;
    if !dp.iter().all(|v| v.is_finite()) {
        return None;
    }
    let nf = r.n as f64;
    Some((
        Rigid2::new(dp[0], dp[1], dp[2]),
        StepStats {
            rms: (r.sum_r2 / nf).sqrt() as f32,
            agreeing: r.agreeing,
            agreeing_rms: (r.agree_r2 / r.agreeing.max(1) as f64).sqrt() as f32,
            used: r.n as u32,
            gain: r.gain,
            offset: r.offset,
        },
    ))
}

fn flush(h: &mut Matrix3<f64>, b: &mut Vector3<f64>, hf: &mut [f32; 6], bf: &mut [f32; 3]) {
    h[(0, 0)] += hf[0] as f64;
    h[(0, 1)] += hf[1] as f64;
    h[(0, 2)] += hf[2] as f64;
    h[(1, 1)] += hf[3] as f64;
    h[(1, 2)] += hf[4] as f64;
    h[(2, 2)] += hf[5] as f64;
    h[(1, 0)] = h[(0, 1)];
    h[(2, 0)] = h[(0, 2)];
    h[(2, 1)] = h[(1, 2)];
    b[0] += bf[0] as f64;
    b[1] += bf[1] as f64;
    b[2] += bf[2] as f64;
    *hf = [0.0; 6];
    *bf = [0.0; 3];
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct StepStats {
    rms: f32,
    agreeing: u32,
    agreeing_rms: f32,
    used: u32,
    gain: f32,
    offset: f32,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A smooth random texture rendered at any rigid pose by sampling a continuous function.
    fn render(w: usize, h: usize, m: &Rigid2, brightness: f32) -> Vec<u8> {
        let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
        let inv = m.inverse();
        (0..w * h)
            .map(|i| {
                let p = nalgebra::Vector2::new((i % w) as f64 - cx, (i / w) as f64 - cy);
                let q = inv.apply(p);
                let (x, y) = (q.x, q.y);
                // Several octaves, as real surfaces have, so every pyramid level has texture.
                let v = 128.0
                    + 35.0 * (0.021 * x + 0.013 * y).sin()
                    + 30.0 * (0.047 * x - 0.039 * y).cos()
                    + 25.0 * (0.093 * x + 0.075 * y + 1.0).sin()
                    + 20.0 * (0.17 * x - 0.21 * y).cos() * (0.05 * y).cos()
                    + 15.0 * (0.41 * x + 0.33 * y).sin();
                (v as f32 * brightness).round().clamp(0.0, 255.0) as u8
            })
            .collect()
    }

    #[test]
    fn recovers_known_rigid_motion_to_hundredths() {
        let (w, h) = (256usize, 192usize);
        let config = DirectConfig::default();
        let key = render(w, h, &Rigid2::IDENTITY, 1.0);
        let mut kp = Pyramid::default();
        kp.build(&key, w, h, config.levels as usize);
        let template = KeyTemplate::build(&kp, &config);
        assert!(template.len() > 500, "{}", template.len());
        let mut aligner = Aligner::default();
        for truth in [
            Rigid2::new(0.0, 3.3, -1.7),
            Rigid2::new(0.02, -7.6, 4.2),
            Rigid2::new(-0.05, 12.25, 9.5),
        ] {
            let frame = render(w, h, &truth, 1.1);
            let mut fp = Pyramid::default();
            fp.build(&frame, w, h, config.levels as usize);
            let a = aligner
                .align(&template, &fp, Rigid2::IDENTITY, &config)
                .expect("converges");
            assert!((a.motion.t - truth.t).norm() < 0.03, "{truth:?} -> {a:?}");
            assert!(
                (a.motion.theta - truth.theta).abs() < 2e-4,
                "{truth:?} -> {a:?}"
            );
            assert!((a.gain - 1.1).abs() < 0.03, "{a:?}");
        }
    }

    /// The AVX2 step against the scalar one on one level: the same points inside, the same
    /// photometric fit and update up to the summation order's float noise. Returns the largest
    /// relative differences (gain and offset, update, RMS).
    #[cfg(target_arch = "x86_64")]
    fn compare_steps<P: Sampled>(kl: &KeyLevel, fl: &P, m: &Rigid2) -> [f64; 3] {
        let mut a = Aligner::default();
        let scalar = a.step_scalar(kl, fl, m, 8.0);
        let vector = a.step_avx2(kl, fl, m, 8.0);
        let (Some((ds, ss)), Some((dv, sv))) = (scalar, vector) else {
            assert_eq!(scalar.is_none(), vector.is_none(), "{m:?}");
            return [0.0; 3];
        };
        // The samples and the inside test are the scalar ones bit for bit: the same counts.
        assert_eq!((ss.used, ss.agreeing), (sv.used, sv.agreeing), "{m:?}");
        let rel = |a: f64, b: f64| (a - b).abs() / a.abs().max(b.abs()).max(1e-3);
        let fit = rel(ss.gain as f64, sv.gain as f64).max(rel(ss.offset as f64, sv.offset as f64));
        // The update relative to its own size (theta scaled to pixels at the level's width).
        let size = ds.t.norm() + ds.theta.abs() * kl.width as f64;
        let update =
            ((ds.t - dv.t).norm() + (ds.theta - dv.theta).abs() * kl.width as f64) / size.max(1e-3);
        let rms = rel(ss.rms as f64, sv.rms as f64)
            .max(rel(ss.agreeing_rms as f64, sv.agreeing_rms as f64));
        [fit, update, rms]
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_avx2_step_matches_the_scalar_step() {
        if !avx2::available() {
            eprintln!("no AVX2 and FMA on this CPU: the scalar step is the only one");
            return;
        }
        // 320x240: four levels, over a thousand points at level 0 (several flushes of the sums).
        let (w, h) = (320usize, 240usize);
        let config = DirectConfig::default();
        let key = render(w, h, &Rigid2::IDENTITY, 1.0);
        let mut kp = Pyramid::default();
        kp.build(&key, w, h, config.levels as usize);
        let template = KeyTemplate::build(&kp, &config);
        let truth = Rigid2::new(0.03, -9.6, 5.2);
        let frame = render(w, h, &truth, 1.1);
        let mut fp = Pyramid::default();
        fp.build(&frame, w, h, config.levels as usize);
        let mut worst = [0f64; 3];
        let mut levels = 0;
        // From the start, near the solution, and far enough that a third of the points leave.
        for m in [
            Rigid2::IDENTITY,
            Rigid2::new(0.029, -9.5, 5.1),
            Rigid2::new(-0.1, 110.0, -40.0),
        ] {
            for (l, kl) in template.levels.iter().enumerate() {
                let s = kl.scale;
                let ml = Rigid2::new(m.theta, m.t.x * s, m.t.y * s);
                let d = match l {
                    0 => compare_steps(kl, &fp.base, &ml),
                    _ => compare_steps(kl, &fp.coarse[l - 1], &ml),
                };
                for (w, d) in worst.iter_mut().zip(d) {
                    *w = w.max(d);
                }
                levels += 1;
            }
        }
        assert_eq!(levels, 12);
        eprintln!(
            "largest relative differences: fit {:.2e}, update {:.2e}, rms {:.2e}",
            worst[0], worst[1], worst[2]
        );
        // Measured: fit 0 (the moments are exact products summed in f64), update 1.06e-6,
        // rms 7.3e-8.
        assert!(worst[0] < 1e-9, "{worst:?}");
        assert!(worst[1] < 1e-5, "{worst:?}");
        assert!(worst[2] < 1e-6, "{worst:?}");
    }

    /// The template of a rendered 128x96 keyframe over `levels` coarse levels.
    fn template_128x96(levels: usize) -> KeyTemplate {
        let (w, h) = (128usize, 96usize);
        let key = render(w, h, &Rigid2::IDENTITY, 1.0);
        let mut kp = Pyramid::default();
        kp.build(&key, w, h, levels);
        KeyTemplate::build(&kp, &DirectConfig::default())
    }

    #[test]
    fn columns_hold_the_points_padded_with_points_that_land_nowhere() {
        let t = template_128x96(2);
        for l in &t.levels {
            let c = &l.columns;
            assert_eq!(c.x.len() % COLUMN_LANES, 0);
            assert!(c.x.len() >= l.points.len() && c.x.len() < l.points.len() + COLUMN_LANES);
            for (k, p) in l.points.iter().enumerate() {
                assert_eq!((c.x[k], c.y[k], c.value[k]), (p.x, p.y, p.value));
                assert_eq!([c.j0[k], c.j1[k], c.j2[k]], p.jac);
            }
            assert!(c.x[l.points.len()..].iter().all(|x| x.is_nan()));
        }
    }

    #[test]
    fn coarse_cells_follow_the_point_budget() {
        // 1024x768: level 1 (512x384) needs 4 px cells for 16 000 points; levels 2 and 3 are small
        // enough for the halved cell.
        assert_eq!(coarse_cell(6, 1, (512, 384), 16_000), 4);
        assert_eq!(coarse_cell(6, 2, (256, 192), 16_000), 2);
        assert_eq!(coarse_cell(6, 3, (128, 96), 16_000), 2);
        // The webcam's 320x240 keeps the halving everywhere.
        assert_eq!(coarse_cell(6, 1, (160, 120), 16_000), 3);
        assert_eq!(coarse_cell(6, 2, (80, 60), 16_000), 2);
    }

    #[test]
    fn overlap_counts_points_inside() {
        let t = template_128x96(1);
        assert!((t.overlap(&Rigid2::IDENTITY) - 1.0).abs() < 1e-6);
        let half = t.overlap(&Rigid2::new(0.0, 64.0, 0.0));
        assert!((0.35..0.65).contains(&half), "{half}");
        assert_eq!(t.overlap(&Rigid2::new(0.0, 500.0, 0.0)), 0.0);
    }
}
