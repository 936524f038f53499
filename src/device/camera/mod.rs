//! Cameras: the IIDC feature model, the `Camera` trait, quirk profiles, the guarded handle that
//! runs a camera on its own device thread, the simulated camera and the real backends (`v4l`,
//! `aravis`, `iidc`, each behind its cargo feature).
//!
//! - [`feature`]: IIDC features and what a camera claims about them;
//! - [`units`]: typed feature values (`5ms`, `raw:5`), one parser for every front-end;
//! - [`traits`]: the [`Camera`] trait (few required calls, defaults on top);
//! - [`profile`]: quirk profiles from `configs/cameras/*.toml`;
//! - [`handle`]: [`CameraHandle`], timeouts, quirks, capture thread, reconnect;
//! - [`stream`]: stream statistics and events;
//! - [`mock`]: the simulated camera with fault injection;
//! - [`modes`]: region of interest and trigger settings, with their bounds;
//! - [`open`]: camera names (`backend:id`), listing and opening;
//! - [`config`]: the `[camera]` table of a device configuration file.

pub mod backend;
pub mod config;
pub mod control;
pub mod error;
pub mod feature;
pub mod handle;
pub mod mock;
pub mod modes;
pub mod open;
pub mod profile;
pub mod stream;
pub mod traits;
pub mod units;

pub use control::{FeatureControl, HandleRef};
pub use error::{CameraError, ErrorKind, Operation};
pub use feature::{AbsoluteRange, Feature, FeatureInfo, FeatureMode, FeatureModes, Unit};
pub use handle::{CameraHandle, FeatureReport, HandleOptions, Opener, ProfileChoice};
pub use mock::{MockCamera, MockControl, MockSpec, SensorState};
pub use modes::{
    ModeState, Roi, RoiLimits, TriggerCaps, TriggerMode, TriggerSetting, TriggerSource,
};
pub use profile::{CameraProfile, ProfileLibrary, Timeouts};
pub use stream::{CameraEvent, FrameStream, StreamStats};
pub use traits::{Camera, CameraIdentity, VideoMode};
pub use units::{Setting, TypedUnit, TypedValue, ValueError};
