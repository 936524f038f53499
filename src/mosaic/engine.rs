//! The per-frame engine loop (thesis Fig. 4): update trackers, RANSAC, pose update (Eq. 21),
//! tracker resurrection, mosaic update; each frame yields a [`FrameReport`] with its registration
//! quality so that a misalignment is never silent.

use std::time::{Duration, Instant};

use nalgebra::Vector2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::canvas::Canvas;
use super::config::{EngineConfig, Method};
use super::corners::{Corner, CornerDetector};
use super::keyframe::KeyframeTracker;
use super::ransac::Ransac;
use super::tracker::{TrackLosses, TrackMatch, TrackerSet};
use super::EngineError;
use crate::geometry::{frame_centre, Pose, Rigid2};

/// Tracking state of one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TrackStatus {
    /// Motion estimated with a comfortable number of inliers.
    Ok,
    /// Motion estimated, but with few inliers: the operator should slow down or find texture.
    Weak,
    /// No motion estimate: pose unchanged, frame not pasted.
    Lost,
}

impl TrackStatus {
    pub fn is_tracked(self) -> bool {
        self != TrackStatus::Lost
    }

    /// The pose CSV's word: `ok` for any tracked frame, `lost` otherwise.
    pub fn csv_word(self) -> &'static str {
        if self.is_tracked() {
            "ok"
        } else {
            "lost"
        }
    }
}

/// Time spent in each stage of one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StageTimes {
    pub track: Duration,
    pub ransac: Duration,
    pub resurrect: Duration,
    pub paste: Duration,
}

impl StageTimes {
    pub fn total(&self) -> Duration {
        self.track + self.ransac + self.resurrect + self.paste
    }
}

/// What the engine did with one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameReport {
    /// Frames processed before this one.
    pub index: u64,
    pub status: TrackStatus,
    /// Camera pose after this frame.
    pub pose: Pose,
    /// Frame-to-frame motion (points of the previous frame to this one, centred coordinates).
    pub motion: Option<Rigid2>,
    /// Trackers searched in this frame.
    pub searched: u32,
    /// Trackers whose match passed the SSE threshold.
    pub matched: u32,
    /// RANSAC inliers.
    pub inliers: u32,
    /// RMS residual of the inliers to the fitted motion, pixels.
    pub residual_rms: f64,
    /// Mean and maximum of the matched trackers' per-pixel MSE.
    pub mse_mean: f32,
    pub mse_max: f32,
    /// Trackers dropped in the search.
    pub losses: TrackLosses,
    /// Trackers alive after this frame (including the resurrected ones).
    pub alive: u32,
    /// Trackers created in this frame.
    pub resurrected: u32,
    pub ransac_attempts: u32,
    /// Whether the frame was pasted into the mosaic.
    pub pasted: bool,
    /// Keyframe method: the keyframe registered against, whether this frame became one, and the
    /// pose correction when an older keyframe closed a loop.
    pub keyframe: Option<u32>,
    pub new_keyframe: bool,
    pub loop_correction: Option<f64>,
    /// Keyframe method: this frame found the map again after the track was lost (or doubtful);
    /// its pose comes from the relocalisation search.
    pub relocalised: bool,
    /// The registration's quality made the pose doubtful (see `relocalise.doubtful_rms`): the
    /// pose is reported, the frame is not pasted.
    pub doubtful: bool,
    /// Keyframes phase-correlated with this frame by the acquisition and relocalisation search.
    pub correlated: u32,
    pub times: StageTimes,
}

impl FrameReport {
    /// A report for a frame that was not processed (paused engine): pose held, nothing tracked.
    pub fn idle(index: u64, pose: Pose) -> Self {
        FrameReport {
            index,
            status: TrackStatus::Ok,
            pose,
            motion: None,
            searched: 0,
            matched: 0,
            inliers: 0,
            residual_rms: 0.0,
            mse_mean: 0.0,
            mse_max: 0.0,
            losses: TrackLosses::default(),
            alive: 0,
            resurrected: 0,
            ransac_attempts: 0,
            pasted: false,
            keyframe: None,
            new_keyframe: false,
            loop_correction: None,
            relocalised: false,
            doubtful: false,
            correlated: 0,
            times: StageTimes::default(),
        }
    }
}

/// The mosaicking engine's state between frames.
pub struct Engine {
    config: EngineConfig,
    width: u32,
    height: u32,
    trackers: TrackerSet,
    keyframes: KeyframeTracker,
    detector: CornerDetector,
    ransac: Ransac,
    rng: ChaCha8Rng,
    canvas: Canvas,
    pose: Pose,
    velocity: Rigid2,
    /// Whether `velocity` was measured (false right after the trackers were initialised).
    velocity_known: bool,
    frames: u64,
    tracked_since_paste: u32,
    // Per-frame scratch, reused.
    matches: Vec<TrackMatch>,
    from: Vec<Vector2<f64>>,
    to: Vec<Vector2<f64>>,
    survivors: Vec<(usize, Vector2<f64>)>,
    corners: Vec<Corner>,
    avoid: Vec<(f32, f32)>,
}

impl Engine {
    /// An engine for frames of `width` x `height`; validates the config.
    pub fn new(config: EngineConfig, width: u32, height: u32) -> Result<Self, EngineError> {
        config.validate().map_err(|message| EngineError::Config {
            origin: "engine config".into(),
            message,
        })?;
        // Checked before any buffer is sized from the frame (a camera mode or a file's header).
        let cap = crate::mosaic::canvas::MAX_FRAME_SIDE;
        if width > cap || height > cap {
            return Err(EngineError::FrameTooLarge { width, height, cap });
        }
        let t = &config.tracker;
        let min_side = 2 * (t.template_size + t.search_radius) + 8;
        if width < min_side || height < min_side {
            return Err(EngineError::FrameTooSmall {
                width,
                height,
                min_side,
            });
        }
        Ok(Engine {
            trackers: TrackerSet::new(
                t.template_size as usize,
                t.search_radius as usize,
                t.max_mse,
                t.subpixel,
            ),
            keyframes: KeyframeTracker::new(),
            detector: CornerDetector::new(config.corners.clone()),
            ransac: Ransac::new(config.ransac.clone()),
            rng: ChaCha8Rng::seed_from_u64(config.ransac.seed),
            canvas: Canvas::new(config.mosaic.tile_size),
            pose: Pose::ORIGIN,
            velocity: Rigid2::IDENTITY,
            velocity_known: false,
            frames: 0,
            tracked_since_paste: 0,
            matches: Vec::new(),
            from: Vec::new(),
            to: Vec::new(),
            survivors: Vec::new(),
            corners: Vec::new(),
            avoid: Vec::new(),
            config,
            width,
            height,
        })
    }

    pub fn config(&self) -> &EngineConfig {
        &self.config
    }

    pub fn frame_size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    pub fn pose(&self) -> Pose {
        self.pose
    }

    pub fn canvas(&self) -> &Canvas {
        &self.canvas
    }

    pub fn canvas_mut(&mut self) -> &mut Canvas {
        &mut self.canvas
    }

    pub fn frames_processed(&self) -> u64 {
        self.frames
    }

    /// Live tracker positions in the last frame.
    pub fn tracker_positions(&self) -> impl Iterator<Item = (i32, i32)> + '_ {
        self.trackers.trackers().iter().map(|t| (t.x, t.y))
    }

    /// Starts over: empty mosaic, pose at the origin, no trackers.
    pub fn reset(&mut self) {
        self.canvas.clear();
        self.trackers.clear();
        self.keyframes.reset();
        self.pose = Pose::ORIGIN;
        self.velocity = Rigid2::IDENTITY;
        self.velocity_known = false;
        self.frames = 0;
        self.rng = ChaCha8Rng::seed_from_u64(self.config.ransac.seed);
    }

    /// Continues an interrupted scan: the next frame is treated as a first frame (new trackers)
    /// placed at `pose`, pasting onto the existing mosaic. Used after a reconnect or recovery, where
    /// re-acquisition against the mosaic is the caller's job.
    pub fn resume_at(&mut self, pose: Pose) {
        self.trackers.clear();
        self.keyframes.restart();
        self.pose = pose;
        self.velocity = Rigid2::IDENTITY;
        self.velocity_known = false;
        self.frames = 0;
    }

    /// Processes one frame given as gray (for tracking) and packed RGB (for the mosaic), both
    /// `width` x `height`. `frame_gap` is how many camera frames passed since the previous
    /// processed one (1 normally; more after drops), so the motion prediction spans the gap.
    pub fn process(
        &mut self,
        gray: &[u8],
        rgb: &[u8],
        frame_gap: u32,
    ) -> Result<FrameReport, EngineError> {
        let (w, h) = (self.width as usize, self.height as usize);
        if gray.len() != w * h || rgb.len() != 3 * w * h {
            return Err(EngineError::BufferSize {
                expected_gray: w * h,
                expected_rgb: 3 * w * h,
                gray: gray.len(),
                rgb: rgb.len(),
            });
        }
        let mut report = FrameReport::idle(self.frames, self.pose);
        if self.config.method == Method::Keyframe {
            let t0 = Instant::now();
            let step = self.keyframes.step(
                gray,
                w,
                h,
                self.pose,
                self.frames,
                frame_gap,
                &self.config.direct,
                &self.config.keyframes,
                &self.config.relocalise,
            );
            report.times.track = t0.elapsed();
            report.keyframe = Some(step.keyframe);
            report.new_keyframe = step.new_keyframe;
            report.loop_correction = step.loop_correction;
            report.relocalised = step.relocalised;
            report.doubtful = step.doubtful;
            report.correlated = step.correlated;
            report.motion = step.motion;
            if let Some(a) = step.alignment {
                report.inliers = a.points;
                report.matched = a.points;
                report.residual_rms = a.rms as f64;
            }
            match step.pose {
                Some(p) => {
                    self.pose = p;
                    report.status = match step.alignment {
                        _ if step.doubtful => TrackStatus::Weak,
                        Some(a) if a.inside < 2.0 * self.config.keyframes.min_inside => {
                            TrackStatus::Weak
                        }
                        _ => TrackStatus::Ok,
                    };
                }
                None => report.status = TrackStatus::Lost,
            }
            report.pose = self.pose;
            let first = self.frames == 0;
            self.paste_if_tracked(rgb, first, &mut report);
            self.frames += 1;
            return Ok(report);
        }
        let c = frame_centre(self.width, self.height);
        let first = self.frames == 0 || self.trackers.is_empty();
        if first && self.frames > 0 {
            // No trackers survived the last frame: nothing to measure motion with.
            report.status = TrackStatus::Lost;
        }
        if !first {
            let t0 = Instant::now();
            // Constant-velocity prediction over the gap (the thesis searched around the old position).
            let mut predicted = Rigid2::IDENTITY;
            if self.config.tracker.predict_motion {
                for _ in 0..frame_gap.max(1) {
                    predicted = self.velocity.compose(&predicted);
                }
            }
            let (r, tvec) = (predicted.rotation(), predicted.t);
            report.searched = self.trackers.len() as u32;
            let radius = if self.velocity_known || !self.config.tracker.predict_motion {
                self.config.tracker.search_radius
            } else {
                self.config.tracker.acquire_radius
            } as usize;
            report.losses = self.trackers.track_within(
                gray,
                w,
                h,
                radius,
                |x, y| {
                    let p = r * Vector2::new(x - c.x, y - c.y) + tvec;
                    (p.x + c.x, p.y + c.y)
                },
                &mut self.matches,
            );
            report.matched = self.matches.len() as u32;
            if !self.matches.is_empty() {
                let sum: f32 = self.matches.iter().map(|m| m.mse).sum();
                report.mse_mean = sum / self.matches.len() as f32;
                report.mse_max = self.matches.iter().map(|m| m.mse).fold(0.0, f32::max);
            }
            let t1 = Instant::now();
            report.times.track = t1 - t0;
            self.from.clear();
            self.to.clear();
            for m in &self.matches {
                self.from.push(m.from - c);
                self.to.push(m.to - c);
            }
            let estimate = self.ransac.estimate(&self.from, &self.to, &mut self.rng);
            report.times.ransac = t1.elapsed();
            self.survivors.clear();
            match estimate {
                Some(res) => {
                    report.motion = Some(res.motion);
                    report.inliers = res.inliers as u32;
                    report.residual_rms = res.rms;
                    report.ransac_attempts = res.attempts;
                    self.pose = self.pose.compose_motion(&res.motion);
                    self.velocity = if frame_gap > 1 {
                        // Spread the motion over the gap for the next prediction (small-angle split).
                        let k = frame_gap as f64;
                        Rigid2::new(res.motion.theta / k, res.motion.t.x / k, res.motion.t.y / k)
                    } else {
                        res.motion
                    };
                    self.velocity_known = true;
                    for (m, &inlier) in self.matches.iter().zip(self.ransac.inlier_mask()) {
                        if inlier {
                            self.survivors.push((m.index, m.to));
                        }
                    }
                    let weak_below = 2 * self.config.ransac.min_inliers;
                    report.status = if report.inliers < weak_below {
                        TrackStatus::Weak
                    } else {
                        TrackStatus::Ok
                    };
                }
                None => {
                    report.status = TrackStatus::Lost;
                    self.velocity = Rigid2::IDENTITY;
                    self.velocity_known = false;
                }
            }
            // Outliers and failed trackers go; survivors get templates from this frame.
            self.trackers
                .retain_and_refresh(gray, w, h, &self.survivors);
        }
        let t2 = Instant::now();
        let tc = &self.config.tracker;
        if (self.trackers.len() as u32) < tc.resurrect_below.max(1) {
            self.trackers.positions_into(&mut self.avoid);
            let want = tc.max_trackers as usize - self.trackers.len().min(tc.max_trackers as usize);
            let margin = self.trackers.template_size() / 2 + 2;
            self.detector
                .detect(gray, w, h, margin, &self.avoid, want, &mut self.corners);
            for k in 0..self.corners.len() {
                let cn = self.corners[k];
                if self.trackers.add(gray, w, h, cn.x as i32, cn.y as i32) {
                    report.resurrected += 1;
                }
            }
        }
        report.times.resurrect = t2.elapsed();
        report.alive = self.trackers.len() as u32;
        report.pose = self.pose;
        self.paste_if_tracked(rgb, first, &mut report);
        self.frames += 1;
        Ok(report)
    }

    fn paste_if_tracked(&mut self, rgb: &[u8], first: bool, report: &mut FrameReport) {
        // A doubtful pose is reported but pasted nowhere: a misplaced frame would mark the mosaic.
        if report.status.is_tracked() && !report.doubtful {
            self.tracked_since_paste += 1;
            if self.tracked_since_paste >= self.config.mosaic.paste_every || first {
                let t3 = Instant::now();
                self.canvas.paste(
                    rgb,
                    self.width,
                    self.height,
                    self.pose,
                    self.config.mosaic.blend,
                    self.config.mosaic.feather_width,
                );
                report.pasted = true;
                self.tracked_since_paste = 0;
                report.times.paste = t3.elapsed();
            }
        }
    }
}
