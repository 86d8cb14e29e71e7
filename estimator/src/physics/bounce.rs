//! The paper's bounce: the ball grips the court and leaves rolling.
//!
//! V_x' = (R W_y + k V_x) / (1 + k)     W_x' = -V_y' / R
//! V_y' = (-R W_x + k V_y) / (1 + k)    W_y' =  V_x' / R
//! V_z' = -e_z V_z                      W_z' =  W_z
//! with k = 1.5 R^2 / R_1^2. The map is linear in (V, W), so its Jacobians
//! are constant matrices. [`bounce`] and [`bounce_jacobians`] apply the
//! bounce `params` name: this one, or the friction-limited one (`slip.rs`).

use super::{BallParams, Bounce, Mat3, Vec3};

/// Velocity and spin just after a bounce, from those just before.
pub fn bounce(v: &Vec3, w: &Vec3, params: &BallParams) -> (Vec3, Vec3) {
    match params.bounce {
        Bounce::Grip => {
            let j = grip_jacobians(params);
            let v2 = j.dv_dv * v + j.dv_dw * w;
            let w2 = j.dw_dv * v + j.dw_dw * w;
            (v2, w2)
        }
        Bounce::Slip(s) => {
            let (v2, w2, _) = s.apply(v, w, params);
            (v2, w2)
        }
    }
}

/// d(V', W') / d(V, W) of [`bounce`] at (V, W).
pub fn bounce_jacobians(v: &Vec3, w: &Vec3, params: &BallParams) -> BounceJacobians {
    match params.bounce {
        Bounce::Grip => grip_jacobians(params),
        Bounce::Slip(s) => s.jacobians(v, w, params),
    }
}

/// d(V', W') / d(V, W), four 3x3 blocks, and d(V', W') with respect to
/// the court's constants (e_0, e_1, mu) of the friction-limited bounce,
/// which the factor graph can learn ([`BallParams::with_court`]); zero for
/// the grip bounce, whose constant is not learned.
#[derive(Clone, Copy, Debug)]
pub struct BounceJacobians {
    pub dv_dv: Mat3,
    pub dv_dw: Mat3,
    pub dw_dv: Mat3,
    pub dw_dw: Mat3,
    pub dv_dc: Mat3,
    pub dw_dc: Mat3,
}

/// Analytic Jacobians of the paper's bounce (constant: it is linear).
pub fn grip_jacobians(params: &BallParams) -> BounceJacobians {
    let r = params.radius;
    let k = params.grip_k();
    let a = k / (1.0 + k);
    let b = r / (1.0 + k);
    let dv_dv = Mat3::new(a, 0.0, 0.0, 0.0, a, 0.0, 0.0, 0.0, -params.e_z);
    let dv_dw = Mat3::new(0.0, b, 0.0, -b, 0.0, 0.0, 0.0, 0.0, 0.0);
    // W' = roll(V') + (0, 0, W_z): roll maps V' to (-V'_y / R, V'_x / R, 0).
    let roll = Mat3::new(0.0, -1.0 / r, 0.0, 1.0 / r, 0.0, 0.0, 0.0, 0.0, 0.0);
    let keep_z = Mat3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    BounceJacobians {
        dv_dv,
        dv_dw,
        dw_dv: roll * dv_dv,
        dw_dw: roll * dv_dw + keep_z,
        dv_dc: Mat3::zeros(),
        dw_dc: Mat3::zeros(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fd::{assert_close3, jacobian3, SMOOTH};

    #[test]
    fn matches_the_paper_component_by_component() {
        let p = BallParams::default();
        let (r, k) = (p.radius, p.grip_k());
        let v = Vec3::new(18.0, -2.0, -7.0);
        let w = Vec3::new(30.0, 250.0, -40.0);
        let (v2, w2) = bounce(&v, &w, &p);
        let vx = (r * w.y + k * v.x) / (1.0 + k);
        let vy = (-r * w.x + k * v.y) / (1.0 + k);
        assert!((v2.x - vx).abs() < 1e-12 && (v2.y - vy).abs() < 1e-12);
        assert!((v2.z - p.e_z * 7.0).abs() < 1e-12);
        assert!((w2.x + vy / r).abs() < 1e-9 && (w2.y - vx / r).abs() < 1e-9);
        assert_eq!(w2.z, w.z);
        // Topspin (+y for a ball going +x) leaves faster than backspin.
        let (top, _) = bounce(&v, &Vec3::new(0.0, 300.0, 0.0), &p);
        let (back, _) = bounce(&v, &Vec3::new(0.0, -300.0, 0.0), &p);
        assert!(top.x > back.x);
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let p = BallParams::default();
        let v = Vec3::new(15.0, 3.0, -6.0);
        let w = Vec3::new(-20.0, 150.0, 60.0);
        let j = grip_jacobians(&p);
        let fd = |f: &dyn Fn(&Vec3, &Vec3) -> Vec3| {
            (jacobian3(|x| f(x, &w), &v), jacobian3(|x| f(&v, x), &w))
        };
        let (vv, vw) = fd(&|v, w| bounce(v, w, &p).0);
        let (wv, ww) = fd(&|v, w| bounce(v, w, &p).1);
        assert_close3(&j.dv_dv, &vv, SMOOTH, "dV'/dV");
        assert_close3(&j.dv_dw, &vw, SMOOTH, "dV'/dW");
        assert_close3(&j.dw_dv, &wv, SMOOTH, "dW'/dV");
        assert_close3(&j.dw_dw, &ww, SMOOTH, "dW'/dW");
    }
}
