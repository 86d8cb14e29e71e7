//! Finite differences for the Jacobian tests: one central-difference
//! helper, and the tolerances the checks hold analytic Jacobians to.

use crate::physics::{Mat3, Vec3};
use nalgebra::{DMatrix, DVector};

/// Step of the central differences, relative to max(|x_i|, 1): small
/// enough for the truncation error (h^2) to sit far below the tolerances,
/// large enough that rounding (eps / h ~ 1e-10) does too.
pub const STEP: f64 = 1e-6;

/// Smooth functions of O(1) values (accelerations, bounces, motion and
/// location residuals).
pub const SMOOTH: f64 = 1e-6;
/// Projections: pixel residuals of O(1e3) lose digits to the differences.
pub const PIXELS: f64 = 1e-5;
/// Projections through a lens's distortion or against a camera's pose
/// (rotation increments through the exponential map), pixels of O(1e3).
pub const POSE: f64 = 1e-4;

/// The central-difference Jacobian of f at x.
pub fn jacobian(f: impl Fn(&DVector<f64>) -> DVector<f64>, x: &DVector<f64>) -> DMatrix<f64> {
    let m = f(x).len();
    let mut j = DMatrix::zeros(m, x.len());
    for i in 0..x.len() {
        let h = STEP * x[i].abs().max(1.0);
        let (mut a, mut b) = (x.clone(), x.clone());
        a[i] += h;
        b[i] -= h;
        j.set_column(i, &((f(&a) - f(&b)) / (2.0 * h)));
    }
    j
}

/// [`jacobian`] of a map from three-vectors to three-vectors.
pub fn jacobian3(f: impl Fn(&Vec3) -> Vec3, x: &Vec3) -> Mat3 {
    let j = jacobian(
        |v| DVector::from_column_slice(f(&Vec3::new(v[0], v[1], v[2])).as_slice()),
        &DVector::from_column_slice(x.as_slice()),
    );
    Mat3::from_column_slice(j.as_slice())
}

/// Asserts |analytic - numeric| <= tol (1 + |numeric|) elementwise.
pub fn assert_close(analytic: &DMatrix<f64>, numeric: &DMatrix<f64>, tol: f64, what: &str) {
    assert_eq!(analytic.shape(), numeric.shape(), "{what}");
    for (x, y) in analytic.iter().zip(numeric.iter()) {
        assert!(
            (x - y).abs() <= tol * (1.0 + y.abs()),
            "{what}: analytic\n{analytic}\nnumeric\n{numeric}"
        );
    }
}

/// [`assert_close`] for 3x3 blocks.
pub fn assert_close3(analytic: &Mat3, numeric: &Mat3, tol: f64, what: &str) {
    let d = |m: &Mat3| DMatrix::from_column_slice(3, 3, m.as_slice());
    assert_close(&d(analytic), &d(numeric), tol, what);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_differences_of_a_known_map_are_its_jacobian() {
        let f = |v: &Vec3| Vec3::new(v.x * v.y, v.z.sin(), v.x * v.x);
        let x = Vec3::new(0.3, -2.0, 1.1);
        let exact = Mat3::new(x.y, x.x, 0.0, 0.0, 0.0, x.z.cos(), 2.0 * x.x, 0.0, 0.0);
        assert_close3(&exact, &jacobian3(f, &x), SMOOTH, "known map");
    }

    #[test]
    #[should_panic(expected = "wrong")]
    fn a_wrong_jacobian_is_caught() {
        let f = |v: &Vec3| Vec3::new(v.x * v.y, 0.0, 0.0);
        let x = Vec3::new(0.3, -2.0, 1.1);
        assert_close3(&Mat3::zeros(), &jacobian3(f, &x), SMOOTH, "wrong");
    }
}
