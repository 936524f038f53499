//! The hand-speed guard: how fast the operator may move the scanner before the image smears
//! (thesis section 5.6, Eq. 22: `T_max = delta / v`, so `v_max = delta / T` for exposure `T`, with
//! `delta` = 1 px for Bayer cameras and 0.5 px for gray ones) and before the trackers lose their
//! points (the motion they must absorb per frame, or with motion prediction its change from one
//! frame to the next, has to stay inside the search radius).

use crate::geometry::Rigid2;
use crate::imaging::PixelFormat;

/// Fraction of a limit from which the console warns.
pub const WARN_FRACTION: f64 = 0.7;

/// Blur allowed during one exposure, pixels: 1 for Bayer (the colour sites are a pixel apart),
/// 0.5 for gray and already-demosaiced formats (thesis Eq. 22).
pub fn blur_delta_px(format: PixelFormat) -> f64 {
    match format {
        PixelFormat::Bayer8(_) => 1.0,
        _ => 0.5,
    }
}

/// Largest safe speed in pixels per second for `exposure_s` (Eq. 22).
pub fn max_speed_px_s(format: PixelFormat, exposure_s: f64) -> Option<f64> {
    (exposure_s.is_finite() && exposure_s > 0.0).then(|| blur_delta_px(format) / exposure_s)
}

/// Which limit the operator is close to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpeedWarning {
    /// Within limits.
    None,
    /// Moving faster than `WARN_FRACTION` of the exposure limit.
    Blur,
    /// The per-frame motion (or its change, with prediction) nears the tracker search radius.
    SearchWindow,
}

/// The guard's reading for one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedReading {
    /// Hand speed, pixels per second.
    pub speed_px_s: f64,
    /// Eq. 22 limit, pixels per second (None when the exposure is unknown).
    pub max_px_s: Option<f64>,
    /// The motion the trackers had to find this frame, pixels (prediction error when predicting).
    pub search_demand_px: f64,
    pub search_radius_px: f64,
    pub warning: SpeedWarning,
}

impl SpeedReading {
    pub fn speed_mm_s(&self, px_per_mm: f64) -> f64 {
        self.speed_px_s / px_per_mm
    }

    pub fn max_mm_s(&self, px_per_mm: f64) -> Option<f64> {
        self.max_px_s.map(|v| v / px_per_mm)
    }

    /// Speed as a fraction of the Eq. 22 limit.
    pub fn blur_fraction(&self) -> Option<f64> {
        self.max_px_s.map(|m| self.speed_px_s / m)
    }

    pub fn search_fraction(&self) -> f64 {
        self.search_demand_px / self.search_radius_px.max(1e-9)
    }
}

/// Keeps the previous motion (for the prediction error) and turns motions into readings.
#[derive(Debug, Clone)]
pub struct SpeedGuard {
    pub format: PixelFormat,
    pub search_radius_px: f64,
    pub predict_motion: bool,
    previous: Option<Rigid2>,
}

impl SpeedGuard {
    pub fn new(format: PixelFormat, search_radius_px: f64, predict_motion: bool) -> Self {
        SpeedGuard {
            format,
            search_radius_px,
            predict_motion,
            previous: None,
        }
    }

    /// Forgets the previous motion (after a reset or a lost track).
    pub fn reset(&mut self) {
        self.previous = None;
    }

    /// Reading for a frame whose motion (points of the previous frame to this one) is `motion`,
    /// at `fps` frames per second and exposure `exposure_s`. The motion of the frame centre is
    /// what the hand does; a tracker at the frame edge also sees the rotation, which the
    /// demand accounts for with the half-diagonal `radius_px`.
    pub fn update(
        &mut self,
        motion: Rigid2,
        radius_px: f64,
        fps: f64,
        exposure_s: f64,
    ) -> SpeedReading {
        let speed_px_s = motion.t.norm() * fps.max(0.0);
        let reference = if self.predict_motion {
            self.previous.unwrap_or(Rigid2::IDENTITY)
        } else {
            Rigid2::IDENTITY
        };
        let dt = motion.t - reference.t;
        let dtheta = crate::geometry::wrap_angle(motion.theta - reference.theta);
        let search_demand_px = dt.norm() + dtheta.abs() * radius_px;
        self.previous = Some(motion);
        let max_px_s = max_speed_px_s(self.format, exposure_s);
        let warning = if search_demand_px >= WARN_FRACTION * self.search_radius_px {
            SpeedWarning::SearchWindow
        } else if max_px_s.is_some_and(|m| speed_px_s >= WARN_FRACTION * m) {
            SpeedWarning::Blur
        } else {
            SpeedWarning::None
        };
        SpeedReading {
            speed_px_s,
            max_px_s,
            search_demand_px,
            search_radius_px: self.search_radius_px,
            warning,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imaging::BayerPattern;

    #[test]
    fn eq22_limits() {
        let bayer = PixelFormat::Bayer8(BayerPattern::Rggb);
        // 8 ms exposure, 1 px for Bayer: 125 px/s, at 18 px/mm about 6.94 mm/s.
        let v = max_speed_px_s(bayer, 0.008).unwrap();
        assert!((v - 125.0).abs() < 1e-9);
        assert!((v / 18.0 - 6.944).abs() < 1e-3);
        // Gray halves the allowed blur.
        assert!((max_speed_px_s(PixelFormat::Gray8, 0.008).unwrap() - 62.5).abs() < 1e-9);
        assert!(max_speed_px_s(bayer, 0.0).is_none());
    }

    #[test]
    fn warnings_for_blur_and_search_window() {
        let bayer = PixelFormat::Bayer8(BayerPattern::Rggb);
        let mut g = SpeedGuard::new(bayer, 8.0, true);
        // 3 px/frame at 30 fps = 90 px/s; limit at 8 ms is 125 px/s; 90 >= 0.7*125 = 87.5.
        let r = g.update(Rigid2::new(0.0, 3.0, 0.0), 0.0, 30.0, 0.008);
        assert_eq!(r.warning, SpeedWarning::Blur);
        assert!((r.speed_px_s - 90.0).abs() < 1e-9);
        // Same motion again: predicted perfectly, demand 0; slower exposure: no warning.
        let r = g.update(Rigid2::new(0.0, 3.0, 0.0), 0.0, 30.0, 0.001);
        assert_eq!(r.search_demand_px, 0.0);
        assert_eq!(r.warning, SpeedWarning::None);
        // A jerk of 6 px against the prediction: 6 >= 0.7 * 8.
        let r = g.update(Rigid2::new(0.0, 9.0, 0.0), 0.0, 30.0, 0.001);
        assert!((r.search_demand_px - 6.0).abs() < 1e-9);
        assert_eq!(r.warning, SpeedWarning::SearchWindow);
        // Without prediction the whole motion must fit the window.
        let mut g = SpeedGuard::new(bayer, 8.0, false);
        let r = g.update(Rigid2::new(0.0, 0.0, 6.0), 0.0, 30.0, 0.001);
        assert_eq!(r.warning, SpeedWarning::SearchWindow);
    }
}
