//! Kalman filter steps as pure functions: state and covariance in, state
//! and covariance out (textbook names: F, Q, H, R, K, S).

use nalgebra::{SMatrix, SVector};

/// How the covariance is updated after a measurement.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CovarianceUpdate {
    /// P = (I - K H) P
    Standard,
    /// P = (I - K H) P (I - K H)^T + K R K^T: stays symmetric positive
    /// definite under round-off and suboptimal gains (the adaptive filter's).
    Joseph,
}

/// A measurement update's results.
pub struct Updated<const N: usize, const M: usize> {
    pub x: SVector<f64, N>,
    pub p: SMatrix<f64, N, N>,
    /// Innovation z - h(x-) and its covariance.
    pub innovation: SVector<f64, M>,
    pub s: SMatrix<f64, M, M>,
    /// Post-fit residual z - h(x+), linearised: innovation - H dx.
    pub residual: SVector<f64, M>,
    pub gain: SMatrix<f64, N, M>,
}

/// x-, P- from x, P: x- = f(x), P- = F P F^T + Q.
pub fn predict<const N: usize>(
    x_pred: SVector<f64, N>,
    p: &SMatrix<f64, N, N>,
    f: &SMatrix<f64, N, N>,
    q: &SMatrix<f64, N, N>,
) -> (SVector<f64, N>, SMatrix<f64, N, N>) {
    (x_pred, f * p * f.transpose() + q)
}

/// Squared Mahalanobis distance of an innovation.
pub fn mahalanobis2<const M: usize>(y: &SVector<f64, M>, s: &SMatrix<f64, M, M>) -> Option<f64> {
    let si = s.try_inverse()?;
    Some(y.dot(&(si * y)))
}

/// The measurement update with predicted measurement `z_pred` and Jacobian H.
#[allow(clippy::too_many_arguments)]
pub fn update<const N: usize, const M: usize>(
    x: &SVector<f64, N>,
    p: &SMatrix<f64, N, N>,
    z: &SVector<f64, M>,
    z_pred: &SVector<f64, M>,
    h: &SMatrix<f64, M, N>,
    r: &SMatrix<f64, M, M>,
    method: CovarianceUpdate,
) -> Option<Updated<N, M>> {
    let y = z - z_pred;
    let s = h * p * h.transpose() + r;
    let si = s.try_inverse()?;
    let k = p * h.transpose() * si;
    let dx = k * y;
    let ikh = SMatrix::<f64, N, N>::identity() - k * h;
    let p_new = match method {
        CovarianceUpdate::Standard => ikh * p,
        CovarianceUpdate::Joseph => ikh * p * ikh.transpose() + k * r * k.transpose(),
    };
    Some(Updated {
        x: x + dx,
        p: (p_new + p_new.transpose()) * 0.5,
        innovation: y,
        s,
        residual: y - h * dx,
        gain: k,
    })
}

/// Whether a covariance is still usable: finite and positive definite.
pub fn positive_definite<const N: usize>(p: &SMatrix<f64, N, N>) -> bool {
    p.iter().all(|v| v.is_finite()) && p.cholesky().is_some()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Matrix2x1, Vector1, Vector2};

    #[test]
    fn scalar_update_matches_the_textbook_and_joseph_equals_standard_at_the_optimal_gain() {
        let x = Vector2::new(1.0, 0.0);
        let p = Matrix2::new(4.0, 1.0, 1.0, 2.0);
        let h = Matrix2x1::new(1.0, 0.0).transpose();
        let r = SMatrix::<f64, 1, 1>::new(1.0);
        let z = Vector1::new(3.0);
        let zp = h * x;
        let a = update(&x, &p, &z, &zp, &h, &r, CovarianceUpdate::Standard).unwrap();
        let b = update(&x, &p, &z, &zp, &h, &r, CovarianceUpdate::Joseph).unwrap();
        // K = P H^T / (H P H^T + R) = (4, 1) / 5
        assert!((a.x[0] - (1.0 + 0.8 * 2.0)).abs() < 1e-12);
        assert!((a.x[1] - 0.4).abs() < 1e-12);
        assert!((a.p - b.p).amax() < 1e-12);
        assert!((a.p[(0, 0)] - 0.8).abs() < 1e-12);
        assert!(positive_definite(&a.p));
        assert!(!positive_definite(&Matrix2::new(1.0, 2.0, 2.0, 1.0)));
    }
}
