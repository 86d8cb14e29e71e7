//! One camera's pose (and focal length) from 2D-3D correspondences: the
//! camera's detections during tracked flights against where the track put
//! the ball at their stamps. Robust Levenberg-Marquardt (Cauchy, 2 px)
//! anchored to the recorded pose by weak priors; when the recorded pose
//! explains too little, a RANSAC of 6-point DLTs starts it instead.

use ballrig_estimator::camera::Camera;
use ballrig_estimator::fg::factors::projection;
use ballrig_estimator::physics::{Mat3, Vec3};
use nalgebra::{DMatrix, Rotation3, SMatrix, SVector, UnitQuaternion};

/// A detection of this camera and the track's ball at its stamp.
#[derive(Clone, Copy, Debug)]
pub struct Correspondence {
    pub px: [f64; 2],
    /// Ball centre at the stamp.
    pub l: Vec3,
}

#[derive(Clone, Copy, Debug)]
pub struct Priors {
    pub rotation_rad: f64,
    pub center_m: f64,
    /// Relative std of the focal length; None holds it fixed.
    pub focal_rel: Option<f64>,
}

impl Default for Priors {
    fn default() -> Self {
        Self {
            rotation_rad: 5f64.to_radians(),
            center_m: 0.5,
            focal_rel: None,
        }
    }
}

const CAUCHY_PX: f64 = 2.0;

/// Parameters: rotation (3), centre (3), focal scale.
const NP: usize = 7;

/// Pixel residual and its Jacobian w.r.t. (rotation perturbation in the
/// camera frame, centre, relative focal-length change).
fn residual(cam: &Camera, c: &Correspondence) -> Option<([f64; 2], SMatrix<f64, 2, NP>)> {
    let (px, j_world) = cam.project_with_jacobian(&c.l)?;
    let mut j = SMatrix::<f64, 2, NP>::zeros();
    j.fixed_view_mut::<2, 6>(0, 0)
        .copy_from(&projection::pose_jacobian(cam, &c.l, &j_world));
    // px = f x_d + c: scaling both focal lengths by (1 + s) moves a pixel
    // away from the principal point in proportion.
    let k = &cam.intrinsics;
    j[(0, 6)] = px[0] - k.cx;
    j[(1, 6)] = px[1] - k.cy;
    Some(([px[0] - c.px[0], px[1] - c.px[1]], j))
}

/// Median pixel residual of the correspondences through `cam`.
pub fn median_residual(cam: &Camera, cs: &[Correspondence]) -> f64 {
    let mut r: Vec<f64> = cs
        .iter()
        .filter_map(|c| residual(cam, c).map(|(r, _)| r[0].hypot(r[1])))
        .collect();
    if r.is_empty() {
        return f64::INFINITY;
    }
    r.sort_by(f64::total_cmp);
    r[r.len() / 2]
}

/// Refines `start` against `cs`, with priors centred on `anchor`. (Clock
/// offsets are searched separately, `super::clock`: with the pose free an
/// offset and a shift along the flights explain the same pixels.)
pub fn refine(start: &Camera, anchor: &Camera, cs: &[Correspondence], priors: &Priors) -> Camera {
    let mut cam = *start;
    let mut lambda = 1e-3;
    let cost = |cam: &Camera| -> f64 {
        let mut s = 0.0;
        for c in cs {
            if let Some((r, _)) = residual(cam, c) {
                let e2 = (r[0] * r[0] + r[1] * r[1]) / (CAUCHY_PX * CAUCHY_PX);
                s += (1.0 + e2).ln();
            }
        }
        s * CAUCHY_PX * CAUCHY_PX + prior_cost(cam, anchor, priors)
    };
    let mut current = cost(&cam);
    for _ in 0..50 {
        let mut h = SMatrix::<f64, NP, NP>::zeros();
        let mut g = SVector::<f64, NP>::zeros();
        for c in cs {
            let Some((r, j)) = residual(&cam, c) else {
                continue;
            };
            let e2 = (r[0] * r[0] + r[1] * r[1]) / (CAUCHY_PX * CAUCHY_PX);
            let w = 1.0 / (1.0 + e2);
            let rv = nalgebra::Vector2::new(r[0], r[1]);
            h += j.transpose() * j * w;
            g += j.transpose() * rv * w;
        }
        // Priors on the change from the anchor.
        let (dw, dc) = delta(&cam, anchor);
        for k in 0..3 {
            let (wr, wc) = (priors.rotation_rad.powi(-2), priors.center_m.powi(-2));
            h[(k, k)] += wr;
            g[k] += wr * dw[k];
            h[(k + 3, k + 3)] += wc;
            g[k + 3] += wc * dc[k];
        }
        // The focal prior is on the change from the anchor's focal length.
        let df = cam.intrinsics.fx / anchor.intrinsics.fx - 1.0;
        match priors.focal_rel {
            Some(sf) => {
                h[(6, 6)] += sf.powi(-2);
                g[6] += sf.powi(-2) * df;
            }
            None => h[(6, 6)] += 1e12,
        }
        let mut improved = false;
        for _ in 0..8 {
            let mut hl = h;
            for k in 0..NP {
                hl[(k, k)] *= 1.0 + lambda;
            }
            let Some(step) = hl.cholesky().map(|c| -c.solve(&g)) else {
                lambda *= 10.0;
                continue;
            };
            let trial = apply(&cam, &step);
            let c2 = cost(&trial);
            if c2 < current {
                cam = trial;
                let done = current - c2 < 1e-9 * current.max(1.0);
                current = c2;
                lambda = (lambda * 0.3).max(1e-9);
                improved = !done;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    cam
}

fn apply(cam: &Camera, step: &SVector<f64, NP>) -> Camera {
    let w = Vec3::new(step[0], step[1], step[2]);
    let mut k = cam.intrinsics;
    k.fx *= 1.0 + step[6];
    k.fy *= 1.0 + step[6];
    Camera {
        rotation: cam.rotation * UnitQuaternion::from_scaled_axis(w),
        center: cam.center + Vec3::new(step[3], step[4], step[5]),
        intrinsics: k,
        ..*cam
    }
}

/// (rotation of `cam` relative to `anchor` in the camera frame, centre shift).
fn delta(cam: &Camera, anchor: &Camera) -> (Vec3, Vec3) {
    let rel = anchor.rotation.inverse() * cam.rotation;
    (rel.scaled_axis(), cam.center - anchor.center)
}

fn prior_cost(cam: &Camera, anchor: &Camera, p: &Priors) -> f64 {
    let (dw, dc) = delta(cam, anchor);
    let df = cam.intrinsics.fx / anchor.intrinsics.fx - 1.0;
    dw.norm_squared() / p.rotation_rad.powi(2)
        + dc.norm_squared() / p.center_m.powi(2)
        + p.focal_rel.map_or(0.0, |s| (df / s).powi(2))
}

/// Camera-frame normalised coordinates of a pixel (distortion removed).
fn normalised(cam: &Camera, px: &[f64; 2]) -> (f64, f64) {
    let k = &cam.intrinsics;
    k.distortion
        .remove((px[0] - k.cx) / k.fx, (px[1] - k.cy) / k.fy)
}

/// A pose from six or more correspondences (DLT on normalised
/// coordinates, rotation projected onto SO(3)).
fn dlt(cam: &Camera, cs: &[&Correspondence]) -> Option<Camera> {
    let n = cs.len();
    if n < 6 {
        return None;
    }
    let mean = cs.iter().map(|c| c.l).sum::<Vec3>() / n as f64;
    let scale = (cs.iter().map(|c| (c.l - mean).norm()).sum::<f64>() / n as f64).max(1e-6);
    let mut a = DMatrix::<f64>::zeros(2 * n, 12);
    for (i, c) in cs.iter().enumerate() {
        let x = (c.l - mean) / scale;
        let (u, v) = normalised(cam, &c.px);
        let xh = [x.x, x.y, x.z, 1.0];
        for k in 0..4 {
            a[(2 * i, k)] = xh[k];
            a[(2 * i, 8 + k)] = -u * xh[k];
            a[(2 * i + 1, 4 + k)] = xh[k];
            a[(2 * i + 1, 8 + k)] = -v * xh[k];
        }
    }
    let svd = a.svd(false, true);
    let vt = svd.v_t?;
    let p = vt.row(vt.nrows() - 1);
    let m = Mat3::new(p[0], p[1], p[2], p[4], p[5], p[6], p[8], p[9], p[10]);
    let t = Vec3::new(p[3], p[7], p[11]);
    let s = m.svd(true, true);
    let (u, vt3) = (s.u?, s.v_t?);
    let mut r = u * vt3;
    let mut k = s.singular_values.mean();
    if r.determinant() < 0.0 {
        r = -r;
        k = -k;
    }
    let t = t / k;
    // x_cam = R (X - mean)/scale + t  =>  centre = mean - scale R^T t.
    let center = mean - scale * (r.transpose() * t);
    let camera = Camera {
        rotation: UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
            r.transpose(),
        )),
        center,
        ..*cam
    };
    // The points must be in front of it.
    cs.iter()
        .all(|c| camera.to_camera(&c.l).z > 0.0)
        .then_some(camera)
}

/// RANSAC over 6-point DLTs: the pose with the most correspondences
/// within `inlier_px`, refit on them.
pub fn ransac(cam: &Camera, cs: &[Correspondence], inlier_px: f64, seed: u64) -> Option<Camera> {
    use rand::{Rng, SeedableRng};
    if cs.len() < 12 {
        return None;
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut best: Option<(usize, Camera)> = None;
    for _ in 0..400 {
        let sample: Vec<&Correspondence> =
            (0..6).map(|_| &cs[rng.random_range(0..cs.len())]).collect();
        let Some(c) = dlt(cam, &sample) else {
            continue;
        };
        let inliers = cs
            .iter()
            .filter(|x| residual(&c, x).is_some_and(|(r, _)| r[0].hypot(r[1]) < inlier_px))
            .count();
        if best.as_ref().is_none_or(|b| inliers > b.0) {
            best = Some((inliers, c));
        }
    }
    let (_, c) = best?;
    let inl: Vec<&Correspondence> = cs
        .iter()
        .filter(|x| residual(&c, x).is_some_and(|(r, _)| r[0].hypot(r[1]) < inlier_px))
        .collect();
    dlt(cam, &inl).or(Some(c))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ballrig_estimator::camera::{Distortion, Intrinsics};

    fn camera() -> Camera {
        let k = Intrinsics {
            width: 1280,
            height: 1024,
            fx: 1200.0,
            fy: 1200.0,
            cx: 640.0,
            cy: 512.0,
            distortion: Distortion::PlumbBob([-0.1, 0.02, 0.0, 0.0, 0.0]),
        };
        Camera::looking_at(0, k, Vec3::new(-14.0, 4.0, 5.5), Vec3::new(0.0, 0.0, 1.0))
    }

    fn points(cam: &Camera) -> Vec<Correspondence> {
        // Balls flying across the court both ways.
        let flights = [
            (Vec3::new(-10.0, -1.0, 1.0), Vec3::new(25.0, 2.0, 6.0)),
            (Vec3::new(10.0, 2.0, 1.2), Vec3::new(-18.0, -3.0, 8.0)),
            (Vec3::new(-8.0, 3.0, 1.0), Vec3::new(20.0, -5.0, 4.0)),
        ];
        flights
            .iter()
            .flat_map(|&(l0, v0)| {
                (0..100).map(move |i| {
                    let t = i as f64 * 0.007;
                    let a = Vec3::new(0.0, 0.0, -9.8);
                    l0 + v0 * t + a * (0.5 * t * t)
                })
            })
            .map(|l| {
                let px = cam.project(&l).unwrap();
                Correspondence { px, l }
            })
            .collect()
    }

    #[test]
    fn a_pose_off_by_a_degree_and_20_cm_is_recovered() {
        let truth = camera();
        let cs = points(&truth);
        let off = Camera {
            rotation: truth.rotation
                * UnitQuaternion::from_scaled_axis(Vec3::new(0.015, -0.01, 0.005)),
            center: truth.center + Vec3::new(0.2, -0.1, 0.1),
            ..truth
        };
        assert!(median_residual(&off, &cs) > 10.0);
        let fit = refine(&off, &off, &cs, &Priors::default());
        assert!(
            median_residual(&fit, &cs) < 0.05,
            "{}",
            median_residual(&fit, &cs)
        );
        assert!((fit.center - truth.center).norm() < 0.05);
    }

    #[test]
    fn a_focal_length_8_percent_short_is_recovered_with_the_pose() {
        let truth = camera();
        let cs = points(&truth);
        let mut short = truth;
        short.intrinsics.fx *= 0.92;
        short.intrinsics.fy *= 0.92;
        short.center += Vec3::new(0.1, 0.05, -0.05);
        assert!(median_residual(&short, &cs) > 10.0);
        let held = refine(&short, &short, &cs, &Priors::default());
        let priors = Priors {
            focal_rel: Some(0.2),
            ..Priors::default()
        };
        let fit = refine(&short, &short, &cs, &priors);
        let r = median_residual(&fit, &cs);
        assert!(r < 0.05, "{r} px with the focal length free");
        assert!(
            median_residual(&held, &cs) > 5.0 * r,
            "the pose alone cannot absorb it"
        );
        assert!((fit.intrinsics.fx / truth.intrinsics.fx - 1.0).abs() < 2e-3);
        assert!((fit.center - truth.center).norm() < 0.05);
    }

    #[test]
    fn ransac_finds_a_pose_far_from_the_recorded_one_despite_outliers() {
        let truth = camera();
        let mut cs = points(&truth);
        for (i, c) in cs.iter_mut().enumerate().filter(|(i, _)| i % 4 == 0) {
            c.px = [100.0 + (i * 37 % 900) as f64, 50.0 + (i * 53 % 800) as f64];
        }
        let wrong = Camera {
            rotation: truth.rotation * UnitQuaternion::from_scaled_axis(Vec3::new(0.3, 0.2, -0.1)),
            center: truth.center + Vec3::new(3.0, 2.0, -1.0),
            ..truth
        };
        let start = ransac(&wrong, &cs, 5.0, 1).unwrap();
        let fit = refine(&start, &start, &cs, &Priors::default());
        assert!(
            (fit.center - truth.center).norm() < 0.05,
            "{:?}",
            fit.center - truth.center
        );
    }
}
