//! Real camera backends. The mappings (feature names, control IDs, pixel formats) are compiled
//! always so they are tested in the default build; the drivers behind them need their cargo
//! feature and system library.

pub mod genicam_map;
pub mod iidc_map;
pub mod v4l2_map;

#[cfg(feature = "aravis")]
pub mod aravis;
#[cfg(feature = "iidc")]
pub mod iidc;
#[cfg(feature = "v4l")]
pub mod v4l;
