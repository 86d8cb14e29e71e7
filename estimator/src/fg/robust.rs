//! Robust kernels: they reweight a whitened residual, never change it.
//!
//! For a whitened residual norm s, the kernel's loss rho(s) replaces s^2/2;
//! iteratively reweighted least squares uses the weight w(s) = rho'(s) / s.

/// A robust loss on the whitened residual norm.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Kernel {
    /// Plain least squares.
    None,
    /// Quadratic within k, linear beyond.
    Huber(f64),
    /// rho = k^2/2 ln(1 + (s/k)^2).
    Cauchy(f64),
}

impl Kernel {
    pub fn loss(&self, s: f64) -> f64 {
        match *self {
            Kernel::None => 0.5 * s * s,
            Kernel::Huber(k) => {
                if s.abs() <= k {
                    0.5 * s * s
                } else {
                    k * (s.abs() - 0.5 * k)
                }
            }
            Kernel::Cauchy(k) => 0.5 * k * k * (1.0 + (s / k).powi(2)).ln(),
        }
    }

    pub fn weight(&self, s: f64) -> f64 {
        match *self {
            Kernel::None => 1.0,
            Kernel::Huber(k) => {
                if s.abs() <= k {
                    1.0
                } else {
                    k / s.abs()
                }
            }
            Kernel::Cauchy(k) => 1.0 / (1.0 + (s / k).powi(2)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_are_the_loss_derivative_over_s() {
        for k in [Kernel::None, Kernel::Huber(2.5), Kernel::Cauchy(3.0)] {
            for s in [0.1, 1.0, 2.4, 2.6, 5.0, 40.0] {
                let x = nalgebra::DVector::from_element(1, s);
                let d =
                    crate::fd::jacobian(|x| nalgebra::DVector::from_element(1, k.loss(x[0])), &x);
                assert!(
                    (d[(0, 0)] / s - k.weight(s)).abs() < crate::fd::SMOOTH,
                    "{k:?} at {s}"
                );
            }
        }
    }
}
