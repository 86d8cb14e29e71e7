//! Location factor: r = L_{k+1} - (L_k + V_k dt + a(V_k, W_j) dt^2 / 2).
//!
//! The paper's Euler step plus the second-order term, which costs one
//! Jacobian product and removes the Euler step's bias (a dt^2 / 2 is 14 um
//! at 1.2 ms and 20 m/s^2; small, but systematic over hundreds of states).

use crate::physics::{AeroJacobians, Mat3, Vec3};

/// Residual and Jacobians wrt (L_k, V_k, L_{k+1}, W_j); d r / d L_k = -I and
/// d r / d L_{k+1} = I are implied.
pub fn residual(
    l0: &Vec3,
    v0: &Vec3,
    l1: &Vec3,
    a: &Vec3,
    ja: &AeroJacobians,
    dt: f64,
) -> (Vec3, Mat3, Mat3) {
    let h = 0.5 * dt * dt;
    let r = l1 - (l0 + v0 * dt + a * h);
    let d_v0 = -(Mat3::identity() * dt + ja.d_v * h);
    let d_w = -ja.d_w * h;
    (r, d_v0, d_w)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fd;
    use crate::physics::{acceleration, acceleration_jacobians, BallParams};
    use nalgebra::{DMatrix, DVector};

    #[test]
    fn jacobian_matches_finite_differences() {
        let p = BallParams::default();
        let (l0, v0, l1, w) = (
            Vec3::new(-5.0, 1.0, 2.0),
            Vec3::new(25.0, -1.0, 3.0),
            Vec3::new(-4.97, 0.999, 2.004),
            Vec3::new(10.0, 200.0, -30.0),
        );
        let dt = 0.0012;
        let eval = |x: &DVector<f64>| {
            let v = Vec3::new(x[0], x[1], x[2]);
            let w = Vec3::new(x[3], x[4], x[5]);
            let a = acceleration(&v, &w, &p);
            let ja = acceleration_jacobians(&v, &w, &p);
            residual(&l0, &v, &l1, &a, &ja, dt)
        };
        let x = DVector::from_vec(vec![v0.x, v0.y, v0.z, w.x, w.y, w.z]);
        let (_, dv, dw) = eval(&x);
        let num = fd::jacobian(|x| DVector::from_column_slice(eval(x).0.as_slice()), &x);
        let mut ana = DMatrix::zeros(3, 6);
        ana.view_mut((0, 0), (3, 3)).copy_from(&dv);
        ana.view_mut((0, 3), (3, 3)).copy_from(&dw);
        fd::assert_close(&ana, &num, fd::SMOOTH, "location");
    }
}
