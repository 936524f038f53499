//! A whole simulated scan: a renderer walked along a path, frame by frame, with the truth.

use super::render::Renderer;
use super::sensor::{LightLevels, SensorSettings};
use crate::geometry::Pose;
use crate::imaging::Frame;

/// Renders a path lazily: each item is a frame and its relative true pose (frame 0 = (0, 0, 0)).
pub struct Scan {
    renderer: Renderer,
    poses: Vec<Pose>,
    truth: Vec<Pose>,
    settings: SensorSettings,
    lights: LightLevels,
    next: usize,
    motion_blur: bool,
}

impl Scan {
    /// A scan of the surface poses `poses` (world coordinates, see [`super::path`]).
    pub fn new(
        renderer: Renderer,
        poses: Vec<Pose>,
        settings: SensorSettings,
        lights: LightLevels,
    ) -> Self {
        let truth = super::path::relative_truth(&poses);
        Scan {
            renderer,
            poses,
            truth,
            settings,
            lights,
            next: 0,
            motion_blur: true,
        }
    }

    /// Builder: turns motion blur off (on by default).
    pub fn without_motion_blur(mut self) -> Self {
        self.motion_blur = false;
        self
    }

    /// Relative true poses, frame 0 = (0, 0, 0).
    pub fn truth(&self) -> &[Pose] {
        &self.truth
    }

    /// Surface (world) poses.
    pub fn surface_poses(&self) -> &[Pose] {
        &self.poses
    }

    pub fn renderer_mut(&mut self) -> &mut Renderer {
        &mut self.renderer
    }

    /// Renders every remaining frame.
    pub fn render_all(self) -> (Vec<Frame>, Vec<Pose>) {
        let truth = self.truth.clone();
        (self.map(|(f, _)| f).collect(), truth)
    }
}

impl Iterator for Scan {
    type Item = (Frame, Pose);

    fn next(&mut self) -> Option<Self::Item> {
        let k = self.next;
        let pose = *self.poses.get(k)?;
        let previous = if self.motion_blur && k > 0 {
            Some(self.poses[k - 1])
        } else {
            None
        };
        self.next += 1;
        let frame = self
            .renderer
            .render(pose, previous, &self.settings, &self.lights);
        Some((frame, self.truth[k]))
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let left = self.poses.len() - self.next;
        (left, Some(left))
    }
}

impl ExactSizeIterator for Scan {}
