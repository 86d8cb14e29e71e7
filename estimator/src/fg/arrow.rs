//! The linear system of a ball track, and its direct solver.
//!
//! States form a chain (each factor links state k to k+1) and every motion
//! factor also touches the spins, so the Gauss-Newton system is block
//! tridiagonal in the 6x6 state blocks plus a dense border of the
//! spins and the court's constants (an "arrow"). Eliminating the states
//! oldest first costs O(n) 6x6 work and leaves the joint system of (newest
//! state, border), whose inverse is
//! their marginal covariance, which the gate reuses. General sparse
//! factorisation (faer) would find the same ordering at more cost.
//!
//! Storage is sized once (`with_capacity`); `reset` and `solve` allocate
//! nothing while n stays within it.

use super::dense::{self, col, dot};
use nalgebra::{SMatrix, SVector};

/// Border size: four 3-blocks, the spins of up to three segments (hit,
/// first bounce, second bounce) and the court's bounce constants
/// (e_0, e_1, mu), which a bounce factor touches with the spins on either
/// side of it.
pub const NB: usize = 12;
/// The border block of the court's constants (blocks 0..3 are the spins
/// of segments 0..3).
pub const COURT: usize = 3;

/// Offset of border block `k` in the border. The court sits between the
/// hit's spin and the first bounce's: every state before the first bounce
/// touches the hit's spin only, and the first bounce brings in the court
/// and the next spin together, so the columns a state's elimination works
/// on stay a prefix of the border (`active_border`) whether the court is
/// learned or not.
pub const fn border_offset(k: usize) -> usize {
    [0, 6, 9, 3][k]
}
/// Size of the last block: newest state and border.
pub const NL: usize = 6 + NB;

pub type Mat6 = SMatrix<f64, 6, 6>;
pub type Vec6 = SVector<f64, 6>;
pub type Mat6B = SMatrix<f64, 6, NB>;
pub type MatB = SMatrix<f64, NB, NB>;
pub type VecB = SVector<f64, NB>;
pub type MatL = SMatrix<f64, NL, NL>;
pub type VecL = SVector<f64, NL>;

/// H dx = g, arranged by blocks. `d[i]` diagonal, `c[i]` couples i to i+1,
/// `b[i]` couples i to the border, `e` the border block.
#[derive(Clone)]
pub struct Arrow {
    pub n: usize,
    pub d: Vec<Mat6>,
    pub c: Vec<Mat6>,
    pub b: Vec<Mat6B>,
    pub g: Vec<Vec6>,
    pub e: MatB,
    pub ge: VecB,
    // Elimination results, for back-substitution: Cholesky factors and
    // the forward-solved couplings.
    l: Vec<Mat6>,
    yc: Vec<Mat6>,
    yb: Vec<Mat6B>,
    yg: Vec<Vec6>,
    /// Solution: state steps and border step.
    pub dx: Vec<Vec6>,
    pub dw: VecB,
    /// Cholesky factor of the joint (newest state, border) block after
    /// `solve`; its inverse is their marginal covariance.
    last_chol: Option<MatL>,
}

/// The system was not positive definite.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NotPositiveDefinite {
    /// State block that failed (n for the last, joint block).
    pub at: usize,
}

impl Arrow {
    pub fn with_capacity(cap: usize) -> Self {
        Self {
            n: 0,
            d: Vec::with_capacity(cap),
            c: Vec::with_capacity(cap),
            b: Vec::with_capacity(cap),
            g: Vec::with_capacity(cap),
            e: MatB::zeros(),
            ge: VecB::zeros(),
            l: Vec::with_capacity(cap),
            yc: Vec::with_capacity(cap),
            yb: Vec::with_capacity(cap),
            yg: Vec::with_capacity(cap),
            dx: Vec::with_capacity(cap),
            dw: VecB::zeros(),
            last_chol: None,
        }
    }

    /// Zeroes the system for n states.
    pub fn reset(&mut self, n: usize) {
        self.n = n;
        // The system is zeroed; the elimination's results (l, yc, yb, yg)
        // are written before they are read, so they are only sized.
        for v in [&mut self.d, &mut self.c] {
            v.clear();
            v.resize(n, Mat6::zeros());
        }
        self.b.clear();
        self.b.resize(n, Mat6B::zeros());
        for v in [&mut self.g, &mut self.dx] {
            v.clear();
            v.resize(n, Vec6::zeros());
        }
        for v in [&mut self.yc, &mut self.l] {
            v.resize(n, Mat6::zeros());
        }
        self.yb.resize(n, Mat6B::zeros());
        self.yg.resize(n, Vec6::zeros());
        self.e = MatB::zeros();
        self.ge = VecB::zeros();
    }

    /// Adds `lambda` times the diagonal (Levenberg-Marquardt damping).
    pub fn damp(&mut self, lambda: f64) {
        for d in &mut self.d {
            for k in 0..6 {
                d[(k, k)] += lambda * d[(k, k)].max(1e-9);
            }
        }
        for k in 0..NB {
            self.e[(k, k)] += lambda * self.e[(k, k)].max(1e-9);
        }
    }

    /// Eliminates state i into state i+1 and the border.
    ///
    /// With D = L L^T and Z = L^-1 [C | B | g] (forward substitution only),
    /// the Schur updates are Z^T Z products; back-substitution then needs
    /// one backward solve per state: dx_i = L^-T (z_g - Z_c dx_{i+1} - Z_b dw).
    fn eliminate(&mut self, i: usize) -> Result<(), NotPositiveDefinite> {
        let f = dense::Factor6::new(&self.d[i]).ok_or(NotPositiveDefinite { at: i })?;
        // Z by columns: 0..6 the coupling C, 6..6 + nb the border's active
        // columns, then g. A state's motion factor touches its segment's
        // spin only, so the later spins' columns of B are exactly zero
        // until a bounce couples them: their Schur terms are zero, skipped.
        let nb = active_border(&self.b[i]);
        let mut z = [[0.0; 6]; 6 + NB + 1];
        let zg = 6 + NB;
        for (j, zj) in z.iter_mut().enumerate().take(6) {
            *zj = col(self.c[i].column(j).as_slice());
        }
        for j in 0..nb {
            z[6 + j] = col(self.b[i].column(j).as_slice());
        }
        z[zg] = col(self.g[i].as_slice());
        for j in (0..6 + nb).chain(std::iter::once(zg)) {
            f.forward(&mut z[j]);
        }
        if i + 1 < self.n {
            let (d, b, g) = (&mut self.d[i + 1], &mut self.b[i + 1], &mut self.g[i + 1]);
            for a in 0..6 {
                for c in a..6 {
                    let v = dot(&z[a], &z[c]);
                    d[(a, c)] -= v;
                    if c != a {
                        d[(c, a)] -= v;
                    }
                }
                for c in 0..nb {
                    b[(a, c)] -= dot(&z[a], &z[6 + c]);
                }
                g[a] -= dot(&z[a], &z[zg]);
            }
        }
        for a in 0..nb {
            for c in a..nb {
                let v = dot(&z[6 + a], &z[6 + c]);
                self.e[(a, c)] -= v;
                if c != a {
                    self.e[(c, a)] -= v;
                }
            }
            self.ge[a] -= dot(&z[6 + a], &z[zg]);
        }
        self.yc[i] = Mat6::from_fn(|r, c| z[c][r]);
        self.yb[i] = Mat6B::from_fn(|r, c| z[6 + c][r]);
        self.yg[i] = Vec6::from_column_slice(&z[zg]);
        self.l[i] = f.l;
        Ok(())
    }

    /// Eliminates every state but the last and returns the joint
    /// (last state, border) system, without solving it.
    pub fn reduce_to_last(&mut self) -> Result<(MatL, VecL), NotPositiveDefinite> {
        assert!(self.n >= 1);
        for i in 0..self.n - 1 {
            self.eliminate(i)?;
        }
        let l = self.n - 1;
        let mut h = MatL::zeros();
        h.fixed_view_mut::<6, 6>(0, 0).copy_from(&self.d[l]);
        h.fixed_view_mut::<6, NB>(0, 6).copy_from(&self.b[l]);
        h.fixed_view_mut::<NB, 6>(6, 0)
            .copy_from(&self.b[l].transpose());
        h.fixed_view_mut::<NB, NB>(6, 6).copy_from(&self.e);
        let mut g = VecL::zeros();
        g.fixed_rows_mut::<6>(0).copy_from(&self.g[l]);
        g.fixed_rows_mut::<NB>(6).copy_from(&self.ge);
        Ok((h, g))
    }

    /// Solves H dx = g; fills `dx`, `dw` and `last_cov`.
    pub fn solve(&mut self) -> Result<(), NotPositiveDefinite> {
        let (h, g) = self.reduce_to_last()?;
        let chol = dense::cholesky(&h).ok_or(NotPositiveDefinite { at: self.n })?;
        let mut sol = g;
        dense::solve(&chol, &mut sol);
        self.last_chol = Some(chol);
        let l = self.n - 1;
        self.dx[l] = sol.fixed_rows::<6>(0).into_owned();
        self.dw = sol.fixed_rows::<NB>(6).into_owned();
        for i in (0..l).rev() {
            let mut x = self.yg[i] - self.yc[i] * self.dx[i + 1] - self.yb[i] * self.dw;
            dense::backward(&self.l[i], &mut x);
            self.dx[i] = x;
        }
        Ok(())
    }

    /// Marginal covariance of (newest state, border) from the last solve
    /// (computed on demand: only the gate needs it).
    pub fn last_cov(&self) -> Option<MatL> {
        let c = self.last_chol.as_ref()?;
        let mut e = MatL::identity();
        dense::solve(c, &mut e);
        Some(e)
    }

    /// Marginal covariance of the newest state alone.
    pub fn last_state_cov(&self) -> Option<Mat6> {
        let c = self.last_chol.as_ref()?;
        let mut e = SMatrix::<f64, NL, 6>::zeros();
        for k in 0..6 {
            e[(k, k)] = 1.0;
        }
        dense::solve(c, &mut e);
        Some(e.fixed_view::<6, 6>(0, 0).into_owned())
    }

    /// Eliminates state 0 only (for marginalisation): afterwards `d[1]`,
    /// `b[1]`, `e`, `g[1]`, `ge` hold the Schur complement.
    pub fn eliminate_first(&mut self) -> Result<(), NotPositiveDefinite> {
        self.eliminate(0)
    }
}

/// Columns 0..nb of a state's border coupling hold everything nonzero:
/// nb covers the spins up to the last one with a nonzero entry.
fn active_border(b: &Mat6B) -> usize {
    let s = b.as_slice();
    (0..NB / 3)
        .rev()
        .find(|&k| s[18 * k..18 * (k + 1)].iter().any(|&v| v != 0.0))
        .map_or(0, |k| 3 * (k + 1))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};

    /// A random SPD arrow system against a dense solve: every state
    /// coupled to the whole border, and states coupled to the spins of
    /// their segment and those before (the structure a bounce gives,
    /// whose zero columns the elimination skips).
    #[test]
    fn matches_a_dense_solve() {
        check(|_| NB);
        check(|i| [3, 3, 3, 6, 6, 9, 9][i]);
        check(|i| [3, 3, 9, 9, 12, 12, 12][i]);
        check(|i| [3, 3, 3, 3, 3, 3, 3][i]);
    }

    fn check(border: impl Fn(usize) -> usize) {
        let n = 7;
        let dim = 6 * n + NB;
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 33) as f64 / (1u64 << 31) as f64) - 0.5
        };
        // J with arrow sparsity: rows per state touch i, i+1 and the border.
        let mut j = DMatrix::<f64>::zeros(12 * n + NB, dim);
        for i in 0..n {
            for r in 0..12 {
                let row = 12 * i + r;
                for c in 0..6 {
                    j[(row, 6 * i + c)] = rnd();
                    if i + 1 < n {
                        j[(row, 6 * (i + 1) + c)] = rnd();
                    }
                }
                for c in 0..border(i) {
                    j[(row, 6 * n + c)] = rnd() * 0.3;
                }
            }
        }
        for k in 0..NB {
            j[(12 * n + k, 6 * n + k)] = 1.0;
        }
        let h = j.transpose() * &j;
        let g = DVector::from_fn(dim, |_, _| rnd());
        let mut a = Arrow::with_capacity(n);
        a.reset(n);
        for i in 0..n {
            a.d[i] = h.fixed_view::<6, 6>(6 * i, 6 * i).into_owned();
            if i + 1 < n {
                a.c[i] = h.fixed_view::<6, 6>(6 * i, 6 * (i + 1)).into_owned();
            }
            a.b[i] = h.fixed_view::<6, NB>(6 * i, 6 * n).into_owned();
            a.g[i] = g.fixed_rows::<6>(6 * i).into_owned();
        }
        a.e = h.fixed_view::<NB, NB>(6 * n, 6 * n).into_owned();
        a.ge = g.fixed_rows::<NB>(6 * n).into_owned();
        a.solve().unwrap();
        let dense = h.clone().cholesky().unwrap().solve(&g);
        for i in 0..n {
            for k in 0..6 {
                assert!((a.dx[i][k] - dense[6 * i + k]).abs() < 1e-8);
            }
        }
        for k in 0..NB {
            assert!((a.dw[k] - dense[6 * n + k]).abs() < 1e-8);
        }
        // Marginal covariance of the last block = that block of H^-1.
        let inv = h.try_inverse().unwrap();
        let s6 = a.last_state_cov().unwrap();
        for r in 0..6 {
            for c in 0..6 {
                assert!((s6[(r, c)] - inv[(6 * (n - 1) + r, 6 * (n - 1) + c)]).abs() < 1e-8);
            }
        }
        for r in 0..NL {
            for c in 0..NL {
                let (rr, cc) = (
                    if r < 6 {
                        6 * (n - 1) + r
                    } else {
                        6 * n + r - 6
                    },
                    if c < 6 {
                        6 * (n - 1) + c
                    } else {
                        6 * n + c - 6
                    },
                );
                assert!((a.last_cov().unwrap()[(r, c)] - inv[(rr, cc)]).abs() < 1e-8);
            }
        }
    }
}
