//! Simulated camera geometry: frame size, output pixel format, resolution on the surface and an
//! optional OpenCV-compatible radial-tangential lens distortion.

use crate::imaging::{BayerPattern, PixelFormat};

/// OpenCV's radial-tangential ("plumb bob") model with two radial terms, in pixels.
///
/// An ideal (pinhole) pixel `(u, v)` has normalised coordinates `x = (u - cx) / fx`,
/// `y = (v - cy) / fy`; with `r^2 = x^2 + y^2` the distorted ones are
/// `x' = x (1 + k1 r^2 + k2 r^4) + 2 p1 x y + p2 (r^2 + 2 x^2)`,
/// `y' = y (1 + k1 r^2 + k2 r^4) + p1 (r^2 + 2 y^2) + 2 p2 x y`, and the distorted pixel is
/// `(fx x' + cx, fy y' + cy)`. Negative `k1` is barrel distortion.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LensDistortion {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub k1: f64,
    pub k2: f64,
    pub p1: f64,
    pub p2: f64,
}

impl LensDistortion {
    /// Distorted pixel that an ideal pixel is imaged at.
    pub fn distort_pixel(&self, u: f64, v: f64) -> (f64, f64) {
        let (x, y) = ((u - self.cx) / self.fx, (v - self.cy) / self.fy);
        let (xd, yd) = self.distort_normalised(x, y);
        (self.fx * xd + self.cx, self.fy * yd + self.cy)
    }

    /// Ideal pixel seen at a distorted pixel, by the fixed-point iteration OpenCV's
    /// `undistortPoints` uses (converges in a few steps for moderate distortion).
    pub fn undistort_pixel(&self, u: f64, v: f64) -> (f64, f64) {
        let (xd, yd) = ((u - self.cx) / self.fx, (v - self.cy) / self.fy);
        let (mut x, mut y) = (xd, yd);
        for _ in 0..30 {
            let r2 = x * x + y * y;
            let radial = 1.0 + self.k1 * r2 + self.k2 * r2 * r2;
            let dx = 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
            let dy = self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
            let nx = (xd - dx) / radial;
            let ny = (yd - dy) / radial;
            let done = (nx - x).abs() < 1e-14 && (ny - y).abs() < 1e-14;
            x = nx;
            y = ny;
            if done {
                break;
            }
        }
        (self.fx * x + self.cx, self.fy * y + self.cy)
    }

    fn distort_normalised(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = 1.0 + self.k1 * r2 + self.k2 * r2 * r2;
        (
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }
}

impl From<LensDistortion> for crate::imaging::LensModel {
    fn from(l: LensDistortion) -> Self {
        crate::imaging::LensModel {
            fx: l.fx,
            fy: l.fy,
            cx: l.cx,
            cy: l.cy,
            k1: l.k1,
            k2: l.k2,
            p1: l.p1,
            p2: l.p2,
            k3: 0.0,
        }
    }
}

/// The simulator renders two radial terms: a `k3` is dropped here, so only k3-free lenses are
/// converted (the tests that compare the two implementations use such lenses).
impl From<crate::imaging::LensModel> for LensDistortion {
    fn from(l: crate::imaging::LensModel) -> Self {
        debug_assert!(l.k3 == 0.0, "the simulator's lens has no k3");
        LensDistortion {
            fx: l.fx,
            fy: l.fy,
            cx: l.cx,
            cy: l.cy,
            k1: l.k1,
            k2: l.k2,
            p1: l.p1,
            p2: l.p2,
        }
    }
}

/// What the simulated camera is: size, output format, frame rate and optics.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraModel {
    pub name: String,
    pub width: u32,
    pub height: u32,
    pub format: PixelFormat,
    /// Camera pixels per millimetre on the surface.
    pub px_per_mm: f64,
    /// Frames per second (sets frame timestamps and the motion-blur length).
    pub fps: f64,
    pub lens: Option<LensDistortion>,
}

impl CameraModel {
    /// The thesis' Fire-i FO323C: 1024x768 raw 8-bit Bayer RGGB at 30 fr/s, about 18 px/mm.
    pub fn fo323c() -> Self {
        CameraModel {
            name: "fo323c".into(),
            width: 1024,
            height: 768,
            format: PixelFormat::Bayer8(BayerPattern::Rggb),
            px_per_mm: 18.0,
            fps: 30.0,
            lens: None,
        }
    }

    /// A USB webcam: 320x240 YUV420P at 30 fr/s, about 5.6 px/mm, ideal lens.
    pub fn webcam() -> Self {
        CameraModel {
            name: "webcam".into(),
            width: 320,
            height: 240,
            format: PixelFormat::Yuv420p,
            px_per_mm: 5.6,
            fps: 30.0,
            lens: None,
        }
    }

    /// The webcam with the barrel distortion of issue 8 (k1 = -0.06, about 5 px at the corners).
    pub fn webcam_barrel() -> Self {
        let mut cam = Self::webcam();
        cam.lens = Some(LensDistortion {
            fx: 300.0,
            fy: 300.0,
            cx: 159.5,
            cy: 119.5,
            k1: -0.06,
            k2: 0.0,
            p1: 0.0,
            p2: 0.0,
        });
        cam
    }

    /// Builder: replaces the lens model.
    pub fn with_lens(mut self, lens: Option<LensDistortion>) -> Self {
        self.lens = lens;
        self
    }

    /// Builder: replaces the output format.
    pub fn with_format(mut self, format: PixelFormat) -> Self {
        self.format = format;
        self
    }

    /// Looks a model up by the name used on the command line.
    pub fn by_name(name: &str) -> Option<Self> {
        match name {
            "fo323c" => Some(Self::fo323c()),
            "webcam" => Some(Self::webcam()),
            "webcam_barrel" => Some(Self::webcam_barrel()),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undistort_inverts_distort() {
        let lens = LensDistortion {
            fx: 300.0,
            fy: 310.0,
            cx: 160.0,
            cy: 118.0,
            k1: -0.06,
            k2: 0.01,
            p1: 0.001,
            p2: -0.0005,
        };
        for &(u, v) in &[(0.0, 0.0), (319.0, 239.0), (160.0, 120.0), (40.0, 200.0)] {
            let (du, dv) = lens.distort_pixel(u, v);
            let (iu, iv) = lens.undistort_pixel(du, dv);
            assert!((iu - u).abs() < 1e-8 && (iv - v).abs() < 1e-8, "{u},{v}");
        }
    }

    #[test]
    fn barrel_pulls_corners_inwards_by_known_amount() {
        let cam = CameraModel::webcam_barrel();
        let lens = cam.lens.unwrap();
        // Corner (0, 0): x = -0.5317, y = -0.3983, r^2 = 0.4414, factor 1 - 0.06 r^2 = 0.97352.
        let (du, dv) = lens.distort_pixel(0.0, 0.0);
        let x = -159.5 / 300.0;
        let y = -119.5 / 300.0;
        let f = 1.0 - 0.06 * (x * x + y * y);
        assert!((du - (300.0 * x * f + 159.5)).abs() < 1e-9);
        assert!((dv - (300.0 * y * f + 119.5)).abs() < 1e-9);
        assert!(
            du > 0.0 && dv > 0.0,
            "barrel moves the corner towards the centre"
        );
    }
}
