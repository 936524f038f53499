//! The one scan step every front-end runs a camera frame through: the gap in sequence numbers
//! since the last frame (frames dropped before the step saw them), the size check, the imaging
//! pipeline, the engine, re-acquisition on the mosaic after a camera loss, the counters
//! (processed, lost, rejected, doubtful, missing), the pose log, and the sinks the converted
//! frame and its report go to ([`ScanSink`]: a session journal and its checkpoints, a recorder,
//! the preview snapshot, the refiner of `brushcam mosaic`).
//!
//! The console's engine thread ([`super::live`]), the script runner and `brushcam mosaic` differ
//! only in where frames come from and which sinks they give the step.

use crate::geometry::Pose;
use crate::imaging::{FlatField, Frame, FramePipeline};
use crate::mosaic::{Canvas, Engine, FrameReport, TrackStatus};
use crate::session::{reacquire, Reacquired};

use super::ScannerError;

/// The pose log: one row per processed frame, (camera sequence number, pose, status).
pub type PoseLog = Vec<(u64, Pose, TrackStatus)>;

/// What the step counted since the scan began.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ScanCounters {
    /// Frames the engine processed.
    pub processed: u64,
    /// Processed frames whose track was lost.
    pub lost: u64,
    /// Frames that could not be converted or that the engine refused (corrupt, wrong size).
    pub rejected: u64,
    /// Frames pasted into the mosaic at a pose the tracker doubted (`weak`).
    pub doubtful: u64,
    /// Frames whose sequence number skipped (dropped before the step saw them).
    pub missing: u64,
}

/// A converted frame as the sinks see it, with the engine's report when it was mosaicked.
pub struct Scanned<'a> {
    /// Camera sequence number.
    pub sequence: u64,
    pub width: u32,
    pub height: u32,
    /// Gray (tracking) and packed RGB (mosaic) planes of the converted frame.
    pub gray: &'a [u8],
    pub rgb: &'a [u8],
    /// `None`: converted only (mosaicking paused, or no scan running).
    pub report: Option<&'a FrameReport>,
    /// Frames since the previous one the step saw (1 normally).
    pub gap: u32,
}

/// Where a scanned frame goes after the engine: a session journal, a recorder, a preview. A sink
/// gets the engine too, for the tiles a checkpoint copies and what a preview draws.
pub trait ScanSink {
    fn scanned(&mut self, frame: &Scanned<'_>, engine: &mut Engine) -> Result<(), ScannerError>;
}

/// How the step dealt with a frame.
#[derive(Debug, Clone, PartialEq)]
pub enum StepOutcome {
    /// Not converted, or refused by the engine (counted as rejected); why.
    Rejected(String),
    /// Converted, not mosaicked (the sinks saw it without a report).
    Converted,
    /// Mosaicked.
    Processed(Box<FrameReport>),
}

/// The scan step: one engine and its pipeline, and the state between frames.
pub struct ScanStep {
    engine: Engine,
    pipeline: FramePipeline,
    state: StepState,
}

/// What the step keeps between frames, apart from the engine and the pipeline (so that a frame
/// converted by the step's own pipeline and one converted elsewhere go through the same code).
struct StepState {
    last_sequence: Option<u64>,
    last_pose: Pose,
    needs_reacquire: bool,
    reacquired: Option<Reacquired>,
    counters: ScanCounters,
    poses: PoseLog,
}

impl ScanStep {
    pub fn new(engine: Engine, pipeline: FramePipeline) -> Self {
        ScanStep {
            engine,
            pipeline,
            state: StepState {
                last_sequence: None,
                last_pose: Pose::default(),
                needs_reacquire: false,
                reacquired: None,
                counters: ScanCounters::default(),
                poses: Vec::new(),
            },
        }
    }

    /// The pipeline, for the step of the next engine (a reconnected rig keeps its gain map).
    pub fn into_pipeline(self) -> FramePipeline {
        self.pipeline
    }

    pub fn engine(&self) -> &Engine {
        &self.engine
    }

    pub fn engine_mut(&mut self) -> &mut Engine {
        &mut self.engine
    }

    pub fn canvas(&self) -> &Canvas {
        self.engine.canvas()
    }

    pub fn pipeline(&self) -> &FramePipeline {
        &self.pipeline
    }

    pub fn pipeline_mut(&mut self) -> &mut FramePipeline {
        &mut self.pipeline
    }

    /// A frame nobody needs converted (mosaicking paused, no preview due): only its sequence
    /// number is noted, so that the gap to the next frame and the missing count stay right.
    pub fn pass(&mut self, sequence: u64) {
        self.state.note_sequence(sequence);
    }

    /// Replaces the flat-field correction (None: no correction).
    pub fn set_flat_field(&mut self, flat: Option<FlatField>) {
        self.pipeline.set_flat_field(flat);
    }

    pub fn counters(&self) -> ScanCounters {
        self.state.counters
    }

    pub fn poses(&self) -> &PoseLog {
        &self.state.poses
    }

    /// Puts `poses` before the log (a recovered scan goes on).
    pub fn prepend_poses(&mut self, poses: PoseLog) {
        self.state.poses.splice(0..0, poses);
    }

    /// The pose of the last processed frame.
    pub fn last_pose(&self) -> Pose {
        self.state.last_pose
    }

    /// The last re-acquisition after a camera loss (`None`: none, or it failed).
    pub fn last_reacquisition(&self) -> Option<Reacquired> {
        self.state.reacquired
    }

    /// A new scan: empty mosaic, pose at the origin, pose log cleared (the counters go on: see
    /// [`ScanStep::reset_counters`]).
    pub fn reset(&mut self) {
        self.engine.reset();
        self.state.poses.clear();
        self.state.last_sequence = None;
        self.state.last_pose = Pose::default();
        self.state.needs_reacquire = false;
    }

    pub fn reset_counters(&mut self) {
        self.state.counters = ScanCounters::default();
    }

    /// Continues the mosaic from `pose` (a reconnect whose position is known).
    pub fn resume_at(&mut self, pose: Pose) {
        self.engine.resume_at(pose);
    }

    /// The camera was lost: the next mosaicked frame is first registered against the mosaic
    /// around the last pose, since the scanner may have moved meanwhile.
    pub fn camera_lost(&mut self) {
        self.state.needs_reacquire = true;
    }

    /// Runs one frame through the step. `mosaic`: hand it to the engine (else only convert it for
    /// the sinks). Errors are the sinks'; a frame the step cannot use is an outcome, not an error.
    pub fn process(
        &mut self,
        frame: &Frame,
        mosaic: bool,
        sinks: &mut [&mut dyn ScanSink],
    ) -> Result<StepOutcome, ScannerError> {
        let ScanStep {
            engine,
            pipeline,
            state,
        } = self;
        let gap = state.note_sequence(frame.sequence);
        if let Some(why) = state.wrong_size(engine, frame.sequence, frame.width, frame.height) {
            return Ok(StepOutcome::Rejected(why));
        }
        let converted = match pipeline.process(frame) {
            Ok(c) => c,
            Err(e) => return Ok(state.conversion_failed(frame.sequence, e.to_string())),
        };
        state.after_conversion(
            engine,
            frame.sequence,
            gap,
            converted.gray,
            converted.rgb,
            mosaic,
            sinks,
        )
    }

    /// [`ScanStep::process`] for a frame another stage converted (a pipeline on another thread
    /// with a copy of this step's [`FramePipeline`]): `converted` is its (gray, rgb) planes or
    /// why the conversion failed. The same frames give the same outcomes, counters and poses as
    /// [`ScanStep::process`]; a frame of the wrong size is rejected whatever `converted` says.
    pub fn process_converted(
        &mut self,
        sequence: u64,
        width: u32,
        height: u32,
        converted: Result<(&[u8], &[u8]), String>,
        mosaic: bool,
        sinks: &mut [&mut dyn ScanSink],
    ) -> Result<StepOutcome, ScannerError> {
        let ScanStep { engine, state, .. } = self;
        let gap = state.note_sequence(sequence);
        if let Some(why) = state.wrong_size(engine, sequence, width, height) {
            return Ok(StepOutcome::Rejected(why));
        }
        match converted {
            Ok((gray, rgb)) => {
                state.after_conversion(engine, sequence, gap, gray, rgb, mosaic, sinks)
            }
            Err(why) => Ok(state.conversion_failed(sequence, why)),
        }
    }
}

impl StepState {
    /// Counts the frames missing before `sequence`; the gap since the last frame.
    fn note_sequence(&mut self, sequence: u64) -> u64 {
        let gap = match self.last_sequence {
            Some(prev) if sequence > prev => sequence - prev,
            _ => 1,
        };
        if gap > 1 {
            self.counters.missing += gap - 1;
        }
        self.last_sequence = Some(sequence);
        gap
    }

    /// Why a frame of `width` x `height` is rejected, if it is not the engine's size.
    fn wrong_size(
        &mut self,
        engine: &Engine,
        sequence: u64,
        width: u32,
        height: u32,
    ) -> Option<String> {
        let (w, h) = engine.frame_size();
        if (width, height) == (w, h) {
            return None;
        }
        self.counters.rejected += 1;
        let why = format!("frame of {width}x{height} rejected: the engine runs at {w}x{h}");
        tracing::warn!(sequence, "{why}");
        Some(why)
    }

    fn conversion_failed(&mut self, sequence: u64, why: String) -> StepOutcome {
        self.counters.rejected += 1;
        tracing::warn!(sequence, "frame rejected: {why}");
        StepOutcome::Rejected(why)
    }

    /// Re-acquisition, the engine, the counters, the pose log and the sinks.
    #[allow(clippy::too_many_arguments)]
    fn after_conversion(
        &mut self,
        engine: &mut Engine,
        sequence: u64,
        mut gap: u64,
        gray: &[u8],
        rgb: &[u8],
        mosaic: bool,
        sinks: &mut [&mut dyn ScanSink],
    ) -> Result<StepOutcome, ScannerError> {
        let (w, h) = engine.frame_size();
        let mut report = None;
        if mosaic {
            if self.needs_reacquire {
                self.needs_reacquire = false;
                gap = 1;
                self.reacquired = reacquire_on(engine, self.last_pose, gray, rgb);
            }
            let r = match engine.process(gray, rgb, gap.min(u32::MAX as u64) as u32) {
                Ok(r) => r,
                Err(e) => {
                    self.counters.rejected += 1;
                    tracing::warn!(sequence, "engine refused frame: {e}");
                    return Ok(StepOutcome::Rejected(e.to_string()));
                }
            };
            self.counters.processed += 1;
            if r.status == TrackStatus::Lost {
                self.counters.lost += 1;
            }
            if r.pasted && r.status == TrackStatus::Weak {
                self.counters.doubtful += 1;
            }
            self.last_pose = r.pose;
            self.poses.push((sequence, r.pose, r.status));
            report = Some(r);
        }
        let scanned = Scanned {
            sequence,
            width: w,
            height: h,
            gray,
            rgb,
            report: report.as_ref(),
            gap: gap.min(u32::MAX as u64) as u32,
        };
        for sink in sinks.iter_mut() {
            sink.scanned(&scanned, engine)?;
        }
        Ok(match report {
            Some(r) => StepOutcome::Processed(Box::new(r)),
            None => StepOutcome::Converted,
        })
    }
}

/// Registers the first frame after a camera loss against the mosaic around `last_pose` and
/// continues from there (or from `last_pose` when that fails); the registration, if any.
fn reacquire_on(
    engine: &mut Engine,
    last_pose: Pose,
    gray: &[u8],
    rgb: &[u8],
) -> Option<Reacquired> {
    let (w, h) = engine.frame_size();
    let found = if engine.canvas().bounds().is_some() {
        reacquire(
            engine.canvas(),
            gray,
            rgb,
            w,
            h,
            last_pose,
            w.max(h) / 3,
            engine.config(),
        )
    } else {
        None
    };
    match found {
        Some(r) => {
            tracing::info!(
                "re-acquired on the mosaic at ({:.1}, {:.1}, {:.2} deg) (shift {:?}, {} inliers)",
                r.pose.x,
                r.pose.y,
                r.pose.theta.to_degrees(),
                r.shift,
                r.inliers
            );
            engine.resume_at(r.pose);
        }
        None => {
            tracing::warn!("could not re-acquire against the mosaic; resuming at the last pose");
            engine.resume_at(last_pose);
        }
    }
    found
}

/// A sink from a closure (a refiner, a recorder).
pub struct FnSink<F>(pub F);

impl<F> ScanSink for FnSink<F>
where
    F: FnMut(&Scanned<'_>, &mut Engine) -> Result<(), ScannerError>,
{
    fn scanned(&mut self, frame: &Scanned<'_>, engine: &mut Engine) -> Result<(), ScannerError> {
        (self.0)(frame, engine)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imaging::DemosaicMethod;
    use crate::mosaic::EngineConfig;
    use crate::scanner::test_frames;

    fn step() -> ScanStep {
        let engine = Engine::new(EngineConfig::default(), 160, 120).unwrap();
        ScanStep::new(engine, FramePipeline::new(DemosaicMethod::Bilinear, None))
    }

    /// Remembers what the sinks were handed.
    #[derive(Default)]
    struct Seen {
        sequences: Vec<(u64, bool)>,
    }

    impl ScanSink for Seen {
        fn scanned(&mut self, f: &Scanned<'_>, _: &mut Engine) -> Result<(), ScannerError> {
            assert_eq!(f.rgb.len(), 3 * f.gray.len());
            self.sequences.push((f.sequence, f.report.is_some()));
            Ok(())
        }
    }

    #[test]
    fn gaps_rejections_counters_pose_log_and_sinks() {
        let mut s = step();
        let mut seen = Seen::default();
        let frames = test_frames(12, 1);
        let mut wrong = frames[3].clone();
        wrong.width = 100;
        let mut corrupt = frames[4].clone();
        corrupt.data.truncate(10);
        // 0 converted only; 1, 2 mosaicked; 3 wrong size; 4 corrupt; 5 mosaicked; 6-8 never
        // arrive (dropped upstream); 9 mosaicked.
        let plan: Vec<(Frame, bool)> = vec![
            (frames[0].clone(), false),
            (frames[1].clone(), true),
            (frames[2].clone(), true),
            (wrong, true),
            (corrupt, true),
            (frames[5].clone(), true),
            (frames[9].clone(), true),
        ];
        let mut outcomes = Vec::new();
        for (f, mosaic) in &plan {
            outcomes.push(s.process(f, *mosaic, &mut [&mut seen]).unwrap());
        }
        assert_eq!(outcomes[0], StepOutcome::Converted);
        assert!(matches!(&outcomes[3], StepOutcome::Rejected(w) if w.contains("100x120")));
        assert!(matches!(outcomes[4], StepOutcome::Rejected(_)));
        assert!(matches!(outcomes[6], StepOutcome::Processed(_)));
        let c = s.counters();
        assert_eq!(
            (c.processed, c.rejected, c.missing, c.lost),
            (4, 2, 3, 0),
            "{c:?}"
        );
        let logged: Vec<u64> = s.poses().iter().map(|p| p.0).collect();
        assert_eq!(logged, [1, 2, 5, 9]);
        // Sinks see every converted frame, with a report only when mosaicked.
        assert_eq!(
            seen.sequences,
            [(0, false), (1, true), (2, true), (5, true), (9, true)]
        );
        // The window moves 1 px a frame: frame 9 is 8 px right of frame 1 (the first mosaicked);
        // measured 7.999996.
        let last = s.last_pose();
        assert!(
            (last.x - 8.0).abs() < 0.05 && last.y.abs() < 0.5,
            "{last:?}"
        );
    }

    #[test]
    fn reacquires_on_the_mosaic_after_a_camera_loss() {
        let mut s = step();
        let frames = test_frames(60, 3);
        for f in &frames[..20] {
            s.process(f, true, &mut []).unwrap();
        }
        assert!(s.last_reacquisition().is_none());
        // The camera is away while the scanner moves on 8 frames (24 px); the first frame back
        // is registered against the mosaic, not predicted from the motion before the loss.
        s.camera_lost();
        let back = &frames[28];
        let outcome = s.process(back, true, &mut []).unwrap();
        let StepOutcome::Processed(report) = outcome else {
            panic!("{outcome:?}");
        };
        let r = s.last_reacquisition().expect("re-acquired");
        assert!(r.inliers > 0, "{r:?}");
        // Frame 28 is 84 px right of frame 0 (measured 84.00001, the coarse search found the
        // 27 px shift from the last pose, 378 inliers).
        assert!(
            (report.pose.x - 84.0).abs() < 0.05 && report.pose.y.abs() < 0.05,
            "{:?}",
            report.pose
        );
        // A reset starts over without a pending re-acquisition.
        s.camera_lost();
        s.reset();
        s.process(&frames[0], true, &mut []).unwrap();
        assert_eq!(s.poses().len(), 1);
    }
}
