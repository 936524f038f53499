//! Rigid 2-D poses of the camera on the surface plane.
//!
//! A pose maps a pixel `p` of a frame to world coordinates as `W = R(theta) (p - c) + (x, y)`, with `c`
//! the frame centre `((w-1)/2, (h-1)/2)`, x right and y down in pixels, `R(theta) = [[cos, -sin],
//! [sin, cos]]`. The world is frame 0's centred coordinate system: frame 0 is (0, 0, 0).

use nalgebra::{Matrix2, Vector2};

/// Camera pose on the plane: translation of the frame centre in world pixels and rotation in radians.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

/// Rigid transform `q = R p + t` between two centred coordinate frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rigid2 {
    pub theta: f64,
    pub t: Vector2<f64>,
}

impl Default for Rigid2 {
    fn default() -> Self {
        Rigid2::IDENTITY
    }
}

impl Rigid2 {
    pub const IDENTITY: Rigid2 = Rigid2 {
        theta: 0.0,
        t: Vector2::new(0.0, 0.0),
    };

    pub fn new(theta: f64, tx: f64, ty: f64) -> Self {
        Rigid2 {
            theta,
            t: Vector2::new(tx, ty),
        }
    }

    #[inline]
    pub fn rotation(&self) -> Matrix2<f64> {
        let (s, c) = self.theta.sin_cos();
        Matrix2::new(c, -s, s, c)
    }

    #[inline]
    pub fn apply(&self, p: Vector2<f64>) -> Vector2<f64> {
        self.rotation() * p + self.t
    }

    /// `self ∘ other`: first `other`, then `self`.
    pub fn compose(&self, other: &Rigid2) -> Rigid2 {
        Rigid2 {
            theta: wrap_angle(self.theta + other.theta),
            t: self.rotation() * other.t + self.t,
        }
    }

    pub fn inverse(&self) -> Rigid2 {
        let r_t = self.rotation().transpose();
        Rigid2 {
            theta: wrap_angle(-self.theta),
            t: -(r_t * self.t),
        }
    }
}

impl Pose {
    pub const ORIGIN: Pose = Pose {
        x: 0.0,
        y: 0.0,
        theta: 0.0,
    };

    pub fn new(x: f64, y: f64, theta: f64) -> Self {
        Pose { x, y, theta }
    }

    /// The camera-to-world transform on centred frame coordinates `p - c`.
    pub fn to_rigid(self) -> Rigid2 {
        Rigid2::new(self.theta, self.x, self.y)
    }

    pub fn from_rigid(r: Rigid2) -> Self {
        Pose::new(r.t.x, r.t.y, r.theta)
    }

    /// World coordinates of pixel `(px, py)` of a `width` x `height` frame at this pose.
    pub fn pixel_to_world(self, px: f64, py: f64, width: u32, height: u32) -> (f64, f64) {
        let c = frame_centre(width, height);
        let w = self.to_rigid().apply(Vector2::new(px - c.x, py - c.y));
        (w.x, w.y)
    }

    /// Frame pixel that sees world point `(wx, wy)`.
    pub fn world_to_pixel(self, wx: f64, wy: f64, width: u32, height: u32) -> (f64, f64) {
        let c = frame_centre(width, height);
        let p = self.to_rigid().inverse().apply(Vector2::new(wx, wy));
        (p.x + c.x, p.y + c.y)
    }

    /// Eq. 21 of the thesis: `W_R_C <- W_R_C B_R_A^T`, `W_t_C <- W_t_C - W_R_C B_t_A` where the
    /// frame-to-frame motion `B = R A + t` maps points of the previous frame A to the new frame B.
    /// Equivalently `W<-C_new = (W<-C_old) ∘ (B<-A)^-1`.
    pub fn compose_motion(self, b_from_a: &Rigid2) -> Pose {
        Pose::from_rigid(self.to_rigid().compose(&b_from_a.inverse()))
    }

    /// This pose expressed in the frame whose pose is `origin` (so `origin` itself becomes (0,0,0)).
    pub fn relative_to(self, origin: Pose) -> Pose {
        Pose::from_rigid(origin.to_rigid().inverse().compose(&self.to_rigid()))
    }
}

/// Centre of a frame in pixel coordinates, `((w-1)/2, (h-1)/2)`.
#[inline]
pub fn frame_centre(width: u32, height: u32) -> Vector2<f64> {
    Vector2::new((width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0)
}

/// Wraps an angle to (-pi, pi].
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a <= -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    } else if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixel_world_round_trip() {
        let p = Pose::new(12.5, -3.0, 0.3);
        let (wx, wy) = p.pixel_to_world(100.0, 20.0, 1024, 768);
        let (px, py) = p.world_to_pixel(wx, wy, 1024, 768);
        assert!((px - 100.0).abs() < 1e-9 && (py - 20.0).abs() < 1e-9);
        // The centre maps to the translation.
        let (cx, cy) = p.pixel_to_world(511.5, 383.5, 1024, 768);
        assert!((cx - 12.5).abs() < 1e-12 && (cy + 3.0).abs() < 1e-12);
    }

    #[test]
    fn motion_composition_matches_eq21() {
        // Camera moves +5 px right: scene points move -5 px in the new frame.
        let motion = Rigid2::new(0.0, -5.0, 0.0);
        let p = Pose::ORIGIN.compose_motion(&motion);
        assert!((p.x - 5.0).abs() < 1e-12 && p.y.abs() < 1e-12);
        // With rotation: the world point seen at a pixel of frame B must equal what frame A saw.
        let a = Pose::new(3.0, 4.0, 0.2);
        let m = Rigid2::new(0.05, 1.5, -2.0);
        let b = a.compose_motion(&m);
        let pa = Vector2::new(10.0, -7.0);
        let pb = m.apply(pa);
        let wa = a.to_rigid().apply(pa);
        let wb = b.to_rigid().apply(pb);
        assert!((wa - wb).norm() < 1e-12);
    }

    #[test]
    fn relative_pose() {
        let o = Pose::new(100.0, 50.0, 0.4);
        assert!(o.relative_to(o).x.abs() < 1e-12);
        let k = Pose::new(110.0, 50.0, 0.5);
        let r = k.relative_to(o);
        assert!((r.theta - 0.1).abs() < 1e-12);
        assert!((o.to_rigid().compose(&r.to_rigid()).t - k.to_rigid().t).norm() < 1e-9);
    }

    #[test]
    fn wrap() {
        assert!((wrap_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_angle(-0.1) + 0.1).abs() < 1e-12);
    }
}
