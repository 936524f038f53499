//! Offline global refinement of a finished run (`brushcam mosaic --refine`): keyframes from the
//! run, direct registration of every overlapping keyframe pair, a pose graph over (x, y, theta)
//! solved by Levenberg-Marquardt with the first keyframe of each connected part held fixed, and
//! the refined poses carried over to every frame through its keyframe.
//!
//! The graph is solved densely with nalgebra's Cholesky: a scan has tens to a few hundred
//! keyframes (3 unknowns each), where a dense 1200 x 1200 factorisation takes well under a second
//! and a sparse solver would add a dependency for nothing. Written by hand because no crate in
//! the tree does SE(2) pose graphs; the residual and its Jacobians are a few lines.

use std::collections::HashMap;

use nalgebra::{DMatrix, DVector, Matrix2, Matrix3, Vector2, Vector3};

use super::direct::{Aligner, DirectConfig, KeyTemplate};
use super::pyramid::Pyramid;
use crate::geometry::{wrap_angle, Pose, Rigid2};

/// Errors of the refinement.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RefineError {
    /// An edge names a node the graph does not have.
    #[error("pose graph edge {edge} joins nodes {from} and {to}, but the graph has {nodes} nodes")]
    BadEdge {
        edge: usize,
        from: usize,
        to: usize,
        nodes: usize,
    },
    /// An edge's information matrix is not symmetric positive semi-definite or not finite.
    #[error("pose graph edge {edge} ({from} -> {to}) has an invalid information matrix")]
    BadInformation { edge: usize, from: usize, to: usize },
    /// The normal equations could not be factorised even with damping.
    #[error("the pose graph's normal equations ({unknowns} unknowns) are singular")]
    Singular { unknowns: usize },
    /// A frame buffer does not match the refiner's frame size.
    #[error("frame {frame}: gray buffer of {got} bytes, expected {expected} for {width}x{height}")]
    FrameSize {
        frame: usize,
        got: usize,
        expected: usize,
        width: u32,
        height: u32,
    },
}

/// A measured relative pose: `relative` is node `to`'s pose in node `from`'s frame
/// (`P_from^-1 o P_to`), with its information matrix in residual order (x, y, theta).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Edge {
    pub from: usize,
    pub to: usize,
    pub relative: Rigid2,
    pub information: Matrix3<f64>,
}

/// Nodes (poses) and edges (relative measurements).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PoseGraph {
    pub nodes: Vec<Pose>,
    pub edges: Vec<Edge>,
}

/// Stopping rules of the solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveOptions {
    pub max_iterations: u32,
    /// Stop when an accepted step lowers the cost by less than this fraction.
    pub relative_decrease: f64,
    /// Stop when the largest update is below this (pixels or radians).
    pub min_step: f64,
}

impl Default for SolveOptions {
    fn default() -> Self {
        SolveOptions {
            max_iterations: 100,
            relative_decrease: 1e-12,
            min_step: 1e-11,
        }
    }
}

/// What the solver did.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SolveReport {
    pub iterations: u32,
    /// Sum of squared whitened residuals before and after.
    pub initial_cost: f64,
    pub final_cost: f64,
    /// Connected parts of the graph; the lowest-numbered node of each is held fixed.
    pub fixed: Vec<usize>,
}

impl PoseGraph {
    /// Residual of one edge: `t2v(Z^-1 o P_from^-1 o P_to)`, zero when the poses agree with the
    /// measurement.
    pub fn residual(&self, e: &Edge) -> Vector3<f64> {
        residual(&self.nodes[e.from], &self.nodes[e.to], &e.relative)
    }

    /// Sum over edges of `r^T Omega r`.
    pub fn cost(&self) -> f64 {
        self.edges
            .iter()
            .map(|e| {
                let r = self.residual(e);
                (r.transpose() * e.information * r)[0]
            })
            .sum()
    }

    fn validate(&self) -> Result<(), RefineError> {
        let n = self.nodes.len();
        for (k, e) in self.edges.iter().enumerate() {
            if e.from >= n || e.to >= n || e.from == e.to {
                return Err(RefineError::BadEdge {
                    edge: k,
                    from: e.from,
                    to: e.to,
                    nodes: n,
                });
            }
            let m = &e.information;
            let symmetric = (m - m.transpose()).abs().max() <= 1e-9 * m.abs().max().max(1.0);
            if !m.iter().all(|v| v.is_finite()) || !symmetric || (0..3).any(|i| m[(i, i)] < 0.0) {
                return Err(RefineError::BadInformation {
                    edge: k,
                    from: e.from,
                    to: e.to,
                });
            }
        }
        Ok(())
    }

    /// The lowest-numbered node of each connected part (these are held fixed: the gauge).
    pub fn anchors(&self) -> Vec<usize> {
        let n = self.nodes.len();
        let mut parent: Vec<usize> = (0..n).collect();
        fn find(p: &mut [usize], mut i: usize) -> usize {
            while p[i] != i {
                p[i] = p[p[i]];
                i = p[i];
            }
            i
        }
        for e in &self.edges {
            if e.from < n && e.to < n {
                let (a, b) = (find(&mut parent, e.from), find(&mut parent, e.to));
                // The smaller index becomes the root, so roots are each part's first node.
                let (lo, hi) = (a.min(b), a.max(b));
                parent[hi] = lo;
            }
        }
        (0..n).filter(|&i| find(&mut parent, i) == i).collect()
    }

    /// Levenberg-Marquardt over all poses, the first node of each connected part fixed.
    pub fn solve(&mut self, options: &SolveOptions) -> Result<SolveReport, RefineError> {
        self.validate()?;
        let n = self.nodes.len();
        let fixed = self.anchors();
        let mut is_fixed = vec![false; n];
        for &f in &fixed {
            is_fixed[f] = true;
        }
        let mut cost = self.cost();
        let mut report = SolveReport {
            iterations: 0,
            initial_cost: cost,
            final_cost: cost,
            fixed,
        };
        if self.edges.is_empty() || n < 2 {
            return Ok(report);
        }
        let dim = 3 * n;
        let mut h = DMatrix::<f64>::zeros(dim, dim);
        let mut b = DVector::<f64>::zeros(dim);
        let mut lambda = 1e-8;
        for _ in 0..options.max_iterations {
            report.iterations += 1;
            h.fill(0.0);
            b.fill(0.0);
            for e in &self.edges {
                let (pi, pj) = (self.nodes[e.from], self.nodes[e.to]);
                let r = residual(&pi, &pj, &e.relative);
                let (ja, jb) = jacobians(&pi, &pj, &e.relative);
                let o = &e.information;
                let (a, c) = (3 * e.from, 3 * e.to);
                let jto = ja.transpose() * o;
                let jbo = jb.transpose() * o;
                add_block(&mut h, a, a, &(jto * ja));
                add_block(&mut h, a, c, &(jto * jb));
                add_block(&mut h, c, a, &(jbo * ja));
                add_block(&mut h, c, c, &(jbo * jb));
                let (ga, gb) = (jto * r, jbo * r);
                for k in 0..3 {
                    b[a + k] -= ga[k];
                    b[c + k] -= gb[k];
                }
            }
            // Fixed nodes: identity rows, zero right-hand side.
            for (i, &f) in is_fixed.iter().enumerate() {
                if f {
                    for k in 0..3 {
                        let row = 3 * i + k;
                        h.row_mut(row).fill(0.0);
                        h.column_mut(row).fill(0.0);
                        h[(row, row)] = 1.0;
                        b[row] = 0.0;
                    }
                }
            }
            // Try steps with growing damping until one lowers the cost.
            let mut accepted = None;
            let mut factorised = false;
            for _ in 0..12 {
                let mut damped = h.clone();
                for d in 0..dim {
                    damped[(d, d)] += lambda * h[(d, d)].max(1e-12);
                }
                let Some(chol) = damped.cholesky() else {
                    lambda *= 10.0;
                    continue;
                };
                factorised = true;
                let dx = chol.solve(&b);
                let saved = self.nodes.clone();
                for (i, p) in self.nodes.iter_mut().enumerate() {
                    p.x += dx[3 * i];
                    p.y += dx[3 * i + 1];
                    p.theta = wrap_angle(p.theta + dx[3 * i + 2]);
                }
                let new_cost = self.cost();
                if new_cost <= cost {
                    accepted = Some((new_cost, dx.amax()));
                    lambda = (lambda * 0.1).max(1e-12);
                    break;
                }
                self.nodes = saved;
                lambda *= 10.0;
            }
            let Some((new_cost, step)) = accepted else {
                if !factorised {
                    return Err(RefineError::Singular { unknowns: dim });
                }
                // No damping lowers the cost further: converged to rounding.
                break;
            };
            let decrease = cost - new_cost;
            cost = new_cost;
            if step < options.min_step || decrease <= options.relative_decrease * cost.max(1e-300) {
                break;
            }
        }
        report.final_cost = cost;
        Ok(report)
    }
}

fn graph_residual(nodes: &[Pose], e: &Edge) -> Vector3<f64> {
    residual(&nodes[e.from], &nodes[e.to], &e.relative)
}

fn add_block(h: &mut DMatrix<f64>, r: usize, c: usize, m: &Matrix3<f64>) {
    for i in 0..3 {
        for j in 0..3 {
            h[(r + i, c + j)] += m[(i, j)];
        }
    }
}

fn rot_t(theta: f64) -> Matrix2<f64> {
    let (s, c) = theta.sin_cos();
    Matrix2::new(c, s, -s, c)
}

/// `t2v(Z^-1 o P_i^-1 o P_j)`.
fn residual(pi: &Pose, pj: &Pose, z: &Rigid2) -> Vector3<f64> {
    let d = Vector2::new(pj.x - pi.x, pj.y - pi.y);
    let xt = rot_t(pi.theta) * d;
    let et = rot_t(z.theta) * (xt - z.t);
    Vector3::new(et.x, et.y, wrap_angle(pj.theta - pi.theta - z.theta))
}

/// Jacobians of [`residual`] with respect to `(x, y, theta)` of `P_i` and of `P_j`.
fn jacobians(pi: &Pose, pj: &Pose, z: &Rigid2) -> (Matrix3<f64>, Matrix3<f64>) {
    let rzt = rot_t(z.theta);
    let rit = rot_t(pi.theta);
    let (s, c) = pi.theta.sin_cos();
    // d R_i^T / d theta_i.
    let drit = Matrix2::new(-s, c, -c, -s);
    let d = Vector2::new(pj.x - pi.x, pj.y - pi.y);
    let a = rzt * rit;
    let dth = rzt * drit * d;
    let ja = Matrix3::new(
        -a[(0, 0)],
        -a[(0, 1)],
        dth.x,
        -a[(1, 0)],
        -a[(1, 1)],
        dth.y,
        0.0,
        0.0,
        -1.0,
    );
    let jb = Matrix3::new(
        a[(0, 0)],
        a[(0, 1)],
        0.0,
        a[(1, 0)],
        a[(1, 1)],
        0.0,
        0.0,
        0.0,
        1.0,
    );
    (ja, jb)
}

/// Adjoint of `t` on (x, y, theta) tangent vectors: `t o exp(xi) o t^-1 = exp(Ad_t xi)`.
fn adjoint(t: &Rigid2) -> Matrix3<f64> {
    let (s, c) = t.theta.sin_cos();
    Matrix3::new(c, -s, t.t.y, s, c, -t.t.x, 0.0, 0.0, 1.0)
}

/// Fraction of the frame area of the footprint at `a` that the footprint at `b` covers (both
/// `width` x `height` frames on the world plane): exact, by clipping one rotated rectangle with
/// the other.
pub fn footprint_overlap(a: Pose, b: Pose, width: u32, height: u32) -> f64 {
    let corners = |p: Pose| -> Vec<Vector2<f64>> {
        let (w, h) = (width as f64, height as f64);
        [
            (-0.5, -0.5),
            (w - 0.5, -0.5),
            (w - 0.5, h - 0.5),
            (-0.5, h - 0.5),
        ]
        .iter()
        .map(|&(x, y)| {
            let (wx, wy) = p.pixel_to_world(x, y, width, height);
            Vector2::new(wx, wy)
        })
        .collect()
    };
    let mut poly = corners(a);
    let clip = corners(b);
    // Sutherland-Hodgman against each edge of the (counter-clockwise in y-down, i.e. clockwise
    // on screen) convex clip polygon; the side test uses the clip polygon's orientation.
    let orient = signed_area(&clip).signum();
    for k in 0..clip.len() {
        let (p0, p1) = (clip[k], clip[(k + 1) % clip.len()]);
        let inside = |q: &Vector2<f64>| orient * cross(p1 - p0, q - p0) >= 0.0;
        let input = std::mem::take(&mut poly);
        for i in 0..input.len() {
            let (cur, prev) = (input[i], input[(i + input.len() - 1) % input.len()]);
            let (ci, pi) = (inside(&cur), inside(&prev));
            if ci != pi {
                let (d1, d2) = (cross(p1 - p0, prev - p0), cross(p1 - p0, cur - p0));
                let t = d1 / (d1 - d2);
                poly.push(prev + (cur - prev) * t);
            }
            if ci {
                poly.push(cur);
            }
        }
        if poly.is_empty() {
            return 0.0;
        }
    }
    (signed_area(&poly).abs() / (width as f64 * height as f64)).clamp(0.0, 1.0)
}

fn cross(a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    a.x * b.y - a.y * b.x
}

fn signed_area(poly: &[Vector2<f64>]) -> f64 {
    let n = poly.len();
    (0..n)
        .map(|i| cross(poly[i], poly[(i + 1) % n]))
        .sum::<f64>()
        / 2.0
}

/// Parameters of the refinement.
#[derive(Debug, Clone, PartialEq)]
pub struct RefineConfig {
    /// Own keyframe choice (when the run did not report keyframes): a tracked frame becomes a
    /// keyframe when its footprint overlap with the last keyframe falls below this.
    pub keyframe_overlap: f64,
    /// Keyframe pairs whose footprints overlap at least this much are registered.
    pub pair_overlap: f64,
    /// The direct registration's settings.
    pub direct: DirectConfig,
    /// A pair registration with an RMS residual above this (gray levels) is refused.
    pub max_rms: f32,
    /// ... or with fewer than this fraction of the template's points inside the other frame.
    pub min_inside: f32,
    /// ... or that moves a frame corner more than this (pixels) from where the run put it.
    pub max_correction: f64,
    /// After a solve, edges still off by more than this at a frame corner (pixels) are dropped
    /// as wrong registrations and the graph is solved again.
    pub outlier_px: f64,
    pub solve: SolveOptions,
}

impl Default for RefineConfig {
    fn default() -> Self {
        RefineConfig {
            keyframe_overlap: 0.6,
            pair_overlap: 0.15,
            direct: DirectConfig::default(),
            max_rms: 20.0,
            min_inside: 0.1,
            max_correction: 60.0,
            outlier_px: 2.0,
            solve: SolveOptions::default(),
        }
    }
}

/// Figures of one refinement.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RefineReport {
    pub frames: usize,
    pub keyframes: usize,
    /// Keyframe pairs with enough footprint overlap.
    pub candidate_pairs: usize,
    /// Pair registrations that failed or were refused.
    pub refused: usize,
    /// Edges dropped as outliers after a solve.
    pub outliers: usize,
    /// Edges in the final graph.
    pub edges: usize,
    pub solve: SolveReport,
    /// Largest change of a keyframe position, pixels.
    pub max_shift: f64,
}

impl std::fmt::Display for RefineReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} keyframes of {} frames, {} overlapping pairs, {} edges ({} refused, {} outliers), {} parts, {} iterations, cost {:.4e} -> {:.4e}, largest keyframe shift {:.3} px",
            self.keyframes,
            self.frames,
            self.candidate_pairs,
            self.edges,
            self.refused,
            self.outliers,
            self.solve.fixed.len(),
            self.solve.iterations,
            self.solve.initial_cost,
            self.solve.final_cost,
            self.max_shift
        )
    }
}

/// The refined run.
#[derive(Debug, Clone, PartialEq)]
pub struct Refinement {
    /// One pose per frame pushed, in order.
    pub poses: Vec<Pose>,
    pub report: RefineReport,
}

struct KeyframeRecord {
    frame: usize,
    pose: Pose,
    gray: Vec<u8>,
    template: KeyTemplate,
}

/// Collects the run frame by frame (keyframe images are kept), then refines it.
pub struct Refiner {
    width: u32,
    height: u32,
    config: RefineConfig,
    keyframes: Vec<KeyframeRecord>,
    engine_ids: HashMap<u32, usize>,
    /// Per frame: its pose in the run, the keyframe (index into `keyframes`) it hangs from, and
    /// whether the run measured it against that keyframe (else it was chained frame to frame).
    frames: Vec<(Pose, Option<usize>, bool)>,
    /// Own keyframe choice: the latest tracked frame that is not a keyframe (frame, pose, gray),
    /// made a keyframe at the end so that the end of a chained track is pinned too.
    last_tracked: Option<(usize, Pose, Vec<u8>)>,
    pyramid: Pyramid,
}

impl Refiner {
    pub fn new(width: u32, height: u32, config: RefineConfig) -> Self {
        Refiner {
            width,
            height,
            config,
            keyframes: Vec::new(),
            engine_ids: HashMap::new(),
            frames: Vec::new(),
            last_tracked: None,
            pyramid: Pyramid::default(),
        }
    }

    /// One frame of the run, in order. `gray` is `None` for a frame that could not be read;
    /// `engine_keyframe` is the run's `(keyframe id, new keyframe)` when its method has keyframes
    /// (the engine's own are used then; otherwise keyframes are chosen by footprint overlap).
    pub fn push(
        &mut self,
        gray: Option<&[u8]>,
        pose: Pose,
        tracked: bool,
        engine_keyframe: Option<(u32, bool)>,
    ) -> Result<(), RefineError> {
        let frame = self.frames.len();
        let expected = self.width as usize * self.height as usize;
        if let Some(g) = gray {
            if g.len() != expected {
                return Err(RefineError::FrameSize {
                    frame,
                    got: g.len(),
                    expected,
                    width: self.width,
                    height: self.height,
                });
            }
        }
        let last = self.keyframes.len().checked_sub(1);
        let anchor = match (engine_keyframe, gray) {
            (Some((id, true)), Some(g)) => Some(self.take_keyframe(frame, pose, g, Some(id))),
            (Some((id, _)), _) => self.engine_ids.get(&id).copied().or(last),
            (None, Some(g)) if tracked => {
                let need = last.is_none_or(|k| {
                    footprint_overlap(pose, self.keyframes[k].pose, self.width, self.height)
                        < self.config.keyframe_overlap
                });
                if need {
                    self.last_tracked = None;
                    Some(self.take_keyframe(frame, pose, g, None))
                } else {
                    // Buffer reused: refinement is offline, one frame copy is cheap.
                    let slot = self
                        .last_tracked
                        .get_or_insert_with(|| (0, pose, Vec::new()));
                    slot.0 = frame;
                    slot.1 = pose;
                    slot.2.clear();
                    slot.2.extend_from_slice(g);
                    last
                }
            }
            (None, _) => last,
        };
        self.frames.push((pose, anchor, engine_keyframe.is_some()));
        Ok(())
    }

    fn take_keyframe(&mut self, frame: usize, pose: Pose, gray: &[u8], id: Option<u32>) -> usize {
        let (w, h) = (self.width as usize, self.height as usize);
        self.pyramid
            .build(gray, w, h, self.config.direct.levels as usize);
        let template = KeyTemplate::build(&self.pyramid, &self.config.direct);
        self.keyframes.push(KeyframeRecord {
            frame,
            pose,
            gray: gray.to_vec(),
            template,
        });
        let k = self.keyframes.len() - 1;
        if let Some(id) = id {
            self.engine_ids.insert(id, k);
        }
        k
    }

    /// Frame indices of the keyframes.
    pub fn keyframe_frames(&self) -> Vec<usize> {
        self.keyframes.iter().map(|k| k.frame).collect()
    }

    /// Registers the overlapping keyframe pairs, solves the pose graph and carries the correction
    /// to every frame.
    pub fn refine(&mut self) -> Result<Refinement, RefineError> {
        let (w, h) = (self.width, self.height);
        let cfg = self.config.clone();
        if let Some((frame, pose, gray)) = self.last_tracked.take() {
            let k = self.take_keyframe(frame, pose, &gray, None);
            if let Some(f) = self.frames.get_mut(frame) {
                f.1 = Some(k);
            }
        }
        let kn = self.keyframes.len();
        let mut report = RefineReport {
            frames: self.frames.len(),
            keyframes: kn,
            ..RefineReport::default()
        };
        let half_diag = 0.5 * (w as f64).hypot(h as f64);
        let mut graph = PoseGraph {
            nodes: self.keyframes.iter().map(|k| k.pose).collect(),
            edges: Vec::new(),
        };
        let mut aligner = Aligner::default();
        for j in 1..kn {
            let partners: Vec<usize> = (0..j)
                .filter(|&i| {
                    footprint_overlap(self.keyframes[i].pose, self.keyframes[j].pose, w, h)
                        >= cfg.pair_overlap
                })
                .collect();
            if partners.is_empty() {
                continue;
            }
            report.candidate_pairs += partners.len();
            self.pyramid.build(
                &self.keyframes[j].gray,
                w as usize,
                h as usize,
                cfg.direct.levels as usize,
            );
            for i in partners {
                let (ki, kj) = (&self.keyframes[i], &self.keyframes[j]);
                // Keyframe i's points to keyframe j's points: P_j^-1 o P_i.
                let guess = kj.pose.to_rigid().inverse().compose(&ki.pose.to_rigid());
                let edge = aligner
                    .align(&ki.template, &self.pyramid, guess, &cfg.direct)
                    .filter(|a| a.rms <= cfg.max_rms && a.inside >= cfg.min_inside)
                    .filter(|a| {
                        let moved = (a.motion.t - guess.t).norm()
                            + wrap_angle(a.motion.theta - guess.theta).abs() * half_diag;
                        moved <= cfg.max_correction
                    })
                    .map(|a| Edge {
                        from: i,
                        to: j,
                        relative: a.motion.inverse(),
                        information: information(&ki.template, &a.motion, a.rms),
                    });
                match edge {
                    Some(e) => {
                        tracing::debug!(
                            from = i,
                            to = j,
                            residual = ?graph_residual(&graph.nodes, &e),
                            "pair registered"
                        );
                        graph.edges.push(e);
                    }
                    None => {
                        tracing::debug!(from = i, to = j, "pair registration refused");
                        report.refused += 1;
                    }
                }
            }
        }
        let before = graph.nodes.clone();
        let mut solve = graph.solve(&cfg.solve)?;
        let initial_cost = solve.initial_cost;
        // Wrong registrations show as edges the solved graph cannot satisfy: drop and re-solve.
        for _ in 0..3 {
            let keep: Vec<bool> = graph
                .edges
                .iter()
                .map(|e| {
                    let r = graph.residual(e);
                    r.x.hypot(r.y) + r.z.abs() * half_diag <= cfg.outlier_px
                })
                .collect();
            let dropped = keep.iter().filter(|k| !**k).count();
            if dropped == 0 {
                break;
            }
            report.outliers += dropped;
            let mut it = keep.iter();
            graph.edges.retain(|_| *it.next().unwrap_or(&true));
            graph.nodes = before.clone();
            solve = graph.solve(&cfg.solve)?;
        }
        solve.initial_cost = initial_cost;
        report.edges = graph.edges.len();
        report.solve = solve;
        report.max_shift = before
            .iter()
            .zip(&graph.nodes)
            .map(|(a, b)| (a.x - b.x).hypot(a.y - b.y))
            .fold(0.0, f64::max);
        for (k, (b, a)) in before.iter().zip(&graph.nodes).enumerate() {
            tracing::debug!(
                keyframe = k,
                frame = self.keyframes[k].frame,
                dx = a.x - b.x,
                dy = a.y - b.y,
                dtheta = a.theta - b.theta,
                "keyframe refined"
            );
        }
        // World-frame corrections of the keyframes: refined = C o run pose.
        let corrections: Vec<Rigid2> = before
            .iter()
            .zip(&graph.nodes)
            .map(|(b, a)| a.to_rigid().compose(&b.to_rigid().inverse()))
            .collect();
        let poses = self
            .frames
            .iter()
            .enumerate()
            .map(|(f, &(pose, anchor, measured))| {
                let Some(k) = anchor else { return pose };
                let next = (k + 1 < kn && self.keyframes[k + 1].frame > f).then_some(k + 1);
                let c = match next {
                    // Chained frame to frame (the thesis' method): the drift between two
                    // keyframes grows like a random walk pinned at both ends, so the best
                    // correction blends the two keyframes' corrections by time.
                    Some(n) if !measured => {
                        let (fa, fb) = (
                            self.keyframes[k].frame as f64,
                            self.keyframes[n].frame as f64,
                        );
                        let u = ((f as f64 - fa) / (fb - fa)).clamp(0.0, 1.0);
                        let (ca, cb) = (corrections[k], corrections[n]);
                        Rigid2::new(
                            ca.theta + u * wrap_angle(cb.theta - ca.theta),
                            ca.t.x + u * (cb.t.x - ca.t.x),
                            ca.t.y + u * (cb.t.y - ca.t.y),
                        )
                    }
                    // Registered against its keyframe: keep that relative pose exactly.
                    _ => corrections[k],
                };
                Pose::from_rigid(c.compose(&pose.to_rigid()))
            })
            .collect();
        tracing::debug!("refinement: {report}");
        Ok(Refinement { poses, report })
    }
}

/// Information of the measured relative pose `motion^-1` from the registration's Gauss-Newton
/// Hessian over the template's level-0 points that land inside, divided by the residual variance.
///
/// The registration's noise `d` lives in the keyframe's coordinates (`motion = m o d^-1`), so the
/// relative pose is `Z = d o Z_true`, and the residual's perturbation is `Ad(Z^-1) (-d)`: the
/// information is `Ad(Z)^T H Ad(Z)` with `H` reordered to (x, y, theta).
fn information(template: &KeyTemplate, motion: &Rigid2, rms: f32) -> Matrix3<f64> {
    let mut hd = Matrix3::<f64>::zeros();
    if let Some(l) = template.levels.first() {
        let (s, c) = motion.theta.sin_cos();
        let (wmax, hmax) = ((l.width - 1) as f64, (l.height - 1) as f64);
        for p in &l.points {
            let (px, py) = (p.x as f64, p.y as f64);
            let x = c * px - s * py + motion.t.x + l.cx as f64;
            let y = s * px + c * py + motion.t.y + l.cy as f64;
            if x < 0.0 || y < 0.0 || x >= wmax || y >= hmax {
                continue;
            }
            // Jacobian order in the template is (theta, tx, ty); reorder to (tx, ty, theta).
            let j = Vector3::new(p.jac[1] as f64, p.jac[2] as f64, p.jac[0] as f64);
            hd += j * j.transpose();
        }
    }
    let var = (rms as f64).max(1.0).powi(2);
    let ad = adjoint(&motion.inverse());
    let info = ad.transpose() * (hd / var) * ad;
    // Exact symmetry for the validity check.
    (info + info.transpose()) * 0.5
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    fn exact_edge(nodes: &[Pose], from: usize, to: usize) -> Edge {
        Edge {
            from,
            to,
            relative: nodes[to].relative_to(nodes[from]).to_rigid(),
            information: Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 1e5)),
        }
    }

    /// A square loop of 16 poses (5 per side), odometry edges and one loop-closing edge.
    fn square() -> Vec<Pose> {
        let mut truth = Vec::new();
        for side in 0..4 {
            for k in 0..4 {
                let t = k as f64 * 300.0;
                let (x, y) = match side {
                    0 => (t, 0.0),
                    1 => (1200.0, t),
                    2 => (1200.0 - t, 1200.0),
                    _ => (0.0, 1200.0 - t),
                };
                truth.push(Pose::new(x, y, 0.01 * (side * 4 + k) as f64 - 0.05));
            }
        }
        truth
    }

    fn rms_error(a: &[Pose], b: &[Pose]) -> f64 {
        let s: f64 = a
            .iter()
            .zip(b)
            .map(|(p, q)| (p.x - q.x).powi(2) + (p.y - q.y).powi(2))
            .sum();
        (s / a.len() as f64).sqrt()
    }

    /// Poses from composing the (possibly noisy) odometry edges from node 0.
    fn dead_reckoning(first: Pose, edges: &[Edge], n: usize) -> Vec<Pose> {
        let mut out = vec![first];
        for k in 1..n {
            let e = edges.iter().find(|e| e.from == k - 1 && e.to == k).unwrap();
            out.push(Pose::from_rigid(out[k - 1].to_rigid().compose(&e.relative)));
        }
        out
    }

    #[test]
    fn square_loop_with_exact_edges_recovers_truth() {
        let truth = square();
        let n = truth.len();
        let mut edges: Vec<Edge> = (1..n).map(|k| exact_edge(&truth, k - 1, k)).collect();
        edges.push(exact_edge(&truth, n - 1, 0));
        edges.push(exact_edge(&truth, 2, 13));
        // Planted drift: the initial poses bend away from the truth a little more each step.
        let start: Vec<Pose> = truth
            .iter()
            .enumerate()
            .map(|(k, p)| {
                let k = k as f64;
                Pose::new(
                    p.x + 0.8 * k,
                    p.y - 0.5 * k + 0.02 * k * k,
                    p.theta + 0.002 * k,
                )
            })
            .collect();
        let mut g = PoseGraph {
            nodes: start.clone(),
            edges,
        };
        let before = rms_error(&g.nodes, &truth);
        let r = g.solve(&SolveOptions::default()).unwrap();
        let after = rms_error(&g.nodes, &truth);
        assert!(before > 5.0, "{before}");
        assert!(after < 1e-6, "{after} ({r:?})");
        for (p, t) in g.nodes.iter().zip(&truth) {
            assert!((p.theta - t.theta).abs() < 1e-9);
        }
        assert_eq!(r.fixed, vec![0]);
        assert!(r.final_cost < 1e-12 && r.initial_cost > 1.0, "{r:?}");
    }

    #[test]
    fn noisy_edges_reduce_loop_error() {
        let truth = square();
        let n = truth.len();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (nt, nr) = (
            Normal::new(0.0, 0.3).unwrap(),
            Normal::new(0.0, 0.001).unwrap(),
        );
        let info = Matrix3::from_diagonal(&Vector3::new(1.0 / 0.09, 1.0 / 0.09, 1e6));
        let mut noisy = |from: usize, to: usize| {
            let z = truth[to].relative_to(truth[from]);
            Edge {
                from,
                to,
                relative: Rigid2::new(
                    z.theta + nr.sample(&mut rng),
                    z.x + nt.sample(&mut rng),
                    z.y + nt.sample(&mut rng),
                ),
                information: info,
            }
        };
        let mut edges: Vec<Edge> = (1..n).map(|k| noisy(k - 1, k)).collect();
        let odometry = dead_reckoning(truth[0], &edges, n);
        edges.push(noisy(n - 1, 0));
        edges.push(noisy(1, n - 2));
        edges.push(noisy(5, 10));
        let mut g = PoseGraph {
            nodes: odometry.clone(),
            edges,
        };
        g.solve(&SolveOptions::default()).unwrap();
        let (before, after) = (rms_error(&odometry, &truth), rms_error(&g.nodes, &truth));
        let end = |p: &[Pose]| (p[n - 1].x - truth[n - 1].x).hypot(p[n - 1].y - truth[n - 1].y);
        eprintln!(
            "noisy square: RMS {before:.3} -> {after:.3} px, end {:.3} -> {:.3} px",
            end(&odometry),
            end(&g.nodes)
        );
        assert!(after < 0.7 * before, "{before} -> {after}");
        assert!(
            end(&g.nodes) < 0.5 * end(&odometry),
            "{} -> {}",
            end(&odometry),
            end(&g.nodes)
        );
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let (pi, pj) = (Pose::new(3.0, -2.0, 0.3), Pose::new(40.0, 12.0, 0.45));
        let z = Rigid2::new(0.1, 30.0, 20.0);
        let (ja, jb) = jacobians(&pi, &pj, &z);
        let h = 1e-6;
        for k in 0..3 {
            let bump = |p: Pose, s: f64| {
                let mut q = p;
                match k {
                    0 => q.x += s,
                    1 => q.y += s,
                    _ => q.theta += s,
                }
                q
            };
            let da =
                (residual(&bump(pi, h), &pj, &z) - residual(&bump(pi, -h), &pj, &z)) / (2.0 * h);
            let db =
                (residual(&pi, &bump(pj, h), &z) - residual(&pi, &bump(pj, -h), &z)) / (2.0 * h);
            for r in 0..3 {
                assert!((da[r] - ja[(r, k)]).abs() < 1e-6, "a {r},{k}: {da} vs {ja}");
                assert!((db[r] - jb[(r, k)]).abs() < 1e-6, "b {r},{k}: {db} vs {jb}");
            }
        }
    }

    #[test]
    fn adjoint_conjugates_small_motions() {
        let t = Rigid2::new(0.4, 12.0, -7.0);
        let xi = Vector3::new(0.3, -0.2, 1e-4);
        let small = Rigid2::new(xi.z, xi.x, xi.y);
        let conj = t.compose(&small).compose(&t.inverse());
        let pred = adjoint(&t) * xi;
        assert!((conj.t.x - pred.x).abs() < 1e-5 && (conj.t.y - pred.y).abs() < 1e-5);
        assert!((conj.theta - pred.z).abs() < 1e-12);
    }

    #[test]
    fn footprint_overlap_closed_forms() {
        let (w, h) = (100u32, 50u32);
        let o = Pose::ORIGIN;
        assert!((footprint_overlap(o, o, w, h) - 1.0).abs() < 1e-12);
        assert!((footprint_overlap(o, Pose::new(25.0, 0.0, 0.0), w, h) - 0.75).abs() < 1e-12);
        assert!((footprint_overlap(o, Pose::new(50.0, 25.0, 0.0), w, h) - 0.25).abs() < 1e-12);
        assert_eq!(footprint_overlap(o, Pose::new(500.0, 0.0, 0.0), w, h), 0.0);
        // A square rotated by 45 degrees about the same centre: the overlap is the regular octagon
        // inside the square, area 2 (sqrt 2 - 1) s^2 of s^2.
        let r = footprint_overlap(o, Pose::new(0.0, 0.0, std::f64::consts::FRAC_PI_4), 60, 60);
        assert!((r - 2.0 * (2f64.sqrt() - 1.0)).abs() < 1e-9, "{r}");
    }

    /// A smooth multi-octave texture on the world plane seen by a `w` x `h` camera at `pose`.
    fn render(w: usize, h: usize, pose: Pose) -> Vec<u8> {
        (0..w * h)
            .map(|i| {
                let (x, y) =
                    pose.pixel_to_world((i % w) as f64, (i / w) as f64, w as u32, h as u32);
                let v = 128.0
                    + 35.0 * (0.021 * x + 0.013 * y).sin()
                    + 30.0 * (0.047 * x - 0.039 * y).cos()
                    + 25.0 * (0.093 * x + 0.075 * y + 1.0).sin()
                    + 20.0 * (0.17 * x - 0.21 * y).cos() * (0.05 * y).cos()
                    + 15.0 * (0.41 * x + 0.33 * y).sin();
                v.round().clamp(0.0, 255.0) as u8
            })
            .collect()
    }

    /// Frames rendered at known poses around a closed square, handed over with a planted drift
    /// (as a frame-to-frame chain would have it): the refined poses land on the truth.
    #[test]
    fn refiner_removes_planted_drift_on_rendered_frames() {
        let (w, h) = (256u32, 192u32);
        let mut truth = Vec::new();
        for side in 0..4 {
            for k in 0..4 {
                let t = 60.0 * k as f64;
                let (x, y) = match side {
                    0 => (t, 0.0),
                    1 => (240.0, t),
                    2 => (240.0 - t, 240.0),
                    _ => (0.0, 240.0 - t),
                };
                truth.push(Pose::new(x, y, 0.002 * (side * 4 + k) as f64));
            }
        }
        truth.push(truth[0]);
        let mut refiner = Refiner::new(w, h, RefineConfig::default());
        let drifted: Vec<Pose> = truth
            .iter()
            .enumerate()
            .map(|(k, p)| {
                let k = k as f64;
                Pose::new(p.x + 0.25 * k, p.y - 0.15 * k, p.theta + 0.0004 * k)
            })
            .collect();
        for (t, d) in truth.iter().zip(&drifted) {
            let gray = render(w as usize, h as usize, *t);
            refiner.push(Some(&gray), *d, true, None).unwrap();
        }
        let r = refiner.refine().unwrap();
        let before = rms_error(&drifted, &truth);
        let after = rms_error(&r.poses, &truth);
        eprintln!(
            "rendered square: {} ; RMS {before:.3} -> {after:.4} px",
            r.report
        );
        assert!(before > 2.0, "{before}");
        assert!(after < 0.05, "{after}: {}", r.report);
        assert_eq!(r.poses[0], Pose::ORIGIN, "the first keyframe is held");
        assert!(
            r.report.edges > r.report.keyframes,
            "loops closed: {}",
            r.report
        );
        assert_eq!(r.report.outliers, 0);
        // A buffer of the wrong size is refused with the sizes named.
        assert!(matches!(
            refiner.push(Some(&[0u8; 10]), Pose::ORIGIN, true, None),
            Err(RefineError::FrameSize { got: 10, .. })
        ));
    }

    #[test]
    fn disconnected_parts_each_keep_an_anchor_and_bad_edges_are_refused() {
        let truth = square();
        let mut g = PoseGraph {
            nodes: truth.clone(),
            edges: vec![exact_edge(&truth, 0, 1), exact_edge(&truth, 5, 6)],
        };
        let r = g.solve(&SolveOptions::default()).unwrap();
        assert_eq!(r.fixed.len(), truth.len() - 2);
        assert!(r.fixed.contains(&0) && r.fixed.contains(&5) && !r.fixed.contains(&6));
        g.edges.push(exact_edge(&truth, 3, 3));
        assert!(matches!(
            g.solve(&SolveOptions::default()),
            Err(RefineError::BadEdge { .. })
        ));
        g.edges.pop();
        let mut bad = exact_edge(&truth, 1, 2);
        bad.information[(0, 1)] = 5.0;
        g.edges.push(bad);
        assert!(matches!(
            g.solve(&SolveOptions::default()),
            Err(RefineError::BadInformation { edge: 2, .. })
        ));
    }
}
