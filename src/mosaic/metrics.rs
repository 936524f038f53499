//! Accuracy of an estimated pose track against the truth: the figures of the thesis' experiments
//! (position error, loop-closing error, stationary drift, lost frames, frame-corner error).

use crate::geometry::{wrap_angle, Pose};

use super::engine::TrackStatus;

/// Accuracy figures of one run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackMetrics {
    pub frames: usize,
    pub lost: usize,
    /// Index of the first lost frame, if any.
    pub first_lost: Option<usize>,
    /// RMS of the frame-centre position error over all frames, pixels.
    pub position_rmse: f64,
    /// Largest frame-centre position error, pixels.
    pub position_max: f64,
    /// Largest error of any frame corner (rotation errors show here), pixels.
    pub corner_max: f64,
    /// RMS rotation error, degrees.
    pub rotation_rmse_deg: f64,
    /// Position error of the last frame (for a closed loop: the loop-closing error), pixels.
    pub final_error: f64,
    /// Largest distance of any estimated position from the first one (stationary drift), pixels.
    pub drift: f64,
}

/// Compares `estimate` with `truth` (both frame 0 = origin) for frames of `width` x `height`.
/// Extra rows on either side are ignored.
pub fn compare(
    estimate: &[(Pose, TrackStatus)],
    truth: &[Pose],
    width: u32,
    height: u32,
) -> TrackMetrics {
    let n = estimate.len().min(truth.len());
    let corners = [
        (0.0, 0.0),
        (width as f64 - 1.0, 0.0),
        (0.0, height as f64 - 1.0),
        (width as f64 - 1.0, height as f64 - 1.0),
    ];
    let (mut sum2, mut max, mut corner_max, mut rot2, mut drift) =
        (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut lost = 0;
    let mut first_lost = None;
    let start = estimate.first().map(|e| e.0).unwrap_or_default();
    for k in 0..n {
        let (e, status) = estimate[k];
        let t = truth[k];
        if status == TrackStatus::Lost {
            lost += 1;
            first_lost.get_or_insert(k);
        }
        let d = (e.x - t.x).hypot(e.y - t.y);
        sum2 += d * d;
        max = max.max(d);
        rot2 += wrap_angle(e.theta - t.theta).powi(2);
        for (px, py) in corners {
            let (ex, ey) = e.pixel_to_world(px, py, width, height);
            let (tx, ty) = t.pixel_to_world(px, py, width, height);
            corner_max = corner_max.max((ex - tx).hypot(ey - ty));
        }
        drift = drift.max((e.x - start.x).hypot(e.y - start.y));
    }
    let final_error = if n > 0 {
        let (e, t) = (estimate[n - 1].0, truth[n - 1]);
        (e.x - t.x).hypot(e.y - t.y)
    } else {
        0.0
    };
    let nf = n.max(1) as f64;
    TrackMetrics {
        frames: n,
        lost,
        first_lost,
        position_rmse: (sum2 / nf).sqrt(),
        position_max: max,
        corner_max,
        rotation_rmse_deg: (rot2 / nf).sqrt().to_degrees(),
        final_error,
        drift,
    }
}

/// The first frame whose frame-to-frame motion estimate is off by more than `threshold` pixels
/// (at the frame centre) or whose track is lost: the operational limit of a ramp experiment.
/// Returns the frame index and the true speed there (pixels per frame).
pub fn first_step_failure(
    estimate: &[(Pose, TrackStatus)],
    truth: &[Pose],
    threshold: f64,
) -> Option<(usize, f64)> {
    let n = estimate.len().min(truth.len());
    (1..n).find_map(|k| {
        let (e0, e1) = (estimate[k - 1].0, estimate[k].0);
        let (t0, t1) = (truth[k - 1], truth[k]);
        let speed = (t1.x - t0.x).hypot(t1.y - t0.y);
        let err = ((e1.x - e0.x) - (t1.x - t0.x)).hypot((e1.y - e0.y) - (t1.y - t0.y));
        (estimate[k].1 == TrackStatus::Lost || err > threshold).then_some((k, speed))
    })
}

impl std::fmt::Display for TrackMetrics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "frames {}, lost {}{}, position RMSE {:.4} px, max {:.4} px, corner max {:.4} px, rotation RMSE {:.4} deg, final error {:.4} px, drift {:.5} px",
            self.frames,
            self.lost,
            self.first_lost.map(|k| format!(" (first at frame {k})")).unwrap_or_default(),
            self.position_rmse,
            self.position_max,
            self.corner_max,
            self.rotation_rmse_deg,
            self.final_error,
            self.drift
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_failure_finds_first_bad_step() {
        let truth: Vec<Pose> = (0..5)
            .map(|k| Pose::new(10.0 * k as f64, 0.0, 0.0))
            .collect();
        let mut est: Vec<(Pose, TrackStatus)> =
            truth.iter().map(|p| (*p, TrackStatus::Ok)).collect();
        assert_eq!(first_step_failure(&est, &truth, 0.5), None);
        est[3].0.x += 0.7;
        assert_eq!(first_step_failure(&est, &truth, 0.5), Some((3, 10.0)));
        est[2].1 = TrackStatus::Lost;
        assert_eq!(first_step_failure(&est, &truth, 0.5), Some((2, 10.0)));
    }

    #[test]
    fn closed_form_figures() {
        let truth = vec![
            Pose::ORIGIN,
            Pose::new(10.0, 0.0, 0.0),
            Pose::new(20.0, 0.0, 0.0),
        ];
        let est = vec![
            (Pose::ORIGIN, TrackStatus::Ok),
            (Pose::new(10.0, 3.0, 0.0), TrackStatus::Ok),
            (Pose::new(24.0, 0.0, 0.0), TrackStatus::Lost),
        ];
        let m = compare(&est, &truth, 11, 11);
        assert!((m.position_rmse - (25.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!(m.position_max, 4.0);
        assert_eq!(m.final_error, 4.0);
        assert_eq!((m.lost, m.first_lost), (1, Some(2)));
        assert_eq!(m.drift, 24.0);
        // Rotation by 0.1 rad about the centre moves a corner of an 11x11 frame by 2 * 5*sqrt2 * sin(0.05).
        let m = compare(
            &[(Pose::new(0.0, 0.0, 0.1), TrackStatus::Ok)],
            &[Pose::ORIGIN],
            11,
            11,
        );
        let expected = 2.0 * 50f64.sqrt() * 0.05f64.sin();
        assert!((m.corner_max - expected).abs() < 1e-12);
        assert!((m.rotation_rmse_deg - 0.1f64.to_degrees()).abs() < 1e-12);
    }
}
