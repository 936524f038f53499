//! A whole simulated scan: a renderer walked along a path, frame by frame, with the truth, and
//! the scene events of a hand-held scan (the scanner lifted off the sheet and put down again).

use std::ops::Range;

use super::render::Renderer;
use super::sensor::{LightLevels, SensorSettings};
use crate::geometry::Pose;
use crate::imaging::Frame;

/// Something that happens to the scene over a range of frames of a scan.
#[derive(Debug, Clone, PartialEq)]
pub enum SceneEvent {
    /// The scanner is lifted off the surface: its own light falls to `light` times its level
    /// (it spreads over a larger, farther area) and the surface is out of focus, a disk blur of
    /// `defocus_px` camera pixels. The path's poses still say where it hovers.
    Lift {
        frames: Range<usize>,
        light: f64,
        defocus_px: f64,
    },
}

/// Renders a path lazily: each item is a frame and its relative true pose (frame 0 = (0, 0, 0)).
pub struct Scan {
    renderer: Renderer,
    poses: Vec<Pose>,
    truth: Vec<Pose>,
    settings: SensorSettings,
    lights: LightLevels,
    next: usize,
    motion_blur: bool,
    events: Vec<SceneEvent>,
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
            events: Vec::new(),
        }
    }

    /// Builder: adds a scene event.
    pub fn with_event(mut self, event: SceneEvent) -> Self {
        self.events.push(event);
        self
    }

    /// The lift in force at frame `k`, as (light factor, defocus radius).
    fn lift_at(&self, k: usize) -> Option<(f64, f64)> {
        self.events.iter().find_map(|e| match e {
            SceneEvent::Lift {
                frames,
                light,
                defocus_px,
            } if frames.contains(&k) => Some((*light, *defocus_px)),
            _ => None,
        })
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
        let lift = self.lift_at(k);
        let previous = if self.motion_blur && k > 0 && lift.is_none() {
            Some(self.poses[k - 1])
        } else {
            None
        };
        self.next += 1;
        let (light, defocus) = lift.unwrap_or((1.0, 0.0));
        let l = &self.lights;
        let lights = LightLevels {
            north: l.north * light,
            east: l.east * light,
            south: l.south * light,
            west: l.west * light,
            ring: l.ring * light,
        };
        self.renderer.set_defocus(defocus);
        let frame = self
            .renderer
            .render(pose, previous, &self.settings, &lights);
        self.renderer.set_defocus(0.0);
        Some((frame, self.truth[k]))
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let left = self.poses.len() - self.next;
        (left, Some(left))
    }
}

impl ExactSizeIterator for Scan {}
