//! In-flight acceleration: gravity, drag and Magnus lift.
//!
//! a(V, W) = g + c (-C_D |V| V + R (W x V) / (1 + 2 S)),  c = rho A / (2 m),
//! S = R |W| / |V|.
//!
//! The lift is 1/2 rho A C_L(S) |V|^2 along W x V with C_L(S) = S / (1 + 2S)
//! (Stepanek's 1 / (2 + 1/S)); written with W x V it is smooth at W = 0, where
//! the spin direction is undefined, which keeps Gauss-Newton well behaved on
//! shots with no spin.

use super::{skew, BallParams, Mat3, Vec3};

/// Below this speed the drag/lift terms are treated as zero (the ball is not
/// in flight); avoids dividing by |V| = 0.
const MIN_SPEED: f64 = 1e-9;

/// Acceleration of the ball centre, m/s^2.
pub fn acceleration(v: &Vec3, w: &Vec3, params: &BallParams) -> Vec3 {
    acceleration_with(v, w, w.norm(), params)
}

/// [`acceleration`] with |W| given: the landing prediction integrates
/// with one spin per segment and saves a square root per evaluation.
#[inline]
pub fn acceleration_with(v: &Vec3, w: &Vec3, w_norm: f64, params: &BallParams) -> Vec3 {
    let g = Vec3::new(0.0, 0.0, -params.gravity);
    let speed = v.norm();
    if speed < MIN_SPEED {
        return g;
    }
    let c = params.aero_factor();
    // R (W x V) / (1 + 2 R |W| / |V|) = R |V| (W x V) / (|V| + 2 R |W|)
    let r = params.radius;
    let lift = params.lift_scale * r * speed / (speed + 2.0 * r * w_norm);
    g + c * (-params.c_d * speed * v + lift * w.cross(v))
}

/// d a / d V and d a / d W.
#[derive(Clone, Copy, Debug)]
pub struct AeroJacobians {
    pub d_v: Mat3,
    pub d_w: Mat3,
}

/// Analytic Jacobians of [`acceleration`].
pub fn acceleration_jacobians(v: &Vec3, w: &Vec3, params: &BallParams) -> AeroJacobians {
    let speed = v.norm();
    if speed < MIN_SPEED {
        return AeroJacobians {
            d_v: Mat3::zeros(),
            d_w: Mat3::zeros(),
        };
    }
    let c = params.aero_factor();
    let r = params.radius;
    let wn = w.norm();
    let s = r * wn / speed;
    let h = 1.0 / (1.0 + 2.0 * s);
    let dh_ds = -2.0 * h * h;
    let u = w.cross(v);

    // Drag: -C_D (|V| I + V V^T / |V|).
    let drag_dv = -params.c_d * (Mat3::identity() * speed + v * v.transpose() / speed);
    // dS/dV = -R |W| V^T / |V|^3; dS/dW = R W^T / (|W| |V|) (zero at W = 0,
    // where it multiplies W x V = 0 anyway).
    let ds_dv = -(r * wn / (speed * speed * speed)) * v.transpose();
    let rl = params.lift_scale * r;
    let lift_dv = rl * (h * skew(w) + dh_ds * u * ds_dv);
    let lift_dw = if wn > 0.0 {
        let ds_dw = (r / (wn * speed)) * w.transpose();
        rl * (-h * skew(v) + dh_ds * u * ds_dw)
    } else {
        -rl * skew(v)
    };
    AeroJacobians {
        d_v: c * (drag_dv + lift_dv),
        d_w: c * lift_dw,
    }
}

/// d a / d (C_D, lift scale): the drag and the lift each divided by its
/// coefficient (both enter linearly), for adjustments that estimate a
/// flight's own coefficients.
pub fn acceleration_coefficient_jacobian(v: &Vec3, w: &Vec3, params: &BallParams) -> Mat3x2 {
    let speed = v.norm();
    if speed < MIN_SPEED {
        return Mat3x2::zeros();
    }
    let c = params.aero_factor();
    let r = params.radius;
    let lift = r * speed / (speed + 2.0 * r * w.norm());
    Mat3x2::from_columns(&[-c * speed * v, c * lift * w.cross(v)])
}

/// A 3x2 matrix: columns in C_D and the lift scale.
pub type Mat3x2 = nalgebra::SMatrix<f64, 3, 2>;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fd::{assert_close3, jacobian3, SMOOTH};

    fn cases() -> Vec<(Vec3, Vec3)> {
        vec![
            (Vec3::new(25.0, -1.0, 3.0), Vec3::new(10.0, 180.0, -20.0)),
            (Vec3::new(-12.0, 4.0, -6.0), Vec3::new(-300.0, 2.0, 40.0)),
            (Vec3::new(30.0, 0.0, 0.5), Vec3::new(0.0, 0.0, 0.0)),
            (Vec3::new(8.0, 1.0, 2.0), Vec3::new(0.0, 1e-3, 0.0)),
        ]
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let scaled = BallParams {
            lift_scale: 0.85,
            ..BallParams::default()
        };
        for (p, (v, w)) in [BallParams::default(), scaled]
            .into_iter()
            .flat_map(|p| cases().into_iter().map(move |c| (p, c)))
        {
            let j = acceleration_jacobians(&v, &w, &p);
            let nv = jacobian3(|x| acceleration(x, &w, &p), &v);
            let nw = jacobian3(|x| acceleration(&v, x, &p), &w);
            assert_close3(&j.d_v, &nv, SMOOTH, "d a / d V");
            assert_close3(&j.d_w, &nw, SMOOTH, "d a / d W");
        }
    }

    #[test]
    fn the_coefficients_jacobian_matches_finite_differences() {
        let base = BallParams::default();
        for (v, w) in cases() {
            let j = acceleration_coefficient_jacobian(&v, &w, &base);
            let h = 1e-6;
            let at = |dc: f64, dl: f64| {
                let p = BallParams {
                    c_d: base.c_d + dc,
                    lift_scale: base.lift_scale + dl,
                    ..base
                };
                acceleration(&v, &w, &p)
            };
            let num = Mat3x2::from_columns(&[
                (at(h, 0.0) - at(-h, 0.0)) / (2.0 * h),
                (at(0.0, h) - at(0.0, -h)) / (2.0 * h),
            ]);
            assert!(
                (j - num).abs().max() < 1e-6 * (1.0 + num.abs().max()),
                "{j} {num}"
            );
        }
    }

    #[test]
    fn drag_opposes_velocity_in_every_component() {
        // ESTHER's filter adds speed to negative components; ours must not.
        let p = BallParams {
            gravity: 0.0,
            ..BallParams::default()
        };
        let v = Vec3::new(-20.0, -3.0, -4.0);
        let a = acceleration(&v, &Vec3::zeros(), &p);
        assert!(a.x > 0.0 && a.y > 0.0 && a.z > 0.0, "{a:?}");
        assert!((a.norm() - p.aero_factor() * p.c_d * v.norm_squared()).abs() < 1e-9);
    }

    #[test]
    fn topspin_pushes_down_and_lift_matches_stepanek() {
        let p = BallParams {
            gravity: 0.0,
            c_d: 0.0,
            ..BallParams::default()
        };
        let v = Vec3::new(20.0, 0.0, 0.0);
        // Topspin for a ball travelling +x is +y.
        let w = Vec3::new(0.0, 40.0 * crate::physics::HZ, 0.0);
        let a = acceleration(&v, &w, &p);
        assert!(a.z < 0.0);
        let s = p.radius * w.norm() / v.norm();
        let c_l = s / (1.0 + 2.0 * s);
        let expected = 0.5 * p.rho * p.area() * c_l * v.norm_squared() / p.mass;
        assert!((a.norm() - expected).abs() < 1e-9 * expected);
    }
}
