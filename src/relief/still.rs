//! The still detector: says when the scanner rests, from the per-frame motion (whatever measures
//! it: the engine's frame-to-frame rigid motion, or phase correlation of consecutive frames).
//!
//! Still means `frames` consecutive motions each under `max_px` (translation plus rotation times
//! the half-diagonal, so a turn about the centre counts as well). One fast frame starts the count
//! again: a set of directional frames must all see the same sheet position.

/// Counts consecutive small motions.
#[derive(Debug, Clone, PartialEq)]
pub struct StillDetector {
    max_px: f64,
    frames: u32,
    run: u32,
}

impl StillDetector {
    /// Still after `frames` motions under `max_px` each.
    pub fn new(max_px: f64, frames: u32) -> StillDetector {
        StillDetector {
            max_px,
            frames: frames.max(1),
            run: 0,
        }
    }

    /// Feeds one frame's motion (`dx`, `dy` px, `dtheta` rad, `half_diagonal` px); returns whether
    /// the scanner is still now. `None` (the motion could not be measured) counts as moving.
    pub fn push(&mut self, motion: Option<(f64, f64, f64)>, half_diagonal: f64) -> bool {
        match motion {
            Some((dx, dy, dth))
                if (dx * dx + dy * dy).sqrt() + dth.abs() * half_diagonal <= self.max_px =>
            {
                self.run = self.run.saturating_add(1)
            }
            _ => self.run = 0,
        }
        self.is_still()
    }

    pub fn is_still(&self) -> bool {
        self.run >= self.frames
    }

    /// Forgets the run (after a set was taken: the next set waits for a new rest).
    pub fn reset(&mut self) {
        self.run = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn still_after_enough_small_motions_and_reset_by_one_large() {
        let mut d = StillDetector::new(0.5, 3);
        assert!(!d.push(Some((0.1, 0.0, 0.0)), 640.0));
        assert!(!d.push(Some((0.0, 0.2, 0.0)), 640.0));
        assert!(d.push(Some((0.1, 0.1, 0.0)), 640.0));
        // A turn of 1 mrad moves the corners 0.64 px: not still.
        assert!(!d.push(Some((0.0, 0.0, 0.001)), 640.0));
        assert!(!d.push(None, 640.0));
        for _ in 0..3 {
            d.push(Some((0.0, 0.0, 0.0)), 640.0);
        }
        assert!(d.is_still());
        d.reset();
        assert!(!d.is_still());
    }
}
