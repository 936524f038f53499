//! The calibration's view of a rig, written once for the console's wizard, the scripts'
//! `calibrate white` and `brushcam calibrate`: the rig's camera handle for the feature calls
//! ([`crate::device::camera::FeatureControl`], read back into the device store) and a frame
//! source ([`RigFrames`]): the camera's own stream (a lockstep camera granted one frame at a
//! time) or the engine's tap while the console's engine owns the stream.

use std::ops::{Deref, DerefMut};
use std::time::Duration;

use crossbeam_channel::Sender;

use crate::calibration::device::timeout_to_none;
use crate::calibration::FrameSource;
use crate::device::camera::{CameraError, CameraHandle, HandleRef};
use crate::imaging::Frame;

use super::Rig;

/// Where a rig's calibration frames come from.
pub enum RigFrames<'a> {
    /// The camera's stream, started on the first frame asked for. A lockstep camera renders
    /// only on credit: one credit is outstanding at a time, so a frame that comes late is still
    /// the one asked for and no stale frame from before a device change is measured.
    Camera {
        credits: Option<Sender<()>>,
        outstanding: bool,
    },
    /// The newest raw frame the engine's capture thread copied since the last call (never
    /// waits: the console draws between calls).
    Tap(Box<dyn FnMut() -> Option<Frame> + 'a>),
}

/// The rig's camera as the calibration workflow drives it.
pub struct RigCamera<'a> {
    handle: &'a mut CameraHandle,
    frames: RigFrames<'a>,
}

impl<'a> RigCamera<'a> {
    /// Frames from the camera's stream, one credit at a time when `credits` (a lockstep rig's,
    /// see [`RigCamera::credits_of`]).
    pub fn new(camera: &'a mut CameraHandle, credits: Option<Sender<()>>) -> Self {
        RigCamera {
            handle: camera,
            frames: RigFrames::Camera {
                credits,
                outstanding: false,
            },
        }
    }

    /// A lockstep rig's credit sender, the credits granted before and not taken dropped first:
    /// they would be measured as if taken after the next change.
    pub fn credits_of(rig: &Rig) -> Option<Sender<()>> {
        rig.drain_credits();
        rig.credits.as_ref().map(|(tx, _)| tx.clone())
    }

    /// Frames from `tap` (the console's engine link), features from the camera.
    pub fn with_tap(camera: &'a mut CameraHandle, tap: impl FnMut() -> Option<Frame> + 'a) -> Self {
        RigCamera {
            handle: camera,
            frames: RigFrames::Tap(Box::new(tap)),
        }
    }
}

impl Deref for RigCamera<'_> {
    type Target = CameraHandle;
    fn deref(&self) -> &CameraHandle {
        self.handle
    }
}

impl DerefMut for RigCamera<'_> {
    fn deref_mut(&mut self) -> &mut CameraHandle {
        self.handle
    }
}

/// The features are the handle's ([`crate::device::camera::FeatureControl`]).
impl HandleRef for RigCamera<'_> {}

impl FrameSource for RigCamera<'_> {
    fn frame(&mut self, timeout: Duration) -> Result<Option<Frame>, CameraError> {
        match &mut self.frames {
            RigFrames::Tap(tap) => Ok(tap()),
            RigFrames::Camera {
                credits,
                outstanding,
            } => {
                if let (Some(tx), false) = (credits.as_ref(), *outstanding) {
                    let _ = tx.send(());
                    *outstanding = true;
                }
                if !self.handle.is_streaming() {
                    self.handle.start()?;
                }
                let f = timeout_to_none(self.handle.next_frame(timeout))?;
                if f.is_some() {
                    *outstanding = false;
                }
                Ok(f)
            }
        }
    }
}
