//! Small dense Cholesky factorisation and solves for the fixed-size blocks
//! of the arrow solver. nalgebra's generic triangular solves dominate the
//! profile at these sizes (6x6, 18x18); plain loops over the column-major
//! storage are several times faster and allocate nothing.

use nalgebra::SMatrix;

/// Lower Cholesky factor L (A = L L^T) of a symmetric positive definite A;
/// `None` when a pivot is not positive.
pub fn cholesky<const N: usize>(a: &SMatrix<f64, N, N>) -> Option<SMatrix<f64, N, N>> {
    let mut l = SMatrix::<f64, N, N>::zeros();
    for j in 0..N {
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= l[(j, k)] * l[(j, k)];
        }
        if d.is_nan() || d <= 0.0 || !d.is_finite() {
            return None;
        }
        let d = d.sqrt();
        l[(j, j)] = d;
        let inv = 1.0 / d;
        for i in j + 1..N {
            let mut s = a[(i, j)];
            for k in 0..j {
                s -= l[(i, k)] * l[(j, k)];
            }
            l[(i, j)] = s * inv;
        }
    }
    Some(l)
}

/// The reciprocals of L's diagonal. The substitutions multiply by them: a
/// division's latency is then paid once per pivot, off the substitution's
/// dependency chain, not once per element on it.
fn inv_diag<const N: usize>(l: &SMatrix<f64, N, N>) -> [f64; N] {
    std::array::from_fn(|i| 1.0 / l[(i, i)])
}

/// Solves (L L^T) X = B in place.
pub fn solve<const N: usize, const M: usize>(l: &SMatrix<f64, N, N>, b: &mut SMatrix<f64, N, M>) {
    let inv = inv_diag(l);
    for c in 0..M {
        // Forward: L y = b.
        for i in 0..N {
            let mut s = b[(i, c)];
            for k in 0..i {
                s -= l[(i, k)] * b[(k, c)];
            }
            b[(i, c)] = s * inv[i];
        }
        // Backward: L^T x = y.
        for i in (0..N).rev() {
            let mut s = b[(i, c)];
            for k in i + 1..N {
                s -= l[(k, i)] * b[(k, c)];
            }
            b[(i, c)] = s * inv[i];
        }
    }
}

/// Solves L Y = B in place (forward substitution only).
pub fn forward<const N: usize, const M: usize>(l: &SMatrix<f64, N, N>, b: &mut SMatrix<f64, N, M>) {
    let inv = inv_diag(l);
    for c in 0..M {
        for i in 0..N {
            let mut s = b[(i, c)];
            for k in 0..i {
                s -= l[(i, k)] * b[(k, c)];
            }
            b[(i, c)] = s * inv[i];
        }
    }
}

/// Solves L^T X = Y in place (backward substitution only).
pub fn backward<const N: usize, const M: usize>(
    l: &SMatrix<f64, N, N>,
    b: &mut SMatrix<f64, N, M>,
) {
    let inv = inv_diag(l);
    for c in 0..M {
        for i in (0..N).rev() {
            let mut s = b[(i, c)];
            for k in i + 1..N {
                s -= l[(k, i)] * b[(k, c)];
            }
            b[(i, c)] = s * inv[i];
        }
    }
}

/// A column of a 6-row block, for the Schur updates: plain arrays, so the
/// 6-term dot products compile to straight-line code.
pub type Col = [f64; 6];

pub fn col(s: &[f64]) -> Col {
    s.try_into().expect("a column of 6")
}

pub fn dot(a: &Col, b: &Col) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] + a[4] * b[4] + a[5] * b[5]
}

/// A 6x6 Cholesky factor with its diagonal's reciprocals ([`inv_diag`]),
/// for the substitutions that run over many columns with one factor.
pub struct Factor6 {
    pub l: SMatrix<f64, 6, 6>,
    inv: Col,
}

impl Factor6 {
    /// The factor of a symmetric positive definite `a`; `None` when a pivot
    /// is not positive.
    pub fn new(a: &SMatrix<f64, 6, 6>) -> Option<Self> {
        let l = cholesky(a)?;
        Some(Self {
            inv: inv_diag(&l),
            l,
        })
    }

    /// Solves L y = b in place for one column.
    pub fn forward(&self, b: &mut Col) {
        let l = &self.l;
        for i in 0..6 {
            let mut s = b[i];
            for k in 0..i {
                s -= l[(i, k)] * b[k];
            }
            b[i] = s * self.inv[i];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn factor_and_solve_match_nalgebra() {
        let m = SMatrix::<f64, 6, 6>::from_fn(|i, j| ((i * 7 + j * 3) % 5) as f64 - 2.0);
        let a = m * m.transpose() + SMatrix::<f64, 6, 6>::identity();
        let l = cholesky(&a).unwrap();
        assert!((l * l.transpose() - a).amax() < 1e-12);
        let mut b = SMatrix::<f64, 6, 2>::from_fn(|i, j| (i + 2 * j) as f64);
        let want = a.cholesky().unwrap().solve(&b);
        solve(&l, &mut b);
        assert!((b - want).amax() < 1e-10);
        assert!(cholesky(&(-a)).is_none());
    }
}
