//! The console's devices: the scanner layer's one rig ([`crate::scanner::rig`]), built live
//! (paced simulated camera, in-process simulated controller, watchdog armed) from the simulated
//! scanner or a device configuration file.

pub use crate::scanner::rig::{Light, LightLink, MockModel, MockSheet, Rig, RigOptions};
