//! Model-free geometry on the ball's detections: a local ballistic fit to
//! rays (for leave-one-out residuals and bounce points) and the court
//! plane through the bounces.

use ballrig_estimator::camera::Camera;
use ballrig_estimator::fg::system::Node;
use ballrig_estimator::physics::{Mat3, Vec3};
use nalgebra::{SMatrix, SVector};

/// One detection as a ray: camera centre, unit direction, time.
#[derive(Clone, Copy, Debug)]
pub struct Ray {
    pub origin: Vec3,
    pub dir: Vec3,
    pub t: f64,
    pub cam: u8,
}

impl Ray {
    /// Distance of `p` from the ray's line, m.
    pub fn distance(&self, p: &Vec3) -> f64 {
        let o = p - self.origin;
        (o - self.dir * self.dir.dot(&o)).norm()
    }
}

pub fn ray(cam: &Camera, px: &[f64; 2], t: f64) -> Ray {
    Ray {
        origin: cam.center,
        dir: cam.ray(px),
        t,
        cam: cam.id,
    }
}

/// Each flight's detections as rays (cameras without a calibration left out).
pub fn flight_rays(cams: &[Option<Camera>], fl: &[Vec<Node>]) -> Vec<Vec<Ray>> {
    fl.iter()
        .map(|f| {
            f.iter()
                .filter_map(|n| cams[n.cam as usize].as_ref().map(|c| ray(c, &n.px, n.t)))
                .collect()
        })
        .collect()
}

/// Fits L(tau) = l0 + v tau - g tau^2 / 2 z (tau = t - t0) to rays: each
/// ray's point must lie on it. Needs rays from two cameras or more; over
/// tens of ms drag changes the path by millimetres, so gravity alone is
/// the motion. Returns (l0, v).
pub fn fit_ballistic(rays: &[Ray], t0: f64, gravity: f64) -> Option<(Vec3, Vec3)> {
    let mut cams: Vec<u8> = rays.iter().map(|r| r.cam).collect();
    cams.sort_unstable();
    cams.dedup();
    if cams.len() < 2 || rays.len() < 3 {
        return None;
    }
    let mut h = SMatrix::<f64, 6, 6>::zeros();
    let mut b = SVector::<f64, 6>::zeros();
    for r in rays {
        let tau = r.t - t0;
        // P = I - d d^T projects onto the plane normal to the ray.
        let p = Mat3::identity() - r.dir * r.dir.transpose();
        let mut a = SMatrix::<f64, 3, 6>::zeros();
        a.fixed_view_mut::<3, 3>(0, 0).copy_from(&p);
        a.fixed_view_mut::<3, 3>(0, 3).copy_from(&(p * tau));
        let gravity_term = Vec3::new(0.0, 0.0, -0.5 * gravity * tau * tau);
        let rhs = p * (r.origin - gravity_term);
        h += a.transpose() * a;
        b += a.transpose() * rhs;
    }
    let x = h.cholesky()?.solve(&b);
    Some((Vec3::new(x[0], x[1], x[2]), Vec3::new(x[3], x[4], x[5])))
}

/// Where two ballistic arcs (before a bounce, from `t_a`, and after it,
/// from `t_b`) meet: the ball's centre at contact.
pub fn contact(a: (Vec3, Vec3, f64), b: (Vec3, Vec3, f64), gravity: f64) -> Option<Vec3> {
    let (la, va, ta) = a;
    let (lb, vb, tb) = b;
    // z_a(t) = z_b(t) with both parabolas in absolute time: linear in t.
    // z(t) = z0 + vz (t - t0) - g/2 (t - t0)^2.
    let c1 = va.z - vb.z + gravity * (ta - tb);
    let c0 =
        la.z - va.z * ta - 0.5 * gravity * ta * ta - (lb.z - vb.z * tb - 0.5 * gravity * tb * tb);
    if c1.abs() < 1e-9 {
        return None;
    }
    let t = -c0 / c1;
    let tau = t - ta;
    Some(la + va * tau + Vec3::new(0.0, 0.0, -0.5 * gravity * tau * tau))
}

/// A plane z = a x + b y + c through points (least squares): (a, b, c,
/// RMS of the vertical residuals).
pub fn fit_plane(points: &[Vec3]) -> Option<(f64, f64, f64, f64)> {
    if points.len() < 3 {
        return None;
    }
    let mut h = nalgebra::Matrix3::<f64>::zeros();
    let mut g = Vec3::zeros();
    for p in points {
        let row = Vec3::new(p.x, p.y, 1.0);
        h += row * row.transpose();
        g += row * p.z;
    }
    let x = h.cholesky()?.solve(&g);
    let rms = (points
        .iter()
        .map(|p| (p.z - (x[0] * p.x + x[1] * p.y + x[2])).powi(2))
        .sum::<f64>()
        / points.len() as f64)
        .sqrt();
    Some((x[0], x[1], x[2], rms))
}

/// [`fit_plane`], unless the points lie near a line (minor horizontal
/// spread under `min_spread` m): then only the slope along the line is
/// observable, and the plane is fitted with none across it. Returns the
/// plane and whether it was fitted along a line.
pub fn fit_plane_or_line(points: &[Vec3], min_spread: f64) -> Option<PlaneFit> {
    if points.len() < 3 {
        return None;
    }
    let n = points.len() as f64;
    let m = points.iter().fold(Vec3::zeros(), |a, p| a + p) / n;
    let mut cov = nalgebra::Matrix2::<f64>::zeros();
    for p in points {
        let d = nalgebra::Vector2::new(p.x - m.x, p.y - m.y);
        cov += d * d.transpose() / n;
    }
    let eig = cov.symmetric_eigen();
    let (i_max, i_min) = if eig.eigenvalues[0] >= eig.eigenvalues[1] {
        (0, 1)
    } else {
        (1, 0)
    };
    if eig.eigenvalues[i_min].max(0.0).sqrt() >= min_spread {
        return fit_plane(points).map(|p| (p, false));
    }
    // z = c + s u, u along the line through the mean.
    let dir = eig.eigenvectors.column(i_max).into_owned();
    let (mut suu, mut suz) = (0.0, 0.0);
    for p in points {
        let u = dir.x * (p.x - m.x) + dir.y * (p.y - m.y);
        suu += u * u;
        suz += u * (p.z - m.z);
    }
    let slope = if suu > 0.0 { suz / suu } else { 0.0 };
    let (a, b) = (slope * dir.x, slope * dir.y);
    let c = m.z - a * m.x - b * m.y;
    let rms = (points
        .iter()
        .map(|p| (p.z - (a * p.x + b * p.y + c)).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    Some(((a, b, c, rms), true))
}

/// A plane z = a x + b y + c with its fit RMS (m), and whether it was
/// fitted along a line.
pub type PlaneFit = ((f64, f64, f64, f64), bool);

/// [`fit_plane_or_line`] with outliers left out: a bounce point misplaced by
/// a bad arc would tilt the court. Refits on the points within
/// max(3 robust sigma, `floor` m) of the plane until that set settles.
/// Returns the fit and which points it kept; None with fewer than `min`
/// kept.
pub fn fit_plane_robust(
    points: &[Vec3],
    min_spread: f64,
    floor: f64,
    min: usize,
) -> Option<(PlaneFit, Vec<bool>)> {
    let mut keep = vec![true; points.len()];
    for _ in 0..10 {
        let kept: Vec<Vec3> = points
            .iter()
            .zip(&keep)
            .filter(|(_, k)| **k)
            .map(|(p, _)| *p)
            .collect();
        if kept.len() < min.max(3) {
            return None;
        }
        let fit = fit_plane_or_line(&kept, min_spread)?;
        let (a, b, c, _) = fit.0;
        let r: Vec<f64> = points
            .iter()
            .map(|p| (p.z - (a * p.x + b * p.y + c)).abs())
            .collect();
        let mut kr: Vec<f64> = r
            .iter()
            .zip(&keep)
            .filter(|(_, k)| **k)
            .map(|(r, _)| *r)
            .collect();
        kr.sort_by(f64::total_cmp);
        let sigma = 1.4826 * kr[kr.len() / 2];
        let limit = (3.0 * sigma).max(floor);
        let next: Vec<bool> = r.iter().map(|r| *r <= limit).collect();
        if next == keep {
            return Some((fit, keep));
        }
        keep = next;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_misplaced_bounce_does_not_tilt_the_court() {
        // Ten bounces on z = 0.03 + 0.01 x (tilted 0.57 deg), with 3 mm of
        // noise, and one 40 cm too high.
        let mut pts: Vec<Vec3> = (0..10)
            .map(|i| {
                let (x, y) = (i as f64 * 1.1 - 4.0, (i * 7 % 5) as f64 - 2.0);
                let noise = 0.003 * (((i * 37) % 7) as f64 / 3.0 - 1.0);
                Vec3::new(x, y, 0.03 + 0.01 * x + noise)
            })
            .collect();
        pts.push(Vec3::new(2.0, 1.0, 0.45));
        let plain = fit_plane(&pts).unwrap();
        assert!(plain.3 > 0.1, "the outlier spoils a plain fit: {plain:?}");
        let ((p, line), keep) = fit_plane_robust(&pts, 0.5, 0.02, 5).unwrap();
        assert!(!line);
        assert_eq!(keep.iter().filter(|k| !**k).count(), 1);
        assert!(!keep[10]);
        assert!(
            (p.0 - 0.01).abs() < 1e-3 && p.1.abs() < 1e-3 && p.3 < 0.004,
            "{p:?}"
        );
    }

    #[test]
    fn a_ballistic_arc_is_fitted_from_two_cameras_rays_and_bounces_meet_at_the_contact() {
        let g = 9.81;
        let c1 = Vec3::new(-14.0, 4.0, 5.5);
        let c2 = Vec3::new(14.0, -4.0, 5.5);
        let path = |t: f64| Vec3::new(-5.0 + 20.0 * t, 0.3 * t, 1.0 - 2.0 * t - 0.5 * g * t * t);
        let rays: Vec<Ray> = (0..10)
            .map(|i| {
                let t = i as f64 * 0.004;
                let (o, cam) = if i % 2 == 0 { (c1, 0) } else { (c2, 1) };
                Ray {
                    origin: o,
                    dir: (path(t) - o).normalize(),
                    t,
                    cam,
                }
            })
            .collect();
        let (l0, v) = fit_ballistic(&rays, 0.0, g).unwrap();
        assert!((l0 - path(0.0)).norm() < 1e-9 && (v - Vec3::new(20.0, 0.3, -2.0)).norm() < 1e-7);
        // Down before the bounce at t = 0.3, up after it: they meet there.
        let tb = 0.3;
        let pb = path(tb);
        let vb = Vec3::new(20.0, 0.3, -2.0 - g * tb);
        let after = (pb, Vec3::new(vb.x * 0.7, vb.y, -vb.z * 0.75), tb);
        let before = (path(0.0), Vec3::new(20.0, 0.3, -2.0), 0.0);
        let p = contact(before, after, g).unwrap();
        assert!((p - pb).norm() < 1e-9, "{p:?} vs {pb:?}");
        let (a, b, c, rms) = fit_plane(&[
            Vec3::new(0.0, 0.0, 0.1),
            Vec3::new(1.0, 0.0, 0.11),
            Vec3::new(0.0, 1.0, 0.1),
            Vec3::new(1.0, 1.0, 0.11),
        ])
        .unwrap();
        assert!((a - 0.01).abs() < 1e-9 && b.abs() < 1e-9 && (c - 0.1).abs() < 1e-9 && rms < 1e-9);
        // Bounces along one line: no slope across it is made up.
        let line: Vec<Vec3> = (0..5)
            .map(|i| {
                Vec3::new(
                    -1.5 + 0.01 * (i % 2) as f64,
                    i as f64 * 3.0,
                    0.1 + 0.02 * i as f64,
                )
            })
            .collect();
        let ((a, b, _, _), along) = fit_plane_or_line(&line, 0.5).unwrap();
        assert!(
            along && a.abs() < 1e-3 && (b - 0.02 / 3.0).abs() < 1e-6,
            "{a} {b}"
        );
    }
}
