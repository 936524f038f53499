//! The terminal instrument console (`brushcam console`): the operator's one screen for camera,
//! lights, histogram, the live half-block mosaic preview and tracking feedback.
//!
//! Data flows one way (bottom's collector pattern): camera -> drop-oldest queue -> engine thread
//! -> snapshot slot -> console; the console sends commands back on their own channel and never
//! blocks the engine. The app state ([`app::App`]) is separate from drawing ([`ui`]), so it is
//! tested without a terminal; [`run`] owns the terminal.
//!
//! - [`color`], [`halfblock`], [`view`]: the preview widget and its view state;
//! - [`speed`]: the hand-speed guard of thesis Eq. 22 and the tracker search window;
//! - [`action`]: operator actions and their key bindings;
//! - [`component`]: the `Component` trait panels and overlays implement;
//! - [`panels`]: camera, light, histogram, preview, status, log, help, confirm;
//! - [`devices`]: the simulated scanner rig and the device wrappers;
//! - [`session`]: saving the mosaic, poses and settings to a session folder;
//! - [`logging`]: `tracing` into the log pane and a log file;
//! - [`app`], [`ui`], [`run`]: state, layout, and the terminal loop.

pub mod color;
pub mod halfblock;
pub mod speed;
pub mod view;
