//! The white target under the simulated scanner, for the overlays that measure it (the
//! calibration wizard, the linearity test): a paper stack's renderer is built on a thread (a
//! 2048x2048 texture and the camera's lens map take over a second: never on the UI thread), put
//! under the camera when ready, and the document's own renderer put back, as it was, at the end.
//! On real devices nothing happens here: the operator places the target, as the overlay says.

use std::sync::Arc;

use crossbeam_channel::Receiver;

use crate::device::camera::mock::{controller_lights, fixed_lights, sim_renderer, RenderFn};
use crate::geometry::Pose;
use crate::imaging::PixelFormat;
use crate::sim::{CameraModel, LightLevels, Renderer, SensorModel, Surface};

use super::super::component::OverlayHost;

/// Where the paper stack is put under the camera.
const PAPER_POSE: Pose = Pose {
    x: 1024.0,
    y: 1024.0,
    theta: 0.0,
};

/// One overlay's use of the white target.
#[derive(Default)]
pub struct WhiteTarget {
    /// The paper stack's renderer being built.
    paper: Option<Receiver<RenderFn>>,
    /// The document's renderer while the paper stack is under the camera.
    document: Option<RenderFn>,
    on_paper: bool,
    was_scripted: bool,
}

impl WhiteTarget {
    /// Starts building the paper stack (simulated scanner only); an error says why it cannot.
    pub fn begin(&mut self, host: &mut OverlayHost<'_>, name: &str) -> Result<(), String> {
        if host.rig.mock.is_none() {
            return Ok(());
        }
        self.was_scripted = host.rig.is_scripted();
        let model = match host.state.format {
            PixelFormat::Yuv420p => CameraModel::webcam(),
            f => CameraModel::fo323c().with_format(f),
        };
        let lights = match &host.rig.light_state {
            Some(s) => controller_lights(s.clone()),
            None => fixed_lights(LightLevels::default()),
        };
        let (tx, rx) = crossbeam_channel::bounded(1);
        std::thread::Builder::new()
            .name(name.into())
            .spawn(move || {
                let paper = Arc::new(Surface::white_paper(7));
                let render = sim_renderer(
                    Renderer::new(paper, model, SensorModel::default(), 7),
                    lights,
                );
                // The overlay may have been left meanwhile: then nobody waits for it.
                let _ = tx.send(render);
            })
            .map_err(|e| format!("cannot prepare the paper stack: {e}"))?;
        self.paper = Some(rx);
        Ok(())
    }

    /// Whether a paper stack is still being built.
    pub fn building(&self) -> bool {
        self.paper.is_some()
    }

    /// Puts the paper stack under the simulated camera once built; `false` while it is still
    /// being built (measuring waits). True at once on real devices.
    pub fn ready(&mut self, host: &mut OverlayHost<'_>) -> bool {
        let Some(rx) = &self.paper else {
            return true;
        };
        let Ok(render) = rx.try_recv() else {
            return false;
        };
        self.paper = None;
        if let Some(control) = host.rig.mock.clone() {
            self.document = control.replace_renderer(render);
            control.set_pose(PAPER_POSE);
            self.on_paper = true;
        }
        true
    }

    /// Puts the simulated scanner back on its document, where it was. Safe to call twice.
    pub fn end(&mut self, host: &mut OverlayHost<'_>) {
        // A paper stack still being built is dropped when its thread finishes.
        self.paper = None;
        if !std::mem::take(&mut self.on_paper) {
            return;
        }
        let Some(control) = host.rig.mock.clone() else {
            return;
        };
        // The document's own renderer, as it was: nothing to rebuild on the UI thread.
        if let Some(document) = self.document.take() {
            control.set_renderer(document);
        }
        control.set_pose(host.rig.home);
        if self.was_scripted {
            host.rig.set_scripted(true);
        }
    }
}
