//! The keyframe method: each frame is registered directly against the current keyframe (so error
//! accumulates only when the keyframe changes), keyframes switch by overlap, and old keyframes
//! that the camera comes back to are re-used, which closes loops live: the pose jumps back onto
//! the map laid down earlier instead of carrying the drift.
//!
//! When the registration from the motion prediction fails (or there is no prediction) the motion
//! is acquired from phase-correlation candidates ([`super::relocalise`]); if the keyframe still
//! does not hold (a burst of speed blurs the frame far from the sharp keyframe), the frame is
//! registered against the previous frame, blurred alike, which becomes a keyframe, before the
//! track is declared lost. Once lost, no keyframe is taken at the held, wrong pose: every frame is looked
//! for in the stored keyframes, nearest the last good pose first and then in turn over all of
//! them, a bounded number a frame, and the track resumes where a confirmed registration puts it.

use super::config::{KeyframeConfig, RelocaliseConfig};
use super::direct::{Aligner, Alignment, DirectConfig, KeyTemplate};
use super::pyramid::Pyramid;
use super::relocalise::{Peak, PhaseCorrelator, Spectrum};
use crate::geometry::{Pose, Rigid2};

/// Largest distance by which a frame corner moves between poses `a` and `b` (pixels).
fn corner_shift(a: &Pose, b: &Pose, width: usize, height: usize) -> f64 {
    let (hw, hh) = (width as f64 / 2.0, height as f64 / 2.0);
    let (sa, ca) = a.theta.sin_cos();
    let (sb, cb) = b.theta.sin_cos();
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    [(-hw, -hh), (hw, -hh), (-hw, hh), (hw, hh)]
        .iter()
        .map(|&(px, py)| {
            let ex = dx + (cb - ca) * px - (sb - sa) * py;
            let ey = dy + (sb - sa) * px + (cb - ca) * py;
            ex.hypot(ey)
        })
        .fold(0.0, f64::max)
}

/// Whether a registration holds: at least `min_inside` of the keyframe's points in view and a
/// residual of at most `max_rms` over them, or, when the view is partly covered by something the
/// keyframe does not show (blank paper past the print's edge), at least half the points agreeing
/// within half of `max_rms` and `min_inside` of the keyframe seen agreeing.
pub fn holds(a: &Alignment, max_rms: f32, min_inside: f32) -> bool {
    a.inside >= min_inside
        && (a.rms <= max_rms
            || (a.agreeing >= 0.5
                && a.agreeing_rms <= 0.5 * max_rms
                && a.inside * a.agreeing >= min_inside))
}

/// Whether the photometric gain of a registration is one the scene can have: within
/// `min_gain..=1/min_gain` of the keyframe's. A scanner lifted off the sheet sees it far darker
/// (its own light spreads) and defocused; such a view still registers with a small residual once
/// the gain is divided out, but wherever the blur lets it slide.
pub fn plausible_gain(a: &Alignment, min_gain: f32) -> bool {
    min_gain <= 0.0 || (a.gain >= min_gain && a.gain <= 1.0 / min_gain)
}

/// A stored keyframe: its registration template and its pose.
#[derive(Debug, Clone)]
pub struct Keyframe {
    pub id: u32,
    pub pose: Pose,
    /// Frame index at which it was taken.
    pub created: u64,
    pub template: KeyTemplate,
    /// Thumbnail spectrum for acquisition and relocalisation.
    pub spectrum: Spectrum,
}

/// What the keyframe tracker did with one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KeyframeStep {
    /// The camera pose, or `None` when the registration failed (track lost).
    pub pose: Option<Pose>,
    /// Registration quality against the keyframe used.
    pub alignment: Option<Alignment>,
    /// Frame-to-frame motion (points of the previous frame to this one).
    pub motion: Option<Rigid2>,
    /// Keyframe registered against.
    pub keyframe: u32,
    /// A new keyframe was taken from this frame.
    pub new_keyframe: bool,
    /// An older keyframe was re-used; the pose was corrected by this many pixels.
    pub loop_correction: Option<f64>,
    /// The pose was found by the relocalisation search after the track was lost (or doubtful).
    pub relocalised: bool,
    /// The registration from the prediction was doubtful (residual above
    /// `relocalise.doubtful_rms`) and no search confirmed a better one: not to be pasted.
    pub doubtful: bool,
    /// Keyframes phase-correlated with this frame (acquisition and relocalisation).
    pub correlated: u32,
}

impl KeyframeStep {
    fn new(pose: Option<Pose>, keyframe: u32) -> Self {
        KeyframeStep {
            pose,
            alignment: None,
            motion: None,
            keyframe,
            new_keyframe: false,
            loop_correction: None,
            relocalised: false,
            doubtful: false,
            correlated: 0,
        }
    }
}

/// While lost: the last good pose and where the search over all keyframes stands.
#[derive(Debug, Clone, Copy)]
struct Lost {
    last_pose: Pose,
    /// Next keyframe index of the global search.
    cursor: usize,
}

/// A relocalisation candidate: keyframe index and its phase-correlation peak.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    index: usize,
    peak: Peak,
}

/// Keyframe registration state between frames.
#[derive(Debug, Default)]
pub struct KeyframeTracker {
    keyframes: Vec<Keyframe>,
    /// Index into `keyframes` of the current one.
    current: Option<usize>,
    /// Current keyframe's points to the previous frame's points.
    to_prev: Rigid2,
    /// Frame-to-frame motion of the last tracked frame.
    velocity: Option<Rigid2>,
    pyramid: Pyramid,
    /// The previous frame's pyramid (swapped, never copied) and its pose when it was tracked:
    /// a frame the keyframe no longer registers (a burst of speed blurs it far from the sharp
    /// keyframe) is tried against the frame before it, blurred alike, before it is lost.
    prev_pyramid: Pyramid,
    prev_pose: Option<Pose>,
    aligner: Aligner,
    next_id: u32,
    since_loop_check: u32,
    /// The pose last reported, for the still hold.
    held: Option<Pose>,
    lost: Option<Lost>,
    correlator: PhaseCorrelator,
    // Scratch of the searches, reused.
    peaks: Vec<Peak>,
    candidates: Vec<Candidate>,
    nearest: Vec<(f64, usize)>,
}

impl KeyframeTracker {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn keyframes(&self) -> &[Keyframe] {
        &self.keyframes
    }

    /// Whether the track is lost and frames are being looked for in the map.
    pub fn is_lost(&self) -> bool {
        self.lost.is_some()
    }

    /// Forgets everything (a new scan).
    pub fn reset(&mut self) {
        self.keyframes.clear();
        self.current = None;
        self.to_prev = Rigid2::IDENTITY;
        self.velocity = None;
        self.since_loop_check = 0;
        self.held = None;
        self.lost = None;
        self.prev_pose = None;
    }

    /// Continues after an interruption: the next frame becomes a keyframe at `pose` (stored
    /// keyframes stay, so returning to known ground closes the gap).
    pub fn restart(&mut self) {
        self.current = None;
        self.velocity = None;
        self.held = None;
        self.lost = None;
        self.prev_pose = None;
    }

    /// Registers one gray frame. `pose` is the engine's pose after the previous frame (used for a
    /// first keyframe); `frame_index` numbers processed frames; `gap` counts camera frames since
    /// the previous one.
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        gray: &[u8],
        width: usize,
        height: usize,
        pose: Pose,
        frame_index: u64,
        gap: u32,
        direct: &DirectConfig,
        config: &KeyframeConfig,
        reloc: &RelocaliseConfig,
    ) -> KeyframeStep {
        std::mem::swap(&mut self.pyramid, &mut self.prev_pyramid);
        let prev = self.prev_pose.take().filter(|_| gap <= 1);
        self.pyramid
            .build(gray, width, height, direct.levels as usize);
        self.correlator.new_frame();
        let step = self.register(
            pose,
            prev,
            width,
            height,
            frame_index,
            gap,
            direct,
            config,
            reloc,
        );
        self.prev_pose = step.pose.filter(|_| !step.doubtful && self.lost.is_none());
        step
    }

    /// [`Self::step`] on the frame's pyramid; `prev`: the previous frame's pose when it was
    /// tracked (its pyramid is `prev_pyramid`).
    #[allow(clippy::too_many_arguments)]
    fn register(
        &mut self,
        pose: Pose,
        prev: Option<Pose>,
        width: usize,
        height: usize,
        frame_index: u64,
        gap: u32,
        direct: &DirectConfig,
        config: &KeyframeConfig,
        reloc: &RelocaliseConfig,
    ) -> KeyframeStep {
        let Some(cur) = self.current else {
            self.held = Some(pose);
            let id = self.take_keyframe(pose, frame_index, direct, config);
            let mut step = KeyframeStep::new(Some(pose), id);
            step.new_keyframe = true;
            return step;
        };
        if self.lost.is_some() {
            return self.relocalise(frame_index, direct, config, reloc, false);
        }
        // Constant-velocity prediction over the gap.
        let mut predicted = self.to_prev;
        if let Some(v) = self.velocity {
            for _ in 0..gap.max(1) {
                predicted = v.compose(&predicted);
            }
        }
        let passes = |a: &Alignment| {
            holds(a, config.max_rms, config.min_inside) && plausible_gain(a, reloc.min_gain)
        };
        let doubtful = |a: &Alignment| !holds(a, reloc.doubtful_rms, config.min_inside);
        let mut result = self.aligner.align(
            &self.keyframes[cur].template,
            &self.pyramid,
            predicted,
            direct,
        );
        let mut correlated = 0;
        let settled = result.is_some_and(|a| passes(&a) && !doubtful(&a));
        if reloc.acquire && (self.velocity.is_none() || !settled) {
            // No prediction to trust: try the translations phase correlation proposes.
            correlated += 1;
            self.correlator.correlate(
                &self.keyframes[cur].spectrum,
                &self.pyramid,
                &mut self.peaks,
            );
            for i in 0..self.peaks.len() {
                let peak = self.peaks[i];
                if peak.strength < reloc.min_peak {
                    continue;
                }
                let initial = Rigid2::new(predicted.theta, peak.tx, peak.ty);
                let candidate = self.aligner.align(
                    &self.keyframes[cur].template,
                    &self.pyramid,
                    initial,
                    direct,
                );
                if let Some(c) = candidate.filter(|c| passes(c)) {
                    if result.is_none_or(|r| !passes(&r) || c.rms < r.rms) {
                        result = Some(c);
                    }
                }
            }
        }
        let holds_up = result.is_some_and(|a| passes(&a) && !doubtful(&a));
        if !holds_up {
            if let Some(step) = self.bridge(prev, frame_index, direct, config, reloc) {
                return step;
            }
        }
        let Some(a) = result.filter(|a| passes(a)) else {
            // Lost: the pose stays, no keyframe is taken at it; look for this frame in the map.
            self.enter_lost(pose);
            let mut step = self.relocalise(frame_index, direct, config, reloc, false);
            step.correlated += correlated;
            if step.pose.is_none() {
                step.alignment = result;
            }
            return step;
        };
        if doubtful(&a) {
            // A registration that passed, but poorly: a search over the map may find better.
            let last = self.held.unwrap_or(pose);
            self.enter_lost(last);
            let mut step = self.relocalise(frame_index, direct, config, reloc, true);
            step.correlated += correlated;
            if step.pose.is_some() {
                return step;
            }
            // Nothing better: keep tracking from the doubtful registration, but paste nothing.
            // The motion it measured still predicts the next frame (a burst of speed blurs the
            // frame, so its residual is high, but its motion is about right; no prediction at
            // all would start the next frame a whole frame's motion off).
            self.lost = None;
            let key = &self.keyframes[cur];
            let new_pose = key.pose.compose_motion(&a.motion);
            let motion = a.motion.compose(&self.to_prev.inverse());
            let k = gap.max(1) as f64;
            self.current = Some(cur);
            self.to_prev = a.motion;
            self.velocity = Some(Rigid2::new(
                motion.theta / k,
                motion.t.x / k,
                motion.t.y / k,
            ));
            self.held = Some(new_pose);
            let mut step = KeyframeStep::new(Some(new_pose), key.id);
            step.alignment = Some(a);
            step.doubtful = true;
            step.correlated = correlated;
            return step;
        }
        let key = &self.keyframes[cur];
        let key_pose = key.pose;
        let key_id = key.id;
        let motion = a.motion.compose(&self.to_prev.inverse());
        let k = gap.max(1) as f64;
        self.velocity = Some(if gap > 1 {
            Rigid2::new(motion.theta / k, motion.t.x / k, motion.t.y / k)
        } else {
            motion
        });
        self.to_prev = a.motion;
        let mut new_pose = key_pose.compose_motion(&a.motion);
        if let Some(h) = self.held {
            if corner_shift(&h, &new_pose, width, height) <= config.still_threshold {
                new_pose = h;
            }
        }
        self.held = Some(new_pose);
        let mut step = KeyframeStep::new(Some(new_pose), key_id);
        step.alignment = Some(a);
        step.motion = Some(motion);
        step.correlated = correlated;
        // Loop closure: an older keyframe that overlaps this frame well takes over.
        self.since_loop_check += 1;
        let overlap = self.keyframes[cur].template.overlap(&a.motion);
        if config.loop_every > 0
            && (self.since_loop_check >= config.loop_every || overlap < config.min_overlap)
        {
            self.since_loop_check = 0;
            if let Some((idx, b)) =
                self.find_old_keyframe(new_pose, cur, frame_index, direct, config)
            {
                let old = &self.keyframes[idx];
                let corrected = old.pose.compose_motion(&b.motion);
                step.loop_correction =
                    Some((corrected.x - new_pose.x).hypot(corrected.y - new_pose.y));
                new_pose = corrected;
                self.held = Some(new_pose);
                step.pose = Some(new_pose);
                step.alignment = Some(b);
                step.keyframe = old.id;
                self.current = Some(idx);
                self.to_prev = b.motion;
                return step;
            }
        }
        if overlap < config.min_overlap {
            // A new keyframe's pose is all later frames stand on: tie it to every older keyframe
            // it overlaps (the earlier rows of a raster), not only to the one before it.
            let fused =
                self.fuse_with_old_keyframes(new_pose, &a, cur, frame_index, direct, config);
            if fused != new_pose {
                new_pose = fused;
                self.held = Some(new_pose);
                step.pose = Some(new_pose);
            }
            step.keyframe = self.take_keyframe(new_pose, frame_index, direct, config);
            step.new_keyframe = true;
        }
        step
    }

    /// The pose of a frame about to become a keyframe, averaged over its registration against the
    /// current keyframe (`chain`) and against up to `keyframes.cross_links` older keyframes
    /// that overlap it by at least `keyframes.cross_overlap`, each weighted by its point count.
    /// Each older registration must start close to where the chain puts it and end close to
    /// it too (a few pixels), so a bad one cannot pull the pose away.
    fn fuse_with_old_keyframes(
        &mut self,
        pose: Pose,
        chain: &Alignment,
        current: usize,
        frame_index: u64,
        direct: &DirectConfig,
        config: &KeyframeConfig,
    ) -> Pose {
        if config.cross_links == 0 {
            return pose;
        }
        let here = pose.to_rigid().inverse();
        self.nearest.clear();
        for (i, k) in self.keyframes.iter().enumerate() {
            if i == current || frame_index.saturating_sub(k.created) < config.loop_min_age as u64 {
                continue;
            }
            let ov = k.template.overlap(&here.compose(&k.pose.to_rigid()));
            if ov >= config.cross_overlap {
                self.nearest.push((-(ov as f64), i));
            }
        }
        if self.nearest.is_empty() {
            return pose;
        }
        self.nearest.sort_by(|a, b| a.0.total_cmp(&b.0));
        let w0 = chain.points as f64;
        let (mut sx, mut sy, mut st, mut sw) = (w0 * pose.x, w0 * pose.y, 0.0, w0);
        for j in 0..(config.cross_links as usize).min(self.nearest.len()) {
            let idx = self.nearest[j].1;
            let k = &self.keyframes[idx];
            let m = here.compose(&k.pose.to_rigid());
            let Some(b) = self.aligner.align(&k.template, &self.pyramid, m, direct) else {
                continue;
            };
            let moved = (b.motion.t - m.t).norm();
            if !holds(&b, config.max_rms, config.cross_overlap * 0.8) || moved > 3.0 {
                continue;
            }
            let p = k.pose.compose_motion(&b.motion);
            let w = b.points as f64;
            sx += w * p.x;
            sy += w * p.y;
            st += w * crate::geometry::wrap_angle(p.theta - pose.theta);
            sw += w;
        }
        Pose::new(sx / sw, sy / sw, pose.theta + st / sw)
    }

    /// The frame the keyframe did not register, tried against the previous frame (tracked, at
    /// `prev`), which becomes a keyframe for it: at speed both are blurred alike where the
    /// keyframe is sharp. From the motion prediction, then from the phase-correlation peaks.
    /// `None`: it does not register there either (the keyframe taken stays: it is good ground).
    fn bridge(
        &mut self,
        prev: Option<Pose>,
        frame_index: u64,
        direct: &DirectConfig,
        config: &KeyframeConfig,
        reloc: &RelocaliseConfig,
    ) -> Option<KeyframeStep> {
        let prev = prev?;
        let velocity = self.velocity?;
        let template = KeyTemplate::build(&self.prev_pyramid, direct);
        let spectrum = self.correlator.spectrum(&self.prev_pyramid);
        // The correlator's frame spectrum was overwritten by the previous frame's.
        self.correlator.new_frame();
        let passes = |a: &Alignment| {
            holds(a, config.max_rms, config.min_inside)
                && holds(a, reloc.doubtful_rms, config.min_inside)
                && plausible_gain(a, reloc.min_gain)
        };
        let mut best = self
            .aligner
            .align(&template, &self.pyramid, velocity, direct)
            .filter(passes);
        if best.is_none() && reloc.acquire {
            self.correlator
                .correlate(&spectrum, &self.pyramid, &mut self.peaks);
            for i in 0..self.peaks.len() {
                let peak = self.peaks[i];
                if peak.strength < reloc.min_peak {
                    continue;
                }
                let initial = Rigid2::new(velocity.theta, peak.tx, peak.ty);
                let c = self
                    .aligner
                    .align(&template, &self.pyramid, initial, direct)
                    .filter(passes);
                if let Some(c) = c {
                    if best.is_none_or(|b| c.rms < b.rms) {
                        best = Some(c);
                    }
                }
            }
        }
        let id = self.push_keyframe(
            template,
            spectrum,
            prev,
            frame_index.saturating_sub(1),
            config,
        );
        let a = best?;
        let new_pose = prev.compose_motion(&a.motion);
        tracing::debug!(
            frame = frame_index,
            rms = a.rms,
            "registered against the previous frame (the keyframe did not hold)"
        );
        self.velocity = Some(a.motion);
        self.to_prev = a.motion;
        self.held = Some(new_pose);
        let mut step = KeyframeStep::new(Some(new_pose), id);
        step.alignment = Some(a);
        step.motion = Some(a.motion);
        step.new_keyframe = true;
        step.correlated = 1;
        if self.keyframes[self.keyframes.len() - 1]
            .template
            .overlap(&a.motion)
            < config.min_overlap
        {
            step.keyframe = self.take_keyframe(new_pose, frame_index, direct, config);
        }
        Some(step)
    }

    fn enter_lost(&mut self, last_pose: Pose) {
        self.velocity = None;
        self.held = None;
        let cursor = self.lost.map_or(0, |l| l.cursor);
        self.lost = Some(Lost { last_pose, cursor });
    }

    /// One bounded slice of the search for the current frame in the stored keyframes: the
    /// `near` keyframes nearest the last good pose, then `per_frame` more in turn over all of
    /// them; the strongest phase-correlation peaks are confirmed by the fine registration under
    /// the strict gate. Found: the track resumes there. `doubtful`: the frame was registered,
    /// poorly; a search that finds nothing leaves the caller to decide.
    fn relocalise(
        &mut self,
        frame_index: u64,
        direct: &DirectConfig,
        config: &KeyframeConfig,
        reloc: &RelocaliseConfig,
        doubtful: bool,
    ) -> KeyframeStep {
        let Some(mut lost) = self.lost else {
            return KeyframeStep::new(None, 0);
        };
        let cur_id = self.current.map_or(0, |c| self.keyframes[c].id);
        let mut step = KeyframeStep::new(None, cur_id);
        if !reloc.enabled || self.keyframes.is_empty() {
            return step;
        }
        let n = self.keyframes.len();
        let last = lost.last_pose;
        self.candidates.clear();
        // Nearest the last good pose first (the keyframe in use among them).
        self.nearest.clear();
        for (i, k) in self.keyframes.iter().enumerate() {
            let d = (k.pose.x - last.x).hypot(k.pose.y - last.y);
            let d = if Some(i) == self.current { -1.0 } else { d };
            self.nearest.push((d, i));
        }
        let near = (reloc.near as usize).min(n);
        if near > 0 && near < n {
            self.nearest
                .select_nth_unstable_by(near - 1, |a, b| a.0.total_cmp(&b.0));
        }
        for j in 0..near {
            let idx = self.nearest[j].1;
            self.correlate_candidate(idx, reloc, &mut step);
        }
        let near_set =
            |i: usize, nearest: &[(f64, usize)]| nearest[..near].iter().any(|e| e.1 == i);
        let mut tried = 0;
        let mut visited = 0;
        while tried < reloc.per_frame as usize && visited < n {
            let idx = lost.cursor % n;
            lost.cursor = (lost.cursor + 1) % n;
            visited += 1;
            if near_set(idx, &self.nearest) {
                continue;
            }
            self.correlate_candidate(idx, reloc, &mut step);
            tried += 1;
        }
        self.lost = Some(lost);
        self.candidates
            .sort_by(|a, b| b.peak.strength.total_cmp(&a.peak.strength));
        let mut best: Option<(usize, Alignment)> = None;
        for j in 0..(reloc.confirm as usize).min(self.candidates.len()) {
            let Candidate { index, peak } = self.candidates[j];
            let key = &self.keyframes[index];
            let initial = Rigid2::new(
                crate::geometry::wrap_angle(last.theta - key.pose.theta),
                peak.tx,
                peak.ty,
            );
            let Some(a) = self
                .aligner
                .align(&key.template, &self.pyramid, initial, direct)
            else {
                continue;
            };
            // The strict gate: a wrong place registers with a large residual, or wanders off
            // the correlation's estimate looking for one.
            let scale = (1u64 << key.spectrum.level) as f64;
            let agrees = (a.motion.t.x - peak.tx).hypot(a.motion.t.y - peak.ty) <= 4.0 * scale;
            let confirmed = holds(&a, reloc.max_rms, reloc.min_inside.max(config.min_inside))
                && plausible_gain(&a, reloc.min_gain)
                && agrees;
            tracing::debug!(
                keyframe = key.id,
                strength = peak.strength,
                rms = a.rms,
                inside = a.inside,
                agrees,
                confirmed,
                "relocalisation candidate"
            );
            if confirmed && best.is_none_or(|b| a.rms < b.1.rms) {
                best = Some((index, a));
            }
        }
        let Some((idx, a)) = best else {
            return step;
        };
        let key = &self.keyframes[idx];
        let found = key.pose.compose_motion(&a.motion);
        tracing::info!(
            keyframe = key.id,
            x = found.x,
            y = found.y,
            rms = a.rms,
            moved = (found.x - last.x).hypot(found.y - last.y),
            "relocalised"
        );
        self.lost = None;
        self.current = Some(idx);
        self.to_prev = a.motion;
        self.velocity = None;
        self.held = Some(found);
        self.since_loop_check = 0;
        step.pose = Some(found);
        step.alignment = Some(a);
        step.keyframe = key.id;
        step.relocalised = true;
        step.doubtful = doubtful && !holds(&a, reloc.doubtful_rms, config.min_inside);
        let overlap = key.template.overlap(&a.motion);
        if overlap < config.min_overlap {
            // A frame found at the edge of a keyframe starts a new one at once: the next frames
            // move further off it.
            step.keyframe = self.take_keyframe(found, frame_index, direct, config);
            step.new_keyframe = true;
        }
        step
    }

    fn correlate_candidate(
        &mut self,
        idx: usize,
        reloc: &RelocaliseConfig,
        step: &mut KeyframeStep,
    ) {
        self.correlator.correlate(
            &self.keyframes[idx].spectrum,
            &self.pyramid,
            &mut self.peaks,
        );
        step.correlated += 1;
        for &peak in &self.peaks {
            if peak.strength >= reloc.min_peak {
                self.candidates.push(Candidate { index: idx, peak });
            }
        }
    }

    /// The best older keyframe (by predicted overlap) that registers well with the current frame.
    fn find_old_keyframe(
        &mut self,
        pose: Pose,
        current: usize,
        frame_index: u64,
        direct: &DirectConfig,
        config: &KeyframeConfig,
    ) -> Option<(usize, Alignment)> {
        let here = pose.to_rigid().inverse();
        let current_overlap = {
            let k = &self.keyframes[current];
            k.template.overlap(&here.compose(&k.pose.to_rigid()))
        };
        let mut best: Option<(usize, f32, Rigid2)> = None;
        for (i, k) in self.keyframes.iter().enumerate() {
            if i == current || frame_index.saturating_sub(k.created) < config.loop_min_age as u64 {
                continue;
            }
            // Old keyframe points to this frame's points: P_here^-1 o P_old.
            let m = here.compose(&k.pose.to_rigid());
            let ov = k.template.overlap(&m);
            if ov >= config.loop_overlap && ov > current_overlap && best.is_none_or(|b| ov > b.1) {
                best = Some((i, ov, m));
            }
        }
        let (idx, _, m) = best?;
        let a = self
            .aligner
            .align(&self.keyframes[idx].template, &self.pyramid, m, direct)?;
        holds(&a, config.max_rms, config.min_inside).then_some((idx, a))
    }

    fn take_keyframe(
        &mut self,
        pose: Pose,
        frame_index: u64,
        direct: &DirectConfig,
        config: &KeyframeConfig,
    ) -> u32 {
        let template = KeyTemplate::build(&self.pyramid, direct);
        let spectrum = self.correlator.spectrum(&self.pyramid);
        self.push_keyframe(template, spectrum, pose, frame_index, config)
    }

    /// Stores a keyframe and makes it the current one.
    fn push_keyframe(
        &mut self,
        template: KeyTemplate,
        spectrum: Spectrum,
        pose: Pose,
        frame_index: u64,
        config: &KeyframeConfig,
    ) -> u32 {
        let id = self.next_id;
        self.next_id += 1;
        self.keyframes.push(Keyframe {
            id,
            pose,
            created: frame_index,
            template,
            spectrum,
        });
        // Memory stays bounded: forget the oldest keyframes beyond the limit.
        let max = config.max_stored.max(2) as usize;
        if self.keyframes.len() > max {
            let excess = self.keyframes.len() - max;
            self.keyframes.drain(..excess);
        }
        self.current = Some(self.keyframes.len() - 1);
        self.to_prev = Rigid2::IDENTITY;
        self.since_loop_check = 0;
        id
    }
}
