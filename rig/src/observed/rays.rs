//! A detection as a ray in the world, and a point from rays, written from
//! the pinhole and Brown-Conrady definitions here rather than taken from
//! `ballrig_estimator::camera`: observed truth must not share the code it
//! grades (the trackers project through that module).

use nalgebra::{Matrix3, Vector3};

/// One camera, as the observed truth sees it.
#[derive(Clone, Debug)]
pub struct View {
    pub id: u8,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    /// k1 k2 p1 p2 k3 k4 k5 k6 (zeros where the model has none).
    d: [f64; 8],
    /// camera_R_world.
    r: Matrix3<f64>,
    /// Centre in the world.
    c: Vector3<f64>,
}

impl View {
    /// From a session camera's parameters (its fields only).
    pub fn of(cam: &ballrig_estimator::camera::Camera) -> Self {
        use ballrig_estimator::camera::Distortion;
        let i = &cam.intrinsics;
        let mut d = [0.0; 8];
        match i.distortion {
            Distortion::None => {}
            Distortion::PlumbBob(k) => d[..5].copy_from_slice(&k),
            Distortion::Rational(k) => d = k,
        }
        let world_r_camera = cam.rotation.to_rotation_matrix().into_inner();
        View {
            id: cam.id,
            fx: i.fx,
            fy: i.fy,
            cx: i.cx,
            cy: i.cy,
            d,
            r: world_r_camera.transpose(),
            c: Vector3::new(cam.center.x, cam.center.y, cam.center.z),
        }
    }

    /// Normalised coordinates (X/Z, Y/Z) distorted.
    fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3, k4, k5, k6] = self.d;
        let r2 = x * x + y * y;
        let radial =
            (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)));
        (
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// Undistorted normalised coordinates of a pixel (Newton's method from
    /// the distorted coordinates, numeric Jacobian: strong radial terms
    /// near an image's corners defeat the usual fixed-point iteration),
    /// checked to distort back to it within 0.01 px; or `None`.
    pub fn normalised(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        let (xd, yd) = ((u - self.cx) / self.fx, (v - self.cy) / self.fy);
        let (mut x, mut y) = (xd, yd);
        let h = 1e-7;
        for _ in 0..30 {
            let (dx, dy) = self.distort(x, y);
            let (rx, ry) = (dx - xd, dy - yd);
            let (ax, ay) = self.distort(x + h, y);
            let (bx, by) = self.distort(x, y + h);
            let (j11, j21, j12, j22) = ((ax - dx) / h, (ay - dy) / h, (bx - dx) / h, (by - dy) / h);
            let det = j11 * j22 - j12 * j21;
            if det.abs() < 1e-12 {
                return None;
            }
            x -= (j22 * rx - j12 * ry) / det;
            y -= (j11 * ry - j21 * rx) / det;
        }
        let (dx, dy) = self.distort(x, y);
        let px = ((dx - xd) * self.fx).hypot((dy - yd) * self.fy);
        (px < 0.01 && x.is_finite() && y.is_finite()).then_some((x, y))
    }

    /// The world direction (unit) of normalised coordinates.
    pub fn direction(&self, x: f64, y: f64) -> Vector3<f64> {
        (self.r.transpose() * Vector3::new(x, y, 1.0)).normalize()
    }

    /// The pixel of a world point, `None` behind the camera.
    pub fn pixel(&self, p: &Vector3<f64>) -> Option<(f64, f64)> {
        let q = self.r * (p - self.c);
        if q.z <= 1e-6 {
            return None;
        }
        let (x, y) = self.distort(q.x / q.z, q.y / q.z);
        Some((self.fx * x + self.cx, self.fy * y + self.cy))
    }

    pub fn centre(&self) -> Vector3<f64> {
        self.c
    }
}

/// The point nearest to rays (centre, unit direction) in the least-squares
/// sense; `None` when they are too close to parallel to fix it (the widest
/// pair under 2 degrees apart).
pub fn nearest_point(rays: &[(Vector3<f64>, Vector3<f64>)]) -> Option<Vector3<f64>> {
    let widest = rays
        .iter()
        .flat_map(|a| rays.iter().map(move |b| a.1.dot(&b.1)))
        .fold(1.0f64, f64::min);
    if rays.len() < 2 || widest > 2f64.to_radians().cos() {
        return None;
    }
    // Each ray's distance from the point weighted by 1 / range^2: the
    // squared angle it subtends at the camera, what a pixel's error is
    // (unweighted, a far camera's rays would count as much as a near one's
    // though each pixel spans more there). Three rounds settle it.
    let mut p: Option<Vector3<f64>> = None;
    for _ in 0..3 {
        let mut a = Matrix3::zeros();
        let mut b = Vector3::zeros();
        for (c, d) in rays {
            let w = p.map_or(1.0, |p| 1.0 / (p - c).norm_squared().max(1e-6));
            let m = (Matrix3::identity() - d * d.transpose()) * w;
            a += m;
            b += m * c;
        }
        p = Some(a.lu().solve(&b)?);
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    fn view() -> View {
        View {
            id: 0,
            fx: 1271.0,
            fy: 1274.0,
            cx: 638.8,
            cy: 507.8,
            d: [-0.2475, 1.279, 3.4e-5, 2.3e-6, -7.72, 0.0, 0.0, 0.0],
            r: Matrix3::identity(),
            c: Vector3::zeros(),
        }
    }

    #[test]
    fn a_pixel_undistorts_to_the_ray_that_projects_back_onto_it() {
        // The lfg camera's strong radial terms, out to the image corner.
        let v = view();
        for &(u, w) in &[
            (638.8, 507.8),
            (100.0, 80.0),
            (1200.0, 1000.0),
            (900.0, 300.0),
        ] {
            let (x, y) = v.normalised(u, w).expect("undistorts");
            let p = v.direction(x, y) * 4.0;
            let (pu, pv) = v.pixel(&p).unwrap();
            assert!((pu - u).hypot(pv - w) < 0.02, "{u},{w} -> {pu},{pv}");
        }
    }

    #[test]
    fn rays_from_two_centres_meet_at_the_point_and_parallel_ones_fix_nothing() {
        let p = Vector3::new(1.0, 2.0, 0.5);
        let c1 = Vector3::new(0.0, 0.0, 5.0);
        let c2 = Vector3::new(6.0, 0.0, 5.0);
        let got = nearest_point(&[(c1, (p - c1).normalize()), (c2, (p - c2).normalize())]).unwrap();
        assert!((got - p).norm() < 1e-9);
        let d = (p - c1).normalize();
        assert!(nearest_point(&[(c1, d), (c1 + Vector3::new(0.01, 0.0, 0.0), d)]).is_none());
    }
}
