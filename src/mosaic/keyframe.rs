//! The keyframe method: each frame is registered directly against the current keyframe (so error
//! accumulates only when the keyframe changes), keyframes switch by overlap, and old keyframes
//! that the camera comes back to are re-used, which closes loops live: the pose jumps back onto
//! the map laid down earlier instead of carrying the drift.

use super::config::KeyframeConfig;
use super::direct::{Aligner, Alignment, DirectConfig, KeyTemplate};
use super::pyramid::Pyramid;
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

/// A stored keyframe: its registration template and its pose.
#[derive(Debug, Clone)]
pub struct Keyframe {
    pub id: u32,
    pub pose: Pose,
    /// Frame index at which it was taken.
    pub created: u64,
    pub template: KeyTemplate,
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
    aligner: Aligner,
    next_id: u32,
    since_loop_check: u32,
    /// The pose last reported, for the still hold.
    held: Option<Pose>,
}

impl KeyframeTracker {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn keyframes(&self) -> &[Keyframe] {
        &self.keyframes
    }

    /// Forgets everything (a new scan).
    pub fn reset(&mut self) {
        self.keyframes.clear();
        self.current = None;
        self.to_prev = Rigid2::IDENTITY;
        self.velocity = None;
        self.since_loop_check = 0;
        self.held = None;
    }

    /// Continues after an interruption: the next frame becomes a keyframe at `pose` (stored
    /// keyframes stay, so returning to known ground closes the gap).
    pub fn restart(&mut self) {
        self.current = None;
        self.velocity = None;
        self.held = None;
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
    ) -> KeyframeStep {
        self.pyramid
            .build(gray, width, height, direct.levels as usize);
        let Some(cur) = self.current else {
            self.held = Some(pose);
            let id = self.take_keyframe(pose, frame_index, direct, config);
            return KeyframeStep {
                pose: Some(pose),
                alignment: None,
                motion: None,
                keyframe: id,
                new_keyframe: true,
                loop_correction: None,
            };
        };
        // Constant-velocity prediction over the gap.
        let mut predicted = self.to_prev;
        if let Some(v) = self.velocity {
            for _ in 0..gap.max(1) {
                predicted = v.compose(&predicted);
            }
        }
        let key = &self.keyframes[cur];
        let result = self
            .aligner
            .align(&key.template, &self.pyramid, predicted, direct);
        let ok = result.filter(|a| a.rms <= config.max_rms && a.inside >= config.min_inside);
        let Some(a) = ok else {
            // Lost: the pose stays; start again from this frame.
            self.velocity = None;
            self.held = None;
            let id = self.take_keyframe(pose, frame_index, direct, config);
            return KeyframeStep {
                pose: None,
                alignment: result,
                motion: None,
                keyframe: id,
                new_keyframe: true,
                loop_correction: None,
            };
        };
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
        let mut step = KeyframeStep {
            pose: Some(new_pose),
            alignment: Some(a),
            motion: Some(motion),
            keyframe: key_id,
            new_keyframe: false,
            loop_correction: None,
        };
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
            step.keyframe = self.take_keyframe(new_pose, frame_index, direct, config);
            step.new_keyframe = true;
        }
        step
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
        (a.rms <= config.max_rms && a.inside >= config.min_inside).then_some((idx, a))
    }

    fn take_keyframe(
        &mut self,
        pose: Pose,
        frame_index: u64,
        direct: &DirectConfig,
        config: &KeyframeConfig,
    ) -> u32 {
        let id = self.next_id;
        self.next_id += 1;
        let template = KeyTemplate::build(&self.pyramid, direct);
        self.keyframes.push(Keyframe {
            id,
            pose,
            created: frame_index,
            template,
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
