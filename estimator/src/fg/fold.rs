//! Folding the oldest state of a motion pair into the prior, written for
//! the pair's structure.
//!
//! The general path (`build_first` and `Arrow::eliminate_first`) assembles
//! a two-state arrow with the full border and eliminates it. Folds
//! are most of the smoother's work (the re-folds repeat them over the
//! history at every spin change), and most of that work is on zeros: the
//! motion factor's second-state Jacobian is diagonal, it touches only its
//! segment's spin, and before a bounce has been folded the prior holds
//! nothing on the later segments' spins (nor on the court's constants,
//! which come in with the first bounce). This eliminates the same system
//! over the border's prefix that is touched (3 before the first bounce, 9
//! before the second), in less than half the general path's instructions
//! (callgrind); `matches_the_general_fold` checks both paths agree.

use super::arrow::{border_offset, NB, NL};
use super::dense::{col, dot, Col, Factor6};
use super::error::SolveError;
use super::system::{motion, stack, Binary, Border, Model, Node, Prior};
use crate::physics::{Mat3, Vec3};
use nalgebra::SMatrix;

/// Replaces `prior`, on (pair[0], spins), by the prior on (pair[1],
/// spins) left by eliminating pair[0], a state of the same segment as
/// pair[1], linearised at the current estimates, with pair[0]'s projection
/// factor `proj`: what `build_first` then
/// `eliminate_first` give. In place: the prior's spin block is where the
/// result's starts from. On an error the prior is unchanged.
pub(super) fn fold_motion(
    prior: &mut Prior,
    pair: &[Node; 2],
    w: &Border,
    (pj, pg): &(Mat3, Vec3),
    m: &Model,
) -> Result<(), SolveError> {
    let [n0, n1] = pair;
    let seg = n0.seg as usize;
    debug_assert_eq!(n0.seg, n1.seg, "a motion pair lies in one segment");
    let f = motion(n0, n1, w, m);
    // The factor's spin columns: ws..ws + 3.
    let ws = 6 + border_offset(seg);
    // Active size: the state and the border's blocks up to the last one
    // touched, a constant for the compiler (loops of known length unroll).
    match (border_offset(seg) / 3).max(top_block(&prior.h)) {
        0 => eliminate::<9>(prior, pair, &f, (pj, pg), ws, w),
        1 => eliminate::<12>(prior, pair, &f, (pj, pg), ws, w),
        2 => eliminate::<15>(prior, pair, &f, (pj, pg), ws, w),
        _ => eliminate::<NL>(prior, pair, &f, (pj, pg), ws, w),
    }
}

/// The elimination of `fold_motion` over the first `N` rows of the prior.
fn eliminate<const N: usize>(
    prior: &mut Prior,
    [n0, n1]: &[Node; 2],
    f: &Binary<6>,
    (pj, pg): (&Mat3, &Vec3),
    ws: usize,
    w: &Border,
) -> Result<(), SolveError> {
    let n = N;
    // Columns of the factor's Jacobians (column-major storage).
    let ja: [Col; 6] = std::array::from_fn(|i| col(f.ja.column(i).as_slice()));
    let jw: [Col; 3] = std::array::from_fn(|c| col(f.jw[0].1.column(c).as_slice()));
    let r = col(f.r.as_slice());
    let jb: Col = std::array::from_fn(|k| f.jb[(k, k)]);

    // The prior's gradient at the estimates, H (x - lin) + b (H symmetric:
    // its columns are contiguous). A re-fold's chain linearises each prior
    // where the next fold evaluates it (the same state, the same spins):
    // there x - lin is exactly zero and the gradient is b.
    let dx = stack(&n0.x, w) - prior.lin;
    let at_lin = dx.iter().all(|d| *d == 0.0);
    let ph = prior.h.as_slice();
    let grad: [f64; NL] = std::array::from_fn(|i| {
        if i < n && at_lin {
            prior.b[i]
        } else if i < n {
            let c = &ph[i * NL..i * NL + n];
            prior.b[i]
                + c.iter()
                    .zip(&dx.as_slice()[..n])
                    .map(|(a, b)| a * b)
                    .sum::<f64>()
        } else {
            0.0
        }
    });

    // Eliminated block: H00 = prior + projection + A^T A.
    let mut h00 = SMatrix::<f64, 6, 6>::zeros();
    for i in 0..6 {
        for j in i..6 {
            let v = ph[j * NL + i] + dot(&ja[i], &ja[j]);
            h00[(i, j)] = v;
            h00[(j, i)] = v;
        }
    }
    let mut top = h00.fixed_view_mut::<3, 3>(0, 0);
    top += pj;
    let l = Factor6::new(&h00).ok_or(SolveError::NotPositiveDefinite)?;

    // Z = L^-1 [H(x0, x1) | H(x0, spins) | g0], by columns: 0..6 couple the
    // next state, 6..n the active spins, NL is the gradient.
    let mut z = [[0.0; 6]; NL + 1];
    for (j, zj) in z.iter_mut().enumerate().take(6) {
        // A^T B with B diagonal: column j is row j of A, scaled.
        *zj = std::array::from_fn(|i| ja[i][j] * jb[j]);
    }
    for (j, zj) in z.iter_mut().enumerate().take(n).skip(6) {
        zj.copy_from_slice(&ph[j * NL..j * NL + 6]);
    }
    for c in 0..3 {
        for i in 0..6 {
            z[ws + c][i] += dot(&ja[i], &jw[c]);
        }
    }
    z[NL] = std::array::from_fn(|i| -grad[i] - dot(&ja[i], &r) - if i < 3 { pg[i] } else { 0.0 });
    for zj in z.iter_mut().take(n) {
        l.forward(zj);
    }
    l.forward(&mut z[NL]);

    // What stays, on (x1, spins): the factor's x1 and spin terms and the
    // prior's spin block (already in place), less the Schur update (upper
    // triangle, mirrored: exactly symmetric). b holds -g.
    let (h, b) = (&mut prior.h, &mut prior.b);
    for i in 0..6 {
        // Columns n.. are zero already: nothing there is held (`top_block`).
        for j in 0..n {
            h[(i, j)] = 0.0;
        }
        h[(i, i)] = jb[i] * jb[i];
        for c in 0..3 {
            h[(i, ws + c)] = jb[i] * jw[c][i];
        }
        b[i] = jb[i] * r[i];
    }
    for a in 6..n {
        b[a] = grad[a];
    }
    for a in 0..3 {
        for c in a..3 {
            h[(ws + a, ws + c)] += dot(&jw[a], &jw[c]);
        }
        b[ws + a] += dot(&jw[a], &r);
    }
    for a in 0..n {
        for c in a..n {
            let v = h[(a, c)] - dot(&z[a], &z[c]);
            h[(a, c)] = v;
            h[(c, a)] = v;
        }
        b[a] += dot(&z[a], &z[NL]);
    }
    prior.lin = stack(&n1.x, w);
    Ok(())
}

/// The position (border offset / 3) of the last border block the prior
/// holds anything on (0 when none). The prior is positive semidefinite, so
/// a block with a zero diagonal has zero rows and columns.
fn top_block(h: &SMatrix<f64, NL, NL>) -> usize {
    (1..NB / 3)
        .rev()
        .find(|&s| (0..3).any(|k| h[(6 + 3 * s + k, 6 + 3 * s + k)] != 0.0))
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Camera;
    use crate::camera::{Distortion, Intrinsics};
    use crate::fg::arrow::Arrow;
    use crate::fg::system::{build_first, projection_normal, Context};
    use crate::physics::Vec3;
    use nalgebra::SVector;

    fn camera() -> Camera {
        let k = Intrinsics::test_1440(Distortion::PlumbBob([-0.1, 0.04, 0.001, -0.0004, 0.0]));
        Camera::looking_at(0, k, Vec3::new(-18.0, -4.0, 5.5), Vec3::new(0.0, -6.0, 1.0))
    }

    /// The general fold, as the smoother had it.
    fn general(
        prior: &Prior,
        pair: &[Node; 2],
        w: &Border,
        cams: &[Option<Camera>],
        m: &Model,
    ) -> Prior {
        let cx = Context {
            cams,
            model: m,
            prior: Some(prior),
            spin_mean: Vec3::zeros(),
            spin_sigma: 1.0,
            anchor: None,
            time_shift: None,
            court: None,
        };
        let mut ar = Arrow::with_capacity(2);
        build_first(&mut ar, pair, w, &cx).unwrap();
        ar.eliminate_first().unwrap();
        let mut h = SMatrix::<f64, NL, NL>::zeros();
        h.fixed_view_mut::<6, 6>(0, 0).copy_from(&ar.d[1]);
        h.fixed_view_mut::<6, NB>(0, 6).copy_from(&ar.b[1]);
        h.fixed_view_mut::<NB, 6>(6, 0)
            .copy_from(&ar.b[1].transpose());
        h.fixed_view_mut::<NB, NB>(6, 6).copy_from(&ar.e);
        let mut b = SVector::<f64, NL>::zeros();
        b.fixed_rows_mut::<6>(0).copy_from(&(-ar.g[1]));
        b.fixed_rows_mut::<NB>(6).copy_from(&(-ar.ge));
        Prior {
            h,
            b,
            lin: stack(&pair[1].x, w),
        }
    }

    /// A chain of states of one flight, folded both ways from the same
    /// prior, in each segment (0: spin 0 only; 1 and 2: the prior also
    /// couples the earlier spins): the priors agree to round-off.
    #[test]
    fn matches_the_general_fold() {
        let cams = [Some(camera())];
        let m = Model::default();
        let w: Border = [
            Vec3::new(-150.0, 60.0, 20.0),
            Vec3::new(-80.0, 30.0, 5.0),
            Vec3::new(-40.0, 10.0, 2.0),
            Vec3::new(0.95, 0.0175, 0.6),
        ];
        for seg in 0..3u8 {
            // A prior with the border coupled up to segment seg's spin
            // (from the first bounce on, the court's constants too).
            let mut h = SMatrix::<f64, NL, NL>::zeros();
            let k = 6 + border_offset(seg as usize) + 3;
            for i in 0..k {
                for j in 0..k {
                    h[(i, j)] = 0.3 / (1.0 + (i as f64 - j as f64).abs());
                }
                h[(i, i)] += 50.0;
            }
            let mut b = SVector::<f64, NL>::zeros();
            for i in 0..k {
                b[i] = 0.1 * i as f64 - 0.4;
            }
            let node = |t: f64, dl: f64| Node {
                t,
                cam: 0,
                px: [640.0 + 3.0 * dl, 500.0 - 2.0 * dl],
                seg,
                x: SVector::<f64, 6>::from_column_slice(&[
                    0.1 + 20.0 * t,
                    -8.0 + 1.0 * t,
                    1.2 + 0.5 * t + dl * 1e-3,
                    20.0,
                    1.0,
                    0.5 - 9.8 * t,
                ]),
            };
            let pair = [node(0.100, 0.3), node(0.1071, -0.2)];
            let mut lin = stack(&pair[0].x, &w);
            lin[1] += 0.01;
            lin[7] -= 2.0;
            let prior = Prior { h, b, lin };
            let want = general(&prior, &pair, &w, &cams, &m);
            let mut got = prior;
            let (pj, pg, _) = projection_normal(&pair[0], cams[0].as_ref().unwrap(), &m).unwrap();
            fold_motion(&mut got, &pair, &w, &(pj, pg), &m).unwrap();
            let scale = want.h.amax();
            assert!(
                (got.h - want.h).amax() < 1e-12 * scale,
                "segment {seg}: H differs by {:e} of {scale:e}",
                (got.h - want.h).amax()
            );
            assert!(
                (got.b - want.b).amax() < 1e-9 * want.b.amax().max(1.0),
                "segment {seg}: b differs by {:e}",
                (got.b - want.b).amax()
            );
            assert_eq!(got.lin, want.lin);
        }
    }
}
