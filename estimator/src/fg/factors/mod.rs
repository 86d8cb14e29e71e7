//! The factors of the graph, one per file, each with its formula and a
//! Jacobian check against finite differences. Residuals here are raw;
//! whitening (noise) and reweighting (kernel) happen where factors are
//! assembled ([`super::system`]).

pub mod aerodynamic;
pub mod bounce;
pub mod location;
pub mod priors;
pub mod projection;

#[cfg(test)]
pub(crate) mod check {
    use nalgebra::{DMatrix, DVector};

    /// Central-difference Jacobian of f at x.
    pub fn numeric(f: impl Fn(&DVector<f64>) -> DVector<f64>, x: &DVector<f64>) -> DMatrix<f64> {
        let m = f(x).len();
        let mut j = DMatrix::zeros(m, x.len());
        for i in 0..x.len() {
            let h = 1e-6 * x[i].abs().max(1.0);
            let (mut a, mut b) = (x.clone(), x.clone());
            a[i] += h;
            b[i] -= h;
            j.set_column(i, &((f(&a) - f(&b)) / (2.0 * h)));
        }
        j
    }

    pub fn close(a: &DMatrix<f64>, b: &DMatrix<f64>, tol: f64) {
        assert_eq!(a.shape(), b.shape());
        for (x, y) in a.iter().zip(b.iter()) {
            assert!(
                (x - y).abs() <= tol * (1.0 + y.abs()),
                "analytic\n{a}\nnumeric\n{b}"
            );
        }
    }
}
