//! Lens and scale calibration from frames of a printed checkerboard (thesis sec. 5.4, issue 15
//! point 2): corner detection with sub-pixel refinement ([`corners`]), then a Levenberg-Marquardt
//! fit of OpenCV's radial-tangential lens and the surface scale ([`fit`]), and the profile tables
//! the result is stored as ([`store`]).
//!
//! No disk, no device, no simulator here: the caller hands gray frames in and writes the tables.
//!
//! # What is estimated, and why not more
//!
//! The scanner looks straight down at the sheet from a fixed height, so every view of a flat
//! target is fronto-parallel and related to the ideal image by a similarity. Under such views
//! the focal length is not observable: a radial term moves a pixel by `k1 r^3 / f^2` (in pixels,
//! `r` from the principal point), so only `k1 / f^2`, `k2 / f^4`, `k3 / f^6` and `p / f` are
//! seen, and any `f` with rescaled coefficients gives the same correction (the corrected frame
//! keeps `K`, see [`crate::imaging::undistort`]). The focal length is therefore fixed (a prior
//! lens' `fx`, or a nominal value) and the coefficients are expressed against it
//! ([`LensCalibration::rescaled`] converts them). The principal point is fixed too: moving the
//! centre of a radial distortion by `d` changes pixels, to first order, exactly as tangential
//! terms `p1 = -k1 dy / f`, `p2 = -k1 dx / f` do, so `cx`, `cy` and `p1`, `p2` cannot be told
//! apart from such views; fixing the centre keeps the fit well-posed and the correction the same
//! to second order. What remains is well-posed: `k1, k2, k3, p1, p2`, one surface scale shared
//! by all views (px/mm: the height is fixed) and a rigid in-plane pose per view.

pub mod corners;
pub mod fit;
pub mod printable;
pub mod store;

pub use corners::{detect_board, DetectOptions};
pub use fit::{calibrate, calibrate_views, FitOptions, LensCalibration, ViewFit};

/// A printed checkerboard: `squares_x` x `squares_y` squares of `square_mm`, the top-left square
/// black. Its inner corners (where four squares meet) are what is detected.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Checkerboard {
    pub squares_x: u32,
    pub squares_y: u32,
    pub square_mm: f64,
}

impl Checkerboard {
    /// The default target: 9 x 7 squares of 4 mm (8 x 6 = 48 inner corners, 36 x 28 mm). It fits
    /// the FO323C's field of view (57 x 43 mm at 18 px/mm; the webcam's is the same at 5.6 px/mm)
    /// with room to shift it by +-9 x +-6 mm between views, so every view sees every inner corner
    /// and the views together reach the frame's corners, where distortion is largest.
    pub const DEFAULT: Checkerboard = Checkerboard {
        squares_x: 9,
        squares_y: 7,
        square_mm: 4.0,
    };

    /// Inner corners along x and y.
    pub fn inner(&self) -> (usize, usize) {
        (
            self.squares_x.saturating_sub(1) as usize,
            self.squares_y.saturating_sub(1) as usize,
        )
    }

    /// Number of inner corners.
    pub fn corner_count(&self) -> usize {
        let (c, r) = self.inner();
        c * r
    }

    /// Board coordinates (mm) of the inner corners, row by row, relative to the first inner
    /// corner (one square in from the top-left).
    pub fn object_points(&self) -> Vec<(f64, f64)> {
        let (c, r) = self.inner();
        (0..r)
            .flat_map(|j| (0..c).map(move |i| (i as f64, j as f64)))
            .map(|(i, j)| (i * self.square_mm, j * self.square_mm))
            .collect()
    }

    /// Checks that the board has inner corners both ways and a positive finite square.
    pub fn validate(&self) -> Result<(), LensFitError> {
        if self.squares_x < 3 || self.squares_y < 3 || self.squares_x > 64 || self.squares_y > 64 {
            return Err(LensFitError::BadBoard(format!(
                "{} x {} squares: need 3 to 64 each way",
                self.squares_x, self.squares_y
            )));
        }
        if !(self.square_mm.is_finite() && self.square_mm > 0.0) {
            return Err(LensFitError::BadBoard(format!(
                "square size {} mm must be a positive number",
                self.square_mm
            )));
        }
        Ok(())
    }
}

impl std::fmt::Display for Checkerboard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (c, r) = self.inner();
        write!(
            f,
            "{} x {} squares of {} mm ({} x {} inner corners)",
            self.squares_x, self.squares_y, self.square_mm, c, r
        )
    }
}

/// Why a lens calibration failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LensFitError {
    /// The board's dimensions cannot be calibrated with.
    #[error("calibration target: {0}")]
    BadBoard(String),
    /// The board was not found in a frame (too few corners, or not a full grid).
    #[error("view {view}: the checkerboard was not found: {reason}")]
    BoardNotFound { view: usize, reason: String },
    /// Fewer usable views than the fit needs.
    #[error("only {usable} usable views of the target, {needed} needed{}", if rejected.is_empty() { String::new() } else { format!(" (rejected: {})", rejected.join("; ")) })]
    TooFewViews {
        usable: usize,
        needed: usize,
        rejected: Vec<String>,
    },
    /// A frame of another size than the first, or a buffer of the wrong length.
    #[error("view {view}: {reason}")]
    BadFrame { view: usize, reason: String },
    /// Options that cannot be fitted with (a focal length that is not positive...).
    #[error("lens fit options: {0}")]
    BadOptions(String),
    /// The solver ended on a lens that is not usable (not finite, folding over in the frame).
    #[error("the lens fit did not converge: {0}")]
    NotConverged(String),
}
