//! brushcam: the real-time mosaicking engine and instrument console of a hand-held planar-surface
//! scanner.
//!
//! The crate is laid out a module per concern:
//! - [`imaging`]: frames, demosaicing, colour conversion, flat-field correction;
//! - [`geometry`]: rigid poses on the surface plane;
//! - [`mosaic`]: the mosaicking engine (corners, trackers, RANSAC, rigid fit, canvas);
//! - [`sim`]: the scene simulator that renders what the camera would see, with known truth;
//! - [`sequence`]: the recorded-sequence folder format and pose CSV files;
//! - [`fsio`]: crash-safe file output (temporary, fsync, rename), shared by every writer;
//! - [`output`]: mosaic files written tile by tile (streaming PNG, pyramidal BigTIFF);
//! - [`relief`]: photometric stereo, gradient integration and registration for the relief map;
//! - [`device`]: cameras and the LED light controller behind traits, with mock twins;
//! - [`calibration`]: the guided white-target calibration and its profiles;
//! - [`scanner`]: what every front-end shares: one rig, one scan step, the engine thread;
//! - [`console`]: the terminal instrument console;
//! - [`script`]: scripted device tests;
//! - [`session`]: crash-safe scan journals, checkpoints and recovery;
//! - [`stream`]: the bounded, drop-oldest hand-off between capture, engine and console threads.

pub mod calibration;
pub mod console;
pub mod device;
pub mod fsio;
pub mod geometry;
pub mod imaging;
pub mod mosaic;
pub mod output;
pub mod relief;
pub mod scanner;
pub mod script;
pub mod sequence;
pub mod session;
pub mod sim;
pub mod stream;
