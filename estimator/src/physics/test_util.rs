//! Finite-difference helpers for the Jacobian contract tests.

use super::{Mat3, Vec3};

/// Central differences of f at x, step 1e-6 relative.
pub fn numeric_jacobian(f: impl Fn(&Vec3) -> Vec3, x: &Vec3) -> Mat3 {
    let mut j = Mat3::zeros();
    for i in 0..3 {
        let h = 1e-6 * x[i].abs().max(1.0);
        let mut xp = *x;
        let mut xm = *x;
        xp[i] += h;
        xm[i] -= h;
        j.set_column(i, &((f(&xp) - f(&xm)) / (2.0 * h)));
    }
    j
}

/// Asserts |a - b| <= tol (1 + |b|) elementwise.
pub fn assert_mat_close(a: &Mat3, b: &Mat3, tol: f64, what: &str) {
    for (x, y) in a.iter().zip(b.iter()) {
        assert!(
            (x - y).abs() <= tol * (1.0 + y.abs()),
            "{what}: analytic\n{a}\nnumeric\n{b}"
        );
    }
}
