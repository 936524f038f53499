//! The lens fit: Levenberg-Marquardt over OpenCV's `k1, k2, p1, p2, k3`, the surface scale
//! (px/mm, shared by the views) and each view's in-plane pose, with the focal length and
//! principal point held (see the parent module for why that is what these views determine).
//!
//! The model of a board corner `X` (mm) in view `v`: its ideal pixel is
//! `u = c + s R(theta_v) X + t_v`, recorded at `distort(u)`; the residual is the distance to the
//! detected corner. Poses start from a closed-form similarity fit per view (Umeyama), the lens
//! from no distortion. The Jacobian is numeric (central differences), block-sparse by view.

use nalgebra::{DMatrix, DVector};

use super::{Checkerboard, LensFitError};
use crate::imaging::LensModel;

/// What the fit holds and how much it needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitOptions {
    /// Focal length the coefficients are expressed against, pixels (fx = fy). Default: the
    /// frame's width, a nominal lens; it changes the coefficients' scale, not the correction.
    pub focal_px: Option<f64>,
    /// Principal point, pixels. Default: the frame's centre `((w-1)/2, (h-1)/2)`.
    pub principal: Option<(f64, f64)>,
    /// Fit the third radial term (else it is held at 0).
    pub fit_k3: bool,
    /// Hold k3 at 0 after all when the fit does not determine it (|k3| under twice its
    /// standard error): with small squares or few views at the frame's corners a free k3 trades
    /// off against k2 and bends the correction where no corner was seen.
    pub k3_only_if_significant: bool,
    /// Fewest usable views.
    pub min_views: usize,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            focal_px: None,
            principal: None,
            fit_k3: true,
            k3_only_if_significant: true,
            min_views: 4,
        }
    }
}

/// One view's fitted pose and residual.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ViewFit {
    /// Index of the view among those handed in.
    pub view: usize,
    /// Rotation of the board in the image, radians.
    pub theta: f64,
    /// Ideal pixel of the board's first inner corner, minus the principal point.
    pub tx: f64,
    pub ty: f64,
    /// Reprojection RMS of this view's corners, pixels.
    pub rms_px: f64,
}

/// The calibration: the lens (with the held focal length and principal point), the scale and
/// the fit's figures.
#[derive(Debug, Clone, PartialEq)]
pub struct LensCalibration {
    pub lens: LensModel,
    /// Ideal (corrected) camera pixels per millimetre on the surface.
    pub px_per_mm: f64,
    /// Reprojection RMS over every corner of every used view, pixels.
    pub rms_px: f64,
    /// Largest corner residual, pixels.
    pub max_px: f64,
    /// Reprojection RMS of the same corners with no lens correction (the scale and poses
    /// refitted without it): what the correction gained.
    pub rms_uncorrected_px: f64,
    /// Standard errors of k1, k2, p1, p2, k3 (from the fit's covariance).
    pub std_err: [f64; 5],
    /// The views used, with their poses.
    pub views: Vec<ViewFit>,
    /// Views that were handed in but not used, with why.
    pub rejected: Vec<String>,
    pub board: Checkerboard,
    pub width: u32,
    pub height: u32,
    pub iterations: usize,
}

impl LensCalibration {
    /// The same correction expressed against another focal length `f` (fx = fy = f): radial
    /// terms scale by `(f / f0)^(2n)`, tangential ones by `f / f0`.
    pub fn rescaled(&self, f: f64) -> LensModel {
        rescale(&self.lens, f)
    }

    /// Largest distance between the pixels this lens and `other` record one ideal pixel at,
    /// over a grid of the frame (every 8th pixel and the borders): how far apart two
    /// corrections are, whatever focal length each is expressed against.
    pub fn max_difference(&self, other: &LensModel) -> f64 {
        max_field_difference(&self.lens, other, self.width, self.height)
    }
}

/// `lens` expressed against focal length `f` (see [`LensCalibration::rescaled`]).
pub fn rescale(lens: &LensModel, f: f64) -> LensModel {
    let a = f / lens.fx;
    LensModel {
        fx: f,
        fy: f * lens.fy / lens.fx,
        k1: lens.k1 * a.powi(2),
        k2: lens.k2 * a.powi(4),
        k3: lens.k3 * a.powi(6),
        p1: lens.p1 * a,
        p2: lens.p2 * a,
        ..*lens
    }
}

/// Largest distance between where two lenses record the same ideal pixel, over the frame.
pub fn max_field_difference(a: &LensModel, b: &LensModel, width: u32, height: u32) -> f64 {
    let xs: Vec<u32> = (0..width).step_by(8).chain([width - 1]).collect();
    let ys: Vec<u32> = (0..height).step_by(8).chain([height - 1]).collect();
    let mut worst = 0f64;
    for &y in &ys {
        for &x in &xs {
            let (pa, pb) = (
                a.distort_pixel(x as f64, y as f64),
                b.distort_pixel(x as f64, y as f64),
            );
            worst = worst.max((pa.0 - pb.0).hypot(pa.1 - pb.1));
        }
    }
    worst
}

/// Number of global parameters: k1, k2, p1, p2, k3, scale.
const GLOBAL: usize = 6;

struct Problem<'a> {
    object: Vec<(f64, f64)>,
    views: &'a [Vec<(f64, f64)>],
    f: f64,
    c: (f64, f64),
    fit_k3: bool,
    fit_lens: bool,
}

impl Problem<'_> {
    fn lens(&self, p: &[f64]) -> LensModel {
        LensModel {
            fx: self.f,
            fy: self.f,
            cx: self.c.0,
            cy: self.c.1,
            k1: p[0],
            k2: p[1],
            p1: p[2],
            p2: p[3],
            k3: p[4],
        }
    }

    /// Residuals of view `v` (x, y per corner) into `out`.
    fn view_residuals(&self, lens: &LensModel, s: f64, pose: &[f64], v: usize, out: &mut [f64]) {
        let (sn, cs) = pose[0].sin_cos();
        for (k, (&(x, y), &(ox, oy))) in self.object.iter().zip(&self.views[v]).enumerate() {
            let u = self.c.0 + s * (cs * x - sn * y) + pose[1];
            let w = self.c.1 + s * (sn * x + cs * y) + pose[2];
            let (du, dv) = lens.distort_pixel(u, w);
            out[2 * k] = du - ox;
            out[2 * k + 1] = dv - oy;
        }
    }

    fn residuals(&self, p: &[f64]) -> Vec<f64> {
        let lens = self.lens(p);
        let m = 2 * self.object.len();
        let mut r = vec![0.0; m * self.views.len()];
        for v in 0..self.views.len() {
            let pose = &p[GLOBAL + 3 * v..GLOBAL + 3 * v + 3];
            self.view_residuals(&lens, p[5], pose, v, &mut r[v * m..(v + 1) * m]);
        }
        r
    }

    fn free(&self, i: usize) -> bool {
        match i {
            0..=3 => self.fit_lens,
            4 => self.fit_lens && self.fit_k3,
            _ => true,
        }
    }

    /// The numeric Jacobian (rows: residuals, columns: parameters); held parameters get a zero
    /// column.
    fn jacobian(&self, p: &[f64]) -> DMatrix<f64> {
        let m = 2 * self.object.len();
        let nv = self.views.len();
        let mut j = DMatrix::zeros(m * nv, p.len());
        let (mut plus, mut minus) = (vec![0.0; m], vec![0.0; m]);
        let mut q = p.to_vec();
        for i in 0..p.len() {
            if !self.free(i) {
                continue;
            }
            let h = 1e-6 * (1.0 + p[i].abs());
            let views: Vec<usize> = if i < GLOBAL {
                (0..nv).collect()
            } else {
                vec![(i - GLOBAL) / 3]
            };
            for v in views {
                q[i] = p[i] + h;
                let pose = |q: &[f64]| -> [f64; 3] {
                    [
                        q[GLOBAL + 3 * v],
                        q[GLOBAL + 3 * v + 1],
                        q[GLOBAL + 3 * v + 2],
                    ]
                };
                self.view_residuals(&self.lens(&q), q[5], &pose(&q), v, &mut plus);
                q[i] = p[i] - h;
                self.view_residuals(&self.lens(&q), q[5], &pose(&q), v, &mut minus);
                q[i] = p[i];
                for r in 0..m {
                    j[(v * m + r, i)] = (plus[r] - minus[r]) / (2.0 * h);
                }
            }
        }
        j
    }
}

/// Closed-form similarity (Umeyama, 2-D) from board points to image points: (theta, scale,
/// tx, ty) with `img = s R X + t`.
fn similarity(object: &[(f64, f64)], image: &[(f64, f64)]) -> (f64, f64, f64, f64) {
    let n = object.len() as f64;
    let mean = |p: &[(f64, f64)]| {
        p.iter()
            .fold((0.0, 0.0), |a, q| (a.0 + q.0 / n, a.1 + q.1 / n))
    };
    let (mo, mi) = (mean(object), mean(image));
    let (mut sxx, mut sxy, mut var) = (0.0, 0.0, 0.0);
    for (o, i) in object.iter().zip(image) {
        let (ox, oy) = (o.0 - mo.0, o.1 - mo.1);
        let (ix, iy) = (i.0 - mi.0, i.1 - mi.1);
        sxx += ox * ix + oy * iy;
        sxy += ox * iy - oy * ix;
        var += ox * ox + oy * oy;
    }
    let theta = sxy.atan2(sxx);
    let s = sxx.hypot(sxy) / var;
    let (sn, cs) = theta.sin_cos();
    let tx = mi.0 - s * (cs * mo.0 - sn * mo.1);
    let ty = mi.1 - s * (sn * mo.0 + cs * mo.1);
    (theta, s, tx, ty)
}

/// Levenberg-Marquardt on `problem` from `p`; returns the parameters, the final normal matrix
/// and the iterations taken.
fn solve(problem: &Problem<'_>, mut p: Vec<f64>) -> (Vec<f64>, DMatrix<f64>, usize) {
    let cost = |r: &[f64]| r.iter().map(|v| v * v).sum::<f64>();
    let mut r = problem.residuals(&p);
    let mut c = cost(&r);
    let mut lambda = 1e-3;
    let mut iterations = 0;
    let mut jtj = DMatrix::zeros(p.len(), p.len());
    for it in 0..200 {
        iterations = it + 1;
        let j = problem.jacobian(&p);
        jtj = j.transpose() * &j;
        let g = j.transpose() * DVector::from_column_slice(&r);
        let mut improved = false;
        for _ in 0..12 {
            let mut a = jtj.clone();
            for i in 0..p.len() {
                // Marquardt's scaling; a held parameter gets a unit diagonal and a zero step.
                let d = jtj[(i, i)];
                a[(i, i)] = if d > 0.0 { d * (1.0 + lambda) } else { 1.0 };
            }
            let Some(step) = a.cholesky().map(|ch| ch.solve(&(-&g))) else {
                lambda *= 10.0;
                continue;
            };
            let q: Vec<f64> = p.iter().zip(step.iter()).map(|(a, b)| a + b).collect();
            let rq = problem.residuals(&q);
            let cq = cost(&rq);
            if cq.is_finite() && cq < c {
                let gain = (c - cq) / c.max(1e-300);
                (p, r, c) = (q, rq, cq);
                lambda = (lambda / 10.0).max(1e-12);
                improved = true;
                if gain < 1e-12 {
                    return (p, jtj, iterations);
                }
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    (p, jtj, iterations)
}

/// Fits the lens and scale to detected corners: `views[v]` holds the inner corners of one view
/// in board order (as [`super::detect_board`] returns them). Every view must have all of them.
pub fn calibrate_views(
    views: &[Vec<(f64, f64)>],
    width: u32,
    height: u32,
    board: &Checkerboard,
    options: &FitOptions,
) -> Result<LensCalibration, LensFitError> {
    let cal = fit_views(views, width, height, board, options)?;
    if options.fit_k3
        && options.k3_only_if_significant
        // A NaN standard error (a singular fit) counts as not determined.
        && (cal.lens.k3.abs() <= 2.0 * cal.std_err[4] || cal.std_err[4].is_nan())
    {
        tracing::info!(
            k3 = cal.lens.k3,
            std_err = cal.std_err[4],
            "k3 not determined by these views: held at 0"
        );
        let held = FitOptions {
            fit_k3: false,
            ..*options
        };
        return fit_views(views, width, height, board, &held);
    }
    Ok(cal)
}

fn fit_views(
    views: &[Vec<(f64, f64)>],
    width: u32,
    height: u32,
    board: &Checkerboard,
    options: &FitOptions,
) -> Result<LensCalibration, LensFitError> {
    board.validate()?;
    let needed = options.min_views.max(2);
    if views.len() < needed {
        return Err(LensFitError::TooFewViews {
            usable: views.len(),
            needed,
            rejected: Vec::new(),
        });
    }
    let object = board.object_points();
    if let Some(v) = views.iter().position(|v| v.len() != object.len()) {
        return Err(LensFitError::BadFrame {
            view: v,
            reason: format!("{} corners, the board has {}", views[v].len(), object.len()),
        });
    }
    let f = options.focal_px.unwrap_or(width as f64);
    let c = options
        .principal
        .unwrap_or(((width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0));
    if !(f.is_finite() && f > 0.0 && c.0.is_finite() && c.1.is_finite()) {
        return Err(LensFitError::BadOptions(format!(
            "focal length {f} px and principal point ({}, {}) must be finite, the focal length positive",
            c.0, c.1
        )));
    }
    // Start: no distortion, each view's similarity, the views' mean scale.
    let mut p = vec![0.0; GLOBAL + 3 * views.len()];
    let mut scale = 0.0;
    for (v, img) in views.iter().enumerate() {
        let (theta, s, tx, ty) = similarity(&object, img);
        scale += s / views.len() as f64;
        p[GLOBAL + 3 * v..GLOBAL + 3 * v + 3].copy_from_slice(&[theta, tx - c.0, ty - c.1]);
    }
    p[5] = scale;
    let mut problem = Problem {
        object,
        views,
        f,
        c,
        fit_k3: options.fit_k3,
        fit_lens: false,
    };
    // Poses and scale without a lens first: the reference figure, and a start near the answer.
    let (p0, _, _) = solve(&problem, p);
    let rms = |p: &[f64]| {
        let r = problem.residuals(p);
        ((r.iter().map(|v| v * v).sum::<f64>()) / (r.len() / 2) as f64).sqrt()
    };
    let rms_uncorrected_px = rms(&p0);
    problem.fit_lens = true;
    let (p, jtj, iterations) = solve(&problem, p0);
    let lens = problem.lens(&p);
    if !p.iter().all(|v| v.is_finite()) || lens.validate("lens fit").is_err() {
        return Err(LensFitError::NotConverged(format!("parameters {p:?}")));
    }
    // A lens that folds over inside the frame would correct nothing sensibly.
    for (x, y) in [
        (0.0, 0.0),
        (width as f64 - 1.0, 0.0),
        (0.0, height as f64 - 1.0),
        (width as f64 - 1.0, height as f64 - 1.0),
    ] {
        if lens.undistort_pixel(x, y).is_none() {
            return Err(LensFitError::NotConverged(format!(
                "the fitted lens folds over at the frame's corner ({x}, {y}): k1 {} k2 {} k3 {}",
                lens.k1, lens.k2, lens.k3
            )));
        }
    }
    let r = problem.residuals(&p);
    let corners = r.len() / 2;
    let m = 2 * problem.object.len();
    let sq: Vec<f64> = r
        .chunks_exact(2)
        .map(|e| e[0] * e[0] + e[1] * e[1])
        .collect();
    let rms_px = (sq.iter().sum::<f64>() / corners as f64).sqrt();
    let max_px = sq.iter().copied().fold(0.0, f64::max).sqrt();
    // Covariance of the free parameters: (J^T J)^-1 times the residual variance.
    let free: Vec<usize> = (0..p.len()).filter(|&i| problem.free(i)).collect();
    let dof = (r.len() as f64 - free.len() as f64).max(1.0);
    let sigma2 = r.iter().map(|v| v * v).sum::<f64>() / dof;
    let sub = DMatrix::from_fn(free.len(), free.len(), |a, b| jtj[(free[a], free[b])]);
    let mut std_err = [f64::NAN; 5];
    if let Some(inv) = sub.try_inverse() {
        for (a, &i) in free.iter().enumerate() {
            if i < 5 {
                std_err[i] = (inv[(a, a)] * sigma2).max(0.0).sqrt();
            }
        }
    }
    if !options.fit_k3 {
        std_err[4] = 0.0;
    }
    let views_fit = (0..views.len())
        .map(|v| {
            let e = &r[v * m..(v + 1) * m];
            ViewFit {
                view: v,
                theta: p[GLOBAL + 3 * v],
                tx: p[GLOBAL + 3 * v + 1],
                ty: p[GLOBAL + 3 * v + 2],
                rms_px: (e.iter().map(|x| x * x).sum::<f64>() / (m / 2) as f64).sqrt(),
            }
        })
        .collect();
    tracing::info!(rms_px, rms_uncorrected_px, iterations, "lens fit");
    Ok(LensCalibration {
        lens,
        px_per_mm: p[5],
        rms_px,
        max_px,
        rms_uncorrected_px,
        std_err,
        views: views_fit,
        rejected: Vec::new(),
        board: *board,
        width,
        height,
        iterations,
    })
}

/// Detects the board in every gray frame (`width` x `height`, 8-bit) and fits: views where the
/// board is not found are skipped and named in [`LensCalibration::rejected`]; fewer than
/// `options.min_views` usable views is [`LensFitError::TooFewViews`], naming why each failed.
pub fn calibrate(
    frames: &[&[u8]],
    width: u32,
    height: u32,
    board: &Checkerboard,
    detect: &super::DetectOptions,
    options: &FitOptions,
) -> Result<LensCalibration, LensFitError> {
    board.validate()?;
    let mut views = Vec::new();
    let mut used = Vec::new();
    let mut rejected = Vec::new();
    for (v, gray) in frames.iter().enumerate() {
        match super::detect_board(gray, width, height, board, detect, v) {
            Ok(corners) => {
                views.push(corners);
                used.push(v);
            }
            Err(e @ LensFitError::BoardNotFound { .. }) => {
                tracing::warn!("{e}");
                rejected.push(e.to_string());
            }
            Err(e) => return Err(e),
        }
    }
    let needed = options.min_views.max(2);
    if views.len() < needed {
        return Err(LensFitError::TooFewViews {
            usable: views.len(),
            needed,
            rejected,
        });
    }
    let mut cal = calibrate_views(&views, width, height, board, options)?;
    for (fit, &v) in cal.views.iter_mut().zip(&used) {
        fit.view = v;
    }
    cal.rejected = rejected;
    Ok(cal)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth() -> LensModel {
        LensModel {
            fx: 320.0,
            fy: 320.0,
            cx: 159.5,
            cy: 119.5,
            k1: -0.08,
            k2: 0.02,
            p1: 0.001,
            p2: -0.0015,
            k3: 0.0,
        }
    }

    /// Corners of the default board through `lens` at scale 5.6 px/mm and a few poses.
    fn synthetic_views(lens: &LensModel) -> Vec<Vec<(f64, f64)>> {
        let board = Checkerboard::DEFAULT;
        let obj = board.object_points();
        let mut out = Vec::new();
        for (k, (dx, dy)) in [
            (-50.0, -35.0),
            (50.0, -35.0),
            (-50.0, 35.0),
            (50.0, 35.0),
            (0.0, 0.0),
        ]
        .into_iter()
        .enumerate()
        {
            let th = 0.05 * (k as f64 - 2.0);
            let (s, c) = th.sin_cos();
            let (ox, oy) = (159.5 - 5.6 * 14.0 + dx, 119.5 - 5.6 * 10.0 + dy);
            out.push(
                obj.iter()
                    .map(|&(x, y)| {
                        let u = ox + 5.6 * (c * x - s * y);
                        let v = oy + 5.6 * (s * x + c * y);
                        lens.distort_pixel(u, v)
                    })
                    .collect(),
            );
        }
        out
    }

    #[test]
    fn recovers_an_exact_lens_from_exact_corners() {
        let lens = truth();
        let views = synthetic_views(&lens);
        let opts = FitOptions {
            focal_px: Some(320.0),
            principal: Some((159.5, 119.5)),
            ..FitOptions::default()
        };
        let cal = calibrate_views(&views, 320, 240, &Checkerboard::DEFAULT, &opts).unwrap();
        // Exact corners: the fit reaches the solver's tolerance.
        assert!(cal.rms_px < 1e-6, "rms {}", cal.rms_px);
        assert!((cal.px_per_mm - 5.6).abs() < 1e-6, "{}", cal.px_per_mm);
        assert!(
            cal.max_difference(&lens) < 1e-4,
            "{}",
            cal.max_difference(&lens)
        );
        // Measured 0.403 px: poses and scale absorb most of a lens this mild.
        assert!(cal.rms_uncorrected_px > 0.3, "{}", cal.rms_uncorrected_px);
    }

    #[test]
    fn too_few_views_is_refused() {
        let views = synthetic_views(&truth());
        let err = calibrate_views(
            &views[..1],
            320,
            240,
            &Checkerboard::DEFAULT,
            &FitOptions::default(),
        )
        .unwrap_err();
        assert!(
            matches!(
                err,
                LensFitError::TooFewViews {
                    usable: 1,
                    needed: 4,
                    ..
                }
            ),
            "{err}"
        );
    }

    #[test]
    fn rescaling_keeps_the_correction() {
        let lens = truth();
        let other = rescale(&lens, 500.0);
        assert!(max_field_difference(&lens, &other, 320, 240) < 1e-9);
        assert!((other.k1 / lens.k1 - (500.0f64 / 320.0).powi(2)).abs() < 1e-12);
    }
}
