//! Relief of the sheet from frames lit from different directions (issue 17): least-squares
//! photometric stereo ([`photometric`]), gradient integration by Frankot-Chellappa ([`integrate`]),
//! per-light flat fields and light positions from the white target ([`flat`]),
//! translation registration across a lighting change ([`register`]), the still detector that
//! says when the scanner rests ([`still`]) and the renderings a preview or an export shows
//! ([`view`]).
//!
//! Engine level: plain `f32` planes in, planes out; no disk, no devices, no simulator.

pub mod flat;
pub mod integrate;
pub mod photometric;
pub mod register;
pub mod still;
pub mod view;

pub use flat::{
    drawn_lights, fit_light_sources, fit_line_source, fit_point_source, DrawnLight, FlatField,
};
pub use integrate::{frankot_chellappa, gradients_from_normals};
pub use photometric::{photometric_stereo, LightDir, Observation, PsOptions, PsResult};
pub use register::{phase_correlate, Shift};
pub use still::StillDetector;

/// Errors of the relief computations.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum ReliefError {
    /// A plane's length is not width x height.
    #[error("{what}: {len} values for a {width}x{height} plane")]
    PlaneSize {
        what: &'static str,
        len: usize,
        width: usize,
        height: usize,
    },
    /// Fewer observations than photometric stereo needs.
    #[error("photometric stereo needs at least 3 lights, got {got}")]
    TooFewLights { got: usize },
    /// The light directions do not span three dimensions (all coplanar, or one repeated).
    #[error("the light directions are degenerate (they do not span 3 dimensions)")]
    DegenerateLights,
    /// A plane is empty.
    #[error("empty plane")]
    Empty,
}

pub(crate) fn check_plane(
    what: &'static str,
    len: usize,
    width: usize,
    height: usize,
) -> Result<(), ReliefError> {
    if width == 0 || height == 0 {
        return Err(ReliefError::Empty);
    }
    if len != width * height {
        return Err(ReliefError::PlaneSize {
            what,
            len,
            width,
            height,
        });
    }
    Ok(())
}
