//! Pinhole cameras with OpenCV distortion: what the projection factor, the
//! triangulation of the baselines and the simulator's cameras share.

use crate::physics::Vec3;
use nalgebra::{Rotation3, UnitQuaternion};

/// Lens distortion, OpenCV's coefficient order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Distortion {
    None,
    /// k1 k2 p1 p2 k3.
    PlumbBob([f64; 5]),
    /// k1 k2 p1 p2 k3 k4 k5 k6.
    Rational([f64; 8]),
}

impl Distortion {
    /// Distorts normalised image coordinates (x, y) = (X/Z, Y/Z).
    pub fn apply(&self, x: f64, y: f64) -> (f64, f64) {
        let (k, p, den) = match self {
            Distortion::None => return (x, y),
            Distortion::PlumbBob(d) => ([d[0], d[1], d[4]], [d[2], d[3]], [0.0; 3]),
            Distortion::Rational(d) => ([d[0], d[1], d[4]], [d[2], d[3]], [d[5], d[6], d[7]]),
        };
        let r2 = x * x + y * y;
        let r4 = r2 * r2;
        let r6 = r4 * r2;
        let radial = (1.0 + k[0] * r2 + k[1] * r4 + k[2] * r6)
            / (1.0 + den[0] * r2 + den[1] * r4 + den[2] * r6);
        let xd = x * radial + 2.0 * p[0] * x * y + p[1] * (r2 + 2.0 * x * x);
        let yd = y * radial + p[0] * (r2 + 2.0 * y * y) + 2.0 * p[1] * x * y;
        (xd, yd)
    }

    /// Inverts [`Distortion::apply`] by fixed-point iteration (OpenCV's
    /// undistortPoints method), for triangulation and tests.
    pub fn remove(&self, xd: f64, yd: f64) -> (f64, f64) {
        if matches!(self, Distortion::None) {
            return (xd, yd);
        }
        let (mut x, mut y) = (xd, yd);
        for _ in 0..20 {
            let (fx, fy) = self.apply(x, y);
            x -= fx - xd;
            y -= fy - yd;
        }
        (x, y)
    }
}

/// Intrinsics of one camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub distortion: Distortion,
}

/// A calibrated camera: intrinsics and pose in the world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub id: u8,
    pub intrinsics: Intrinsics,
    /// world_R_camera (camera optical frame: x right, y down, z forward).
    pub rotation: UnitQuaternion<f64>,
    /// Camera centre in the world frame.
    pub center: Vec3,
}

impl Camera {
    /// Point in the camera frame.
    pub fn to_camera(&self, p_world: &Vec3) -> Vec3 {
        self.rotation
            .inverse_transform_vector(&(p_world - self.center))
    }

    /// Pixel of a world point; `None` when it is behind the camera.
    pub fn project(&self, p_world: &Vec3) -> Option<[f64; 2]> {
        let pc = self.to_camera(p_world);
        if pc.z <= 1e-6 {
            return None;
        }
        let k = &self.intrinsics;
        let (xd, yd) = k.distortion.apply(pc.x / pc.z, pc.y / pc.z);
        Some([k.fx * xd + k.cx, k.fy * yd + k.cy])
    }

    /// Whether a pixel lies on the sensor (OpenCV convention: pixel centres
    /// at integers, so the image spans [-0.5, width - 0.5]).
    pub fn in_image(&self, px: &[f64; 2]) -> bool {
        let k = &self.intrinsics;
        px[0] >= -0.5
            && px[1] >= -0.5
            && px[0] <= k.width as f64 - 0.5
            && px[1] <= k.height as f64 - 0.5
    }

    /// Unit ray in the world frame through a pixel.
    pub fn ray(&self, px: &[f64; 2]) -> Vec3 {
        let k = &self.intrinsics;
        let (x, y) = k
            .distortion
            .remove((px[0] - k.cx) / k.fx, (px[1] - k.cy) / k.fy);
        (self.rotation * Vec3::new(x, y, 1.0)).normalize()
    }

    /// A camera at `center` looking at `target` with the image's up towards +z.
    pub fn looking_at(id: u8, intrinsics: Intrinsics, center: Vec3, target: Vec3) -> Self {
        let z = (target - center).normalize();
        let x = z.cross(&Vec3::z()).normalize();
        let y = z.cross(&x);
        let r = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, z]));
        Camera {
            id,
            intrinsics,
            rotation: UnitQuaternion::from_rotation_matrix(&r),
            center,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam(d: Distortion) -> Camera {
        let k = Intrinsics {
            width: 1440,
            height: 1080,
            fx: 1100.0,
            fy: 1100.0,
            cx: 719.5,
            cy: 539.5,
            distortion: d,
        };
        Camera::looking_at(0, k, Vec3::new(-18.0, 0.0, 5.5), Vec3::new(0.0, 0.0, 0.0))
    }

    #[test]
    fn looking_at_puts_the_target_at_the_principal_point_with_up_up() {
        let c = cam(Distortion::None);
        let px = c.project(&Vec3::zeros()).unwrap();
        assert!((px[0] - 719.5).abs() < 1e-9 && (px[1] - 539.5).abs() < 1e-9);
        let above = c.project(&Vec3::new(0.0, 0.0, 1.0)).unwrap();
        assert!(above[1] < 539.5, "up in the world is up in the image");
        let left = c.project(&Vec3::new(0.0, 1.0, 0.0)).unwrap();
        assert!(left[0] < 719.5, "+y is to the left when looking along +x");
        assert!(c.project(&Vec3::new(-30.0, 0.0, 0.0)).is_none());
    }

    #[test]
    fn ray_inverts_projection_with_distortion() {
        for d in [
            Distortion::PlumbBob([-0.12, 0.05, 0.001, -0.0005, 0.0]),
            Distortion::Rational([-0.1, 0.02, 0.0005, 0.0002, 0.0, 0.01, 0.0, 0.0]),
        ] {
            let c = cam(d);
            let p = Vec3::new(5.0, -3.0, 1.2);
            let px = c.project(&p).unwrap();
            let ray = c.ray(&px);
            let dir = (p - c.center).normalize();
            assert!((ray - dir).norm() < 1e-9, "{d:?}");
        }
    }
}
