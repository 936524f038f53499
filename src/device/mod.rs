//! Devices behind traits, each with a mock twin: the camera and the LED light controller.

pub mod camera;
pub mod config;
pub mod light;
pub mod preset;
pub mod state;
