//! Engine parameters: every threshold and size the engine uses, with documented defaults, loadable
//! from a TOML file (`configs/engine.toml`) and validated with errors that name the file and key.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::EngineError;

/// All engine parameters. Field docs give units and defaults; `configs/engine.toml` mirrors them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EngineConfig {
    /// How motion is measured: `keyframe` (direct registration against keyframes, the default) or
    /// `thesis` (the thesis' point trackers and RANSAC, frame to frame).
    pub method: Method,
    pub keyframes: KeyframeConfig,
    pub relocalise: RelocaliseConfig,
    pub direct: super::direct::DirectConfig,
    pub corners: CornerConfig,
    pub tracker: TrackerConfig,
    pub ransac: RansacConfig,
    pub mosaic: MosaicConfig,
}

/// The motion-measuring method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Thesis section 4: point trackers, RANSAC, Umeyama, frame-to-frame composition.
    Thesis,
    /// Direct coarse-to-fine registration against keyframes, with loop closure.
    Keyframe,
}

/// Keyframe management and loop closure of the `keyframe` method.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KeyframeConfig {
    /// A new keyframe is taken when less than this fraction of the current keyframe's points
    /// still lands inside the frame.
    pub min_overlap: f32,
    /// A registration whose RMS residual exceeds this (gray levels) has failed.
    pub max_rms: f32,
    /// A registration with fewer than this fraction of points inside has failed.
    pub min_inside: f32,
    /// Loop closure: look for an older keyframe overlapping the frame every this many frames
    /// (0 disables loop closure).
    pub loop_every: u32,
    /// Only keyframes at least this many frames old are loop-closure candidates.
    pub loop_min_age: u32,
    /// An old keyframe is used when its predicted overlap is at least this.
    pub loop_overlap: f32,
    /// Keyframes kept for loop closure at most (the oldest beyond this are forgotten).
    pub max_stored: u32,
    /// Still hold: a measured pose that moves no frame corner by more than this (pixels) from
    /// the pose last reported is taken as registration noise and the reported pose is held
    /// (0 disables). Every frame is registered against the keyframe, not the previous frame, so
    /// holding accumulates nothing: a slow creep shows up once it passes the threshold, and the
    /// mosaic stays still while the hand does.
    pub still_threshold: f64,
    /// A new keyframe is also registered against up to this many older keyframes (at least
    /// `loop_min_age` frames old) that it overlaps, and its pose is the point-weighted mean of
    /// all its registrations (0: only the current keyframe's).
    pub cross_links: u32,
    /// Least overlap of such an older keyframe with the new one.
    pub cross_overlap: f32,
}

impl Default for KeyframeConfig {
    fn default() -> Self {
        KeyframeConfig {
            min_overlap: 0.5,
            max_rms: 20.0,
            min_inside: 0.25,
            loop_every: 5,
            loop_min_age: 60,
            loop_overlap: 0.6,
            max_stored: 400,
            still_threshold: 0.02,
            cross_links: 0,
            cross_overlap: 0.15,
        }
    }
}

/// Acquisition and relocalisation of the `keyframe` method (see [`super::relocalise`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RelocaliseConfig {
    /// When the motion prediction is unknown (start from standstill, after a loss) or the
    /// registration from it fails, retry from the phase-correlation peaks of the keyframe's and
    /// the frame's thumbnails before declaring the track lost.
    pub acquire: bool,
    /// While lost, search stored keyframes for the frame (false: stay lost until a reset).
    pub enabled: bool,
    /// Keyframes nearest the last good pose tried on every lost frame.
    pub near: u32,
    /// Further keyframes tried per lost frame, in turn over all stored ones: a full search of
    /// `n` keyframes spans `ceil(n / per_frame)` frames.
    pub per_frame: u32,
    /// Fine registrations per lost frame at most (the strongest phase-correlation peaks).
    pub confirm: u32,
    /// A phase-correlation peak weaker than this is no candidate (1 = identical thumbnails).
    pub min_peak: f32,
    /// A relocalisation is accepted only when the fine registration's RMS residual is at most
    /// this (gray levels; stricter than `keyframes.max_rms`, so a wrong match is not accepted)...
    pub max_rms: f32,
    /// ...and at least this fraction of the keyframe's points lands in the frame.
    pub min_inside: f32,
    /// A tracked frame whose registration residual exceeds this (gray levels) is doubtful: not
    /// pasted, no keyframe taken from it, and looked for in the map as a lost frame is.
    pub doubtful_rms: f32,
    /// A registration whose photometric gain is below this, or above its inverse, does not hold
    /// (0: any gain): the view is far darker than the keyframe, as when the scanner is lifted.
    pub min_gain: f32,
}

impl Default for RelocaliseConfig {
    fn default() -> Self {
        RelocaliseConfig {
            acquire: true,
            enabled: true,
            near: 4,
            per_frame: 12,
            confirm: 2,
            min_peak: 0.03,
            max_rms: 14.0,
            min_inside: 0.3,
            doubtful_rms: 16.0,
            min_gain: 0.3,
        }
    }
}

/// Shi-Tomasi corner detection (thesis Eq. 4-9), used when trackers are resurrected.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CornerConfig {
    /// Corner measure: `shi_tomasi` (smaller eigenvalue, the thesis' choice) or `harris` (Eq. 11).
    pub measure: CornerMeasure,
    /// Standard deviation of the Gaussian window `w` in pixels (Eq. 7 uses 1).
    pub window_sigma: f32,
    /// Corners weaker than this fraction of the strongest corner in the frame are dropped.
    pub quality: f32,
    /// Minimum distance between accepted corners, and between a new corner and a live tracker, pixels.
    pub min_distance: f32,
    /// Harris' k (Eq. 11).
    pub harris_k: f32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CornerMeasure {
    ShiTomasi,
    Harris,
}

/// Point trackers (thesis Eq. 1-3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackerConfig {
    /// Template side in pixels; odd.
    pub template_size: u32,
    /// Exhaustive search covers +-radius pixels around the predicted position.
    pub search_radius: u32,
    /// Search radius while no motion prediction exists (the first frame after the trackers are
    /// initialised), so that a scan that starts in motion is acquired.
    pub acquire_radius: u32,
    /// A tracker whose best match has a mean squared error per template pixel above this
    /// (gray levels squared) has failed and is removed.
    pub max_mse: f32,
    /// Predict each search window from the previous frame's motion (constant velocity).
    pub predict_motion: bool,
    /// Subpixel refinement of the SSE minimum: `inverse_sse` (the thesis' Eq. 2-3), `parabola`,
    /// or `integer`.
    pub subpixel: super::tracker::Subpixel,
    /// Trackers are resurrected when fewer than this many are alive.
    pub resurrect_below: u32,
    /// Resurrection fills the tracker set up to this many trackers.
    pub max_trackers: u32,
}

/// RANSAC over tracker pairs (thesis section 4.4, steps 1-5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RansacConfig {
    /// A pair within this distance (pixels) of the candidate motion is an inlier.
    pub inlier_threshold: f64,
    /// A consensus set of at least this many pairs is accepted at once (step 3).
    pub accept_inliers: u32,
    /// Random 2-point samples drawn before taking the best consensus set (step 5).
    pub max_attempts: u32,
    /// Fewer inliers than this and the track is lost.
    pub min_inliers: u32,
    /// Seed of the sample generator, so runs are reproducible.
    pub seed: u64,
}

/// Rough mosaicking.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MosaicConfig {
    /// `overwrite` pastes each frame over the mosaic without blending (the thesis' choice, it shows
    /// alignment errors); `feather` blends towards the frame's border.
    pub blend: BlendMode,
    /// Width of the feathering ramp at the frame border, pixels.
    pub feather_width: u32,
    /// Canvas tile side, pixels; memory follows covered tiles.
    pub tile_size: u32,
    /// Paste every frame whose track is ok (1) or every n-th one.
    pub paste_every: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BlendMode {
    Overwrite,
    Feather,
}

impl Default for CornerConfig {
    fn default() -> Self {
        CornerConfig {
            measure: CornerMeasure::ShiTomasi,
            window_sigma: 1.0,
            quality: 0.01,
            min_distance: 24.0,
            harris_k: 0.04,
        }
    }
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            template_size: 15,
            search_radius: 8,
            acquire_radius: 24,
            max_mse: 600.0,
            predict_motion: true,
            subpixel: super::tracker::Subpixel::InverseSse,
            resurrect_below: 50,
            max_trackers: 100,
        }
    }
}

impl Default for RansacConfig {
    fn default() -> Self {
        RansacConfig {
            inlier_threshold: 1.0,
            accept_inliers: 40,
            max_attempts: 100,
            min_inliers: 6,
            seed: 0x6272_7573_6863_616d,
        }
    }
}

impl Default for MosaicConfig {
    fn default() -> Self {
        MosaicConfig {
            blend: BlendMode::Overwrite,
            feather_width: 32,
            tile_size: 256,
            paste_every: 1,
        }
    }
}

impl Default for EngineConfig {
    fn default() -> Self {
        EngineConfig {
            method: Method::Keyframe,
            keyframes: KeyframeConfig::default(),
            relocalise: RelocaliseConfig::default(),
            direct: super::direct::DirectConfig::default(),
            corners: CornerConfig::default(),
            tracker: TrackerConfig::default(),
            ransac: RansacConfig::default(),
            mosaic: MosaicConfig::default(),
        }
    }
}

impl EngineConfig {
    /// The thesis' method as published, selectable as `--preset thesis` (and shipped as
    /// `configs/engine-thesis.toml`), so that its results can be reproduced and compared: point
    /// trackers and RANSAC frame to frame, each search window "established around the previous
    /// known position of the point" (section 4.1), with no motion prediction.
    ///
    /// Without a prediction every frame is searched the way the engine searches when no
    /// prediction exists yet, at `acquire_radius`: the window must hold a whole frame's motion,
    /// not only the error of a prediction, so the preset's speed limit is that radius in pixels
    /// per frame.
    pub fn thesis() -> Self {
        let tracker = TrackerConfig::default();
        EngineConfig {
            method: Method::Thesis,
            tracker: TrackerConfig {
                predict_motion: false,
                search_radius: tracker.acquire_radius,
                ..tracker
            },
            ..EngineConfig::default()
        }
    }

    /// A named preset: `default` (keyframe method) or `thesis`.
    pub fn preset(name: &str) -> Result<Self, EngineError> {
        match name {
            "default" | "keyframe" => Ok(EngineConfig::default()),
            "thesis" => Ok(EngineConfig::thesis()),
            other => Err(EngineError::Config {
                origin: "--preset".into(),
                message: format!("unknown preset `{other}` (expected default or thesis)"),
            }),
        }
    }

    /// Parses and validates a TOML engine config; `origin` names the source in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, EngineError> {
        let config: EngineConfig = toml::from_str(text).map_err(|e| EngineError::Config {
            origin: origin.to_string(),
            message: describe_toml_error(text, &e),
        })?;
        config.validate().map_err(|message| EngineError::Config {
            origin: origin.to_string(),
            message,
        })?;
        Ok(config)
    }

    /// Loads and validates a TOML engine config file.
    pub fn load(path: &Path) -> Result<Self, EngineError> {
        let text = std::fs::read_to_string(path).map_err(|e| EngineError::Config {
            origin: path.display().to_string(),
            message: format!("cannot read: {e}"),
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Checks ranges and relations between parameters; the message names the key.
    pub fn validate(&self) -> Result<(), String> {
        let t = &self.tracker;
        let c = &self.corners;
        let r = &self.ransac;
        let m = &self.mosaic;
        let k = &self.keyframes;
        let d = &self.direct;
        let check = |ok: bool, msg: String| if ok { Ok(()) } else { Err(msg) };
        check(
            t.template_size % 2 == 1 && (3..=63).contains(&t.template_size),
            format!(
                "tracker.template_size = {} must be odd and within 3..=63",
                t.template_size
            ),
        )?;
        check(
            (1..=64).contains(&t.search_radius),
            format!(
                "tracker.search_radius = {} must be within 1..=64",
                t.search_radius
            ),
        )?;
        check(
            t.acquire_radius >= t.search_radius && t.acquire_radius <= 100,
            format!(
                "tracker.acquire_radius = {} must be within tracker.search_radius ({})..=100",
                t.acquire_radius, t.search_radius
            ),
        )?;
        check(
            t.max_mse.is_finite() && t.max_mse > 0.0,
            format!("tracker.max_mse = {} must be positive", t.max_mse),
        )?;
        check(
            (1..=2000).contains(&t.max_trackers),
            format!(
                "tracker.max_trackers = {} must be within 1..=2000",
                t.max_trackers
            ),
        )?;
        check(
            t.resurrect_below <= t.max_trackers,
            format!(
                "tracker.resurrect_below = {} must not exceed tracker.max_trackers = {}",
                t.resurrect_below, t.max_trackers
            ),
        )?;
        check(
            c.window_sigma.is_finite() && (0.3..=5.0).contains(&c.window_sigma),
            format!(
                "corners.window_sigma = {} must be within 0.3..=5",
                c.window_sigma
            ),
        )?;
        check(
            c.quality.is_finite() && c.quality > 0.0 && c.quality < 1.0,
            format!("corners.quality = {} must be within (0, 1)", c.quality),
        )?;
        check(
            c.min_distance.is_finite() && c.min_distance >= 1.0,
            format!("corners.min_distance = {} must be >= 1", c.min_distance),
        )?;
        check(
            r.inlier_threshold.is_finite() && r.inlier_threshold > 0.0,
            format!(
                "ransac.inlier_threshold = {} must be positive",
                r.inlier_threshold
            ),
        )?;
        check(
            r.min_inliers >= 2,
            format!(
                "ransac.min_inliers = {} must be at least 2 (a rigid motion needs two pairs)",
                r.min_inliers
            ),
        )?;
        check(
            r.max_attempts >= 1,
            "ransac.max_attempts must be at least 1".to_string(),
        )?;
        check(
            r.accept_inliers >= r.min_inliers,
            format!(
                "ransac.accept_inliers = {} must be >= ransac.min_inliers = {}",
                r.accept_inliers, r.min_inliers
            ),
        )?;
        check(
            (0.05..=0.99).contains(&k.min_overlap),
            format!(
                "keyframes.min_overlap = {} must be within 0.05..=0.99",
                k.min_overlap
            ),
        )?;
        check(
            k.max_rms.is_finite() && k.max_rms > 0.0,
            format!("keyframes.max_rms = {} must be positive", k.max_rms),
        )?;
        check(
            (0.01..=1.0).contains(&k.min_inside),
            format!(
                "keyframes.min_inside = {} must be within 0.01..=1",
                k.min_inside
            ),
        )?;
        check(
            (0.05..=1.0).contains(&k.loop_overlap),
            format!(
                "keyframes.loop_overlap = {} must be within 0.05..=1",
                k.loop_overlap
            ),
        )?;
        check(
            k.cross_links <= 64 && (0.05..=1.0).contains(&k.cross_overlap),
            format!(
                "keyframes.cross_links = {} must be at most 64 and keyframes.cross_overlap = {} within 0.05..=1",
                k.cross_links, k.cross_overlap
            ),
        )?;
        check(
            k.still_threshold.is_finite() && (0.0..=1.0).contains(&k.still_threshold),
            format!(
                "keyframes.still_threshold = {} must be within 0..=1 pixel",
                k.still_threshold
            ),
        )?;
        let rl = &self.relocalise;
        check(
            rl.per_frame <= 1000 && rl.near <= 100 && (1..=16).contains(&rl.confirm),
            format!(
                "relocalise.near = {}, per_frame = {} and confirm = {} must be within 0..=100, 0..=1000 and 1..=16",
                rl.near, rl.per_frame, rl.confirm
            ),
        )?;
        check(
            rl.min_peak.is_finite() && (0.0..1.0).contains(&rl.min_peak),
            format!("relocalise.min_peak = {} must be within 0..1", rl.min_peak),
        )?;
        check(
            rl.max_rms.is_finite()
                && rl.max_rms > 0.0
                && rl.doubtful_rms.is_finite()
                && rl.doubtful_rms > 0.0,
            format!(
                "relocalise.max_rms = {} and relocalise.doubtful_rms = {} must be positive",
                rl.max_rms, rl.doubtful_rms
            ),
        )?;
        check(
            (0.0..1.0).contains(&rl.min_gain),
            format!("relocalise.min_gain = {} must be within 0..1", rl.min_gain),
        )?;
        check(
            (0.01..=1.0).contains(&rl.min_inside),
            format!(
                "relocalise.min_inside = {} must be within 0.01..=1",
                rl.min_inside
            ),
        )?;
        check(
            (1..=8).contains(&d.levels),
            format!("direct.levels = {} must be within 1..=8", d.levels),
        )?;
        check(
            (1..=64).contains(&d.cell),
            format!("direct.cell = {} must be within 1..=64", d.cell),
        )?;
        check(
            d.coarse_points >= 100,
            format!(
                "direct.coarse_points = {} must be at least 100",
                d.coarse_points
            ),
        )?;
        check(
            d.epsilon.is_finite()
                && d.epsilon > 0.0
                && d.coarse_epsilon.is_finite()
                && d.coarse_epsilon > 0.0,
            format!(
                "direct.epsilon = {} and direct.coarse_epsilon = {} must be positive",
                d.epsilon, d.coarse_epsilon
            ),
        )?;
        check(
            d.iterations >= 1 && d.iterations <= 100,
            format!(
                "direct.iterations = {} must be within 1..=100",
                d.iterations
            ),
        )?;
        check(
            d.huber.is_finite()
                && d.huber > 0.0
                && d.min_gradient2.is_finite()
                && d.min_gradient2 >= 0.0,
            "direct.huber must be positive and direct.min_gradient2 non-negative".to_string(),
        )?;
        check(
            m.tile_size.is_power_of_two() && (16..=4096).contains(&m.tile_size),
            format!(
                "mosaic.tile_size = {} must be a power of two within 16..=4096",
                m.tile_size
            ),
        )?;
        check(
            m.paste_every >= 1,
            "mosaic.paste_every must be at least 1".to_string(),
        )?;
        Ok(())
    }
}

/// A TOML error with its line and column, so the operator can find the bad key.
pub(crate) fn describe_toml_error(text: &str, e: &toml::de::Error) -> String {
    match e.span() {
        Some(span) => {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let col = before
                .rfind('\n')
                .map_or(before.len(), |i| before.len() - i - 1)
                + 1;
            format!("line {line}, column {col}: {}", e.message())
        }
        None => e.message().to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_config_matches_defaults() {
        let text = include_str!("../../configs/engine.toml");
        let cfg = EngineConfig::from_toml_str(text, "configs/engine.toml").unwrap();
        assert_eq!(cfg, EngineConfig::default());
    }

    #[test]
    fn shipped_thesis_config_is_the_thesis_preset() {
        let text = include_str!("../../configs/engine-thesis.toml");
        let cfg = EngineConfig::from_toml_str(text, "configs/engine-thesis.toml").unwrap();
        assert_eq!(cfg, EngineConfig::thesis());
        assert_eq!(EngineConfig::preset("thesis").unwrap(), cfg);
    }

    #[test]
    fn the_thesis_preset_searches_around_the_previous_position() {
        let t = EngineConfig::thesis();
        assert_eq!(t.method, Method::Thesis);
        assert!(!t.tracker.predict_motion, "the thesis predicted no motion");
        // Every frame gets the window of a frame without a prediction.
        assert_eq!(
            t.tracker.search_radius,
            TrackerConfig::default().acquire_radius
        );
        t.validate().unwrap();
        // Nothing else differs from the defaults.
        let mut back = t.clone();
        back.method = Method::Keyframe;
        back.tracker = TrackerConfig::default();
        assert_eq!(back, EngineConfig::default());
    }

    #[test]
    fn unknown_key_names_line() {
        let err =
            EngineConfig::from_toml_str("[tracker]\ntemplate_size = 11\nbogus = 3\n", "x.toml")
                .unwrap_err()
                .to_string();
        assert!(
            err.contains("x.toml") && err.contains("line 3") && err.contains("bogus"),
            "{err}"
        );
    }

    #[test]
    fn wrong_type_and_range_rejected() {
        let err = EngineConfig::from_toml_str("[tracker]\ntemplate_size = \"big\"\n", "x.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("line 2"), "{err}");
        let err = EngineConfig::from_toml_str("[tracker]\ntemplate_size = 10\n", "x.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("template_size = 10 must be odd"), "{err}");
        let err = EngineConfig::from_toml_str("[ransac]\nmin_inliers = 1\n", "x.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("min_inliers"), "{err}");
    }
}
