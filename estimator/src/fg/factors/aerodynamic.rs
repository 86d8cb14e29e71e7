//! Aerodynamic factor: r = V_{k+1} - (V_k + a(V_k, W_j) dt), with a the
//! shared physics (gravity, drag, Magnus lift).

use crate::physics::{AeroJacobians, Mat3, Vec3};

/// Residual and Jacobians wrt (V_k, W_j); d r / d V_{k+1} = I is implied.
pub fn residual(v0: &Vec3, v1: &Vec3, a: &Vec3, ja: &AeroJacobians, dt: f64) -> (Vec3, Mat3, Mat3) {
    let r = v1 - (v0 + a * dt);
    (r, -(Mat3::identity() + ja.d_v * dt), -ja.d_w * dt)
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
        let v1 = Vec3::new(24.9, -1.0, 2.98);
        let dt = 0.0015;
        let eval = |x: &DVector<f64>| {
            let v = Vec3::new(x[0], x[1], x[2]);
            let w = Vec3::new(x[3], x[4], x[5]);
            residual(
                &v,
                &v1,
                &acceleration(&v, &w, &p),
                &acceleration_jacobians(&v, &w, &p),
                dt,
            )
        };
        let x = DVector::from_vec(vec![25.0, -1.0, 3.0, -50.0, 220.0, 15.0]);
        let (_, dv, dw) = eval(&x);
        let num = fd::jacobian(|x| DVector::from_column_slice(eval(x).0.as_slice()), &x);
        let mut ana = DMatrix::zeros(3, 6);
        ana.view_mut((0, 0), (3, 3)).copy_from(&dv);
        ana.view_mut((0, 3), (3, 3)).copy_from(&dw);
        fd::assert_close(&ana, &num, fd::SMOOTH, "aerodynamic");
    }
}
