//! The app's side of the camera-modes overlay: a new frame size (video mode or region) restarts
//! the engine and capture at that size, so the preview and the mosaic get frames they can use.

use super::App;

impl App {
    /// Restarts the engine link at the camera's current frame size (the mosaic so far is
    /// dropped: a mosaic has one frame size; the overlay refuses the change while mosaicking).
    pub fn camera_frame_size_changed(&mut self) {
        let Some(link) = self.engine.take() else {
            return;
        };
        link.stop(self.home());
        match self.start_engine() {
            Ok(()) => {
                let (w, h) = self.state.frame_size;
                self.state
                    .info(format!("frame size now {w}x{h}: the engine restarted"));
            }
            Err(e) => self
                .state
                .error(format!("restarting the engine at the new frame size: {e}")),
        }
    }
}
