//! The batch smoother with the cameras' poses as variables: the paper's
//! graph in full, each pose X_i held by a prior on its calibration.
//!
//! The online tracker holds the poses fixed (`FgConfig`): six poses would
//! widen the border of its system from 12 to 48, some 16 times the border
//! work per detection, for calibrations good to millimetres. Here, over a
//! whole shot, they are worth it: this is the hindsight solve, and the
//! reference GTSAM is checked against with the same variables.
//!
//! The system is the chain's (states, spins) arrow plus, for each camera, a
//! 6-wide pose block coupled to every state that camera saw. The poses join
//! the spins in the border, now dynamic in size, and the states are
//! eliminated oldest first as in [`super::arrow`].

use super::arrow::{Arrow, Mat6, Vec6, NB};
use super::batch::{self, BatchConfig, BatchResult};
use super::dense;
use super::error::SolveError;
use super::factors::projection;
use super::system::{add_step, build, Border, Context, Model, Node};
use crate::camera::Camera;
use crate::physics::Vec3;
use nalgebra::{DMatrix, DVector, UnitQuaternion};

/// Std of each pose's prior around its calibration.
#[derive(Clone, Copy, Debug)]
pub struct PosePriors {
    pub rotation_rad: f64,
    pub center_m: f64,
}

impl Default for PosePriors {
    fn default() -> Self {
        Self {
            rotation_rad: 1e-3,
            center_m: 5e-3,
        }
    }
}

/// The shot solved with the poses free; also the refined cameras.
#[derive(Clone, Debug)]
pub struct PosedResult {
    pub batch: BatchResult,
    pub cameras: Vec<Option<Camera>>,
}

/// (rotation of `cam` from `anchor`, in the camera frame; centre shift).
pub fn delta(cam: &Camera, anchor: &Camera) -> (Vec3, Vec3) {
    (
        (anchor.rotation.inverse() * cam.rotation).scaled_axis(),
        cam.center - anchor.center,
    )
}

pub fn apply(cam: &Camera, step: &[f64]) -> Camera {
    Camera {
        rotation: cam.rotation
            * UnitQuaternion::from_scaled_axis(Vec3::new(step[0], step[1], step[2])),
        center: cam.center + Vec3::new(step[3], step[4], step[5]),
        ..*cam
    }
}

pub fn prior_cost(cams: &[Option<Camera>], anchors: &[Option<Camera>], p: &PosePriors) -> f64 {
    cams.iter()
        .zip(anchors)
        .filter_map(|(c, a)| Some(delta(c.as_ref()?, a.as_ref()?)))
        .map(|(dw, dc)| {
            0.5 * (dw.norm_squared() / p.rotation_rad.powi(2)
                + dc.norm_squared() / p.center_m.powi(2))
        })
        .sum()
}

/// From the shot solved with poses fixed (`batch::solve`, whose states
/// are consistent with each other), solves poses, states and spins together
/// by Levenberg-Marquardt.
pub fn solve(
    fixed: &BatchResult,
    cams: &[Option<Camera>],
    model: &Model,
    spin_mean: Vec3,
    spin_sigma: f64,
    priors: &PosePriors,
    cfg: &BatchConfig,
) -> Result<PosedResult, SolveError> {
    // Pose blocks: one per camera that has a calibration.
    let index: Vec<Option<usize>> = {
        let mut k = 0;
        cams.iter()
            .map(|c| {
                c.as_ref().map(|_| {
                    k += 1;
                    k - 1
                })
            })
            .collect()
    };
    let np = 6 * index.iter().flatten().count();
    let first = fixed.nodes.first().ok_or(SolveError::NonFinite)?.x;
    let prior = batch::first_prior(&first, &fixed.spins, cfg);
    let cost_of = |ar: &mut Arrow, nodes: &[Node], w: &Border, cams: &[Option<Camera>]| {
        let cx = Context {
            cams,
            model,
            prior: Some(&prior),
            spin_mean,
            spin_sigma,
            anchor: None,
            time_shift: None,
            court: None,
        };
        build(ar, nodes, w, &cx)
    };
    let anchors = cams.to_vec();
    let (mut nodes, mut spins, mut cur) = (fixed.nodes.clone(), fixed.spins, cams.to_vec());
    let mut ar = Arrow::with_capacity(nodes.len());
    let mut cost = cost_of(&mut ar, &nodes, &spins, &cur).ok_or(SolveError::BehindCamera)?
        + prior_cost(&cur, &anchors, priors);
    let mut lambda = cfg.initial_lambda;
    let mut iterations = fixed.iterations;
    for _ in 0..cfg.max_iterations {
        iterations += 1;
        cost_of(&mut ar, &nodes, &spins, &cur).ok_or(SolveError::BehindCamera)?;
        let mut sys = Wide::new(&ar, np);
        sys.add_poses(&nodes, &cur, &anchors, &index, model, priors);
        ar.damp(lambda);
        sys.damp_poses(lambda);
        let Some((dx, dz)) = sys.solve(&ar) else {
            lambda *= 10.0;
            continue;
        };
        let mut trial = nodes.clone();
        for (n, d) in trial.iter_mut().zip(&dx) {
            n.x += d;
        }
        let mut tw = spins;
        add_step(&mut tw, &dz.as_slice()[..NB]);
        let tc: Vec<Option<Camera>> = cur
            .iter()
            .zip(&index)
            .map(|(c, i)| Some(apply(c.as_ref()?, &dz.as_slice()[NB + 6 * (*i)?..])))
            .collect();
        let step = dx.iter().map(|d| d.amax()).fold(dz.amax(), f64::max);
        let tcost =
            cost_of(&mut ar, &trial, &tw, &tc).map(|c| c + prior_cost(&tc, &anchors, priors));
        match batch::judge(tcost, step, &mut cost, &mut lambda) {
            batch::Step::Accepted { done } => {
                (nodes, spins, cur) = (trial, tw, tc);
                if done {
                    break;
                }
            }
            batch::Step::Rejected { give_up: true } => break,
            batch::Step::Rejected { give_up: false } => {}
        }
    }
    Ok(PosedResult {
        batch: BatchResult {
            nodes,
            spins,
            cost,
            iterations,
        },
        cameras: cur,
    })
}

/// A projection's terms in the pose X of its camera, weighted as `build`
/// weighs the projection (robust kernel included): J_L' W J_X (the
/// location's coupling to the pose), J_X' W J_X and J_X' W r.
pub struct PoseTerms {
    pub lp: nalgebra::SMatrix<f64, 3, 6>,
    pub pp: Mat6,
    pub gp: Vec6,
}

pub fn pose_terms(n: &Node, cam: &Camera, m: &Model) -> Option<PoseTerms> {
    let (r, jl) = projection::residual(cam, &n.l(), &n.px)?;
    let s = r.norm() / m.pixel_sigma;
    let w = m.kernel.weight(s) / (m.pixel_sigma * m.pixel_sigma);
    let jx = projection::pose_jacobian(cam, &n.l(), &jl);
    let jxt = jx.transpose();
    Some(PoseTerms {
        lp: jl.transpose() * jx * w,
        pp: jxt * jx * w,
        gp: jxt * r * w,
    })
}

/// The pose part of the system: per state its coupling to the poses
/// (6 x np), the pose block and its gradient.
struct Wide {
    p: Vec<DMatrix<f64>>,
    e: DMatrix<f64>,
    g: DVector<f64>,
    np: usize,
}

impl Wide {
    fn new(ar: &Arrow, np: usize) -> Self {
        Self {
            p: vec![DMatrix::zeros(6, np); ar.n],
            e: DMatrix::zeros(np, np),
            g: DVector::zeros(np),
            np,
        }
    }

    /// The projection factors' pose Jacobians (weighted as `build` weighs
    /// them) and the pose priors.
    fn add_poses(
        &mut self,
        nodes: &[Node],
        cams: &[Option<Camera>],
        anchors: &[Option<Camera>],
        index: &[Option<usize>],
        m: &Model,
        pr: &PosePriors,
    ) {
        for (k, n) in nodes.iter().enumerate() {
            let (Some(cam), Some(i)) = (cams[n.cam as usize].as_ref(), index[n.cam as usize])
            else {
                continue;
            };
            let Some(PoseTerms { lp, pp, gp }) = pose_terms(n, cam, m) else {
                continue;
            };
            let o = 6 * i;
            for a in 0..3 {
                for b in 0..6 {
                    self.p[k][(a, o + b)] += lp[(a, b)];
                }
            }
            for a in 0..6 {
                for b in 0..6 {
                    self.e[(o + a, o + b)] += pp[(a, b)];
                }
                self.g[o + a] -= gp[a];
            }
        }
        for (c, a) in cams.iter().zip(anchors) {
            let (Some(c), Some(a)) = (c, a) else { continue };
            let Some(i) = index[c.id as usize] else {
                continue;
            };
            let (dw, dc) = delta(c, a);
            let (wr, wc) = (pr.rotation_rad.powi(-2), pr.center_m.powi(-2));
            for k in 0..3 {
                self.e[(6 * i + k, 6 * i + k)] += wr;
                self.g[6 * i + k] -= wr * dw[k];
                self.e[(6 * i + 3 + k, 6 * i + 3 + k)] += wc;
                self.g[6 * i + 3 + k] -= wc * dc[k];
            }
        }
    }

    fn damp_poses(&mut self, lambda: f64) {
        for k in 0..self.np {
            self.e[(k, k)] += lambda * self.e[(k, k)].max(1e-9);
        }
    }

    /// Solves the arrow with border (spins, poses): states eliminated
    /// oldest first into the next state and the border.
    fn solve(&self, ar: &Arrow) -> Option<(Vec<Vec6>, DVector<f64>)> {
        let n = ar.n;
        let nb = NB + self.np;
        // Border couplings per state: [spins | poses].
        let border = |i: usize, p: &DMatrix<f64>| {
            let mut b = DMatrix::zeros(6, nb);
            b.view_mut((0, 0), (6, NB)).copy_from(&ar.b[i]);
            b.view_mut((0, NB), (6, self.np)).copy_from(p);
            b
        };
        let mut e = DMatrix::zeros(nb, nb);
        e.view_mut((0, 0), (NB, NB)).copy_from(&ar.e);
        e.view_mut((NB, NB), (self.np, self.np)).copy_from(&self.e);
        let mut ge = DVector::zeros(nb);
        ge.rows_mut(0, NB).copy_from(&ar.ge);
        ge.rows_mut(NB, self.np).copy_from(&self.g);
        let (mut d, mut b, mut g) = (ar.d[0], border(0, &self.p[0]), ar.g[0]);
        let mut back: Vec<(Mat6, Mat6, DMatrix<f64>, Vec6)> = Vec::with_capacity(n);
        for i in 0..n - 1 {
            let l = dense::cholesky(&d)?;
            let mut zc = ar.c[i];
            dense::forward(&l, &mut zc);
            let mut zg = g;
            dense::forward(&l, &mut zg);
            let zb = forward_dyn(&l, &b);
            let zct = zc.transpose();
            d = ar.d[i + 1] - zct * zc;
            let zct_d = DMatrix::from_column_slice(6, 6, zct.as_slice());
            b = border(i + 1, &self.p[i + 1]) - &zct_d * &zb;
            g = ar.g[i + 1] - zct * zg;
            e -= zb.transpose() * &zb;
            ge -= zb.transpose() * DVector::from_column_slice(zg.as_slice());
            back.push((l, zc, zb, zg));
        }
        // The joint (newest state, border) system.
        let m = 6 + nb;
        let mut h = DMatrix::zeros(m, m);
        h.view_mut((0, 0), (6, 6)).copy_from(&d);
        h.view_mut((0, 6), (6, nb)).copy_from(&b);
        h.view_mut((6, 0), (nb, 6)).copy_from(&b.transpose());
        h.view_mut((6, 6), (nb, nb)).copy_from(&e);
        let mut rhs = DVector::zeros(m);
        rhs.rows_mut(0, 6).copy_from(&g);
        rhs.rows_mut(6, nb).copy_from(&ge);
        let sol = h.cholesky()?.solve(&rhs);
        let dz = sol.rows(6, nb).into_owned();
        let mut dx = vec![Vec6::zeros(); n];
        dx[n - 1] = Vec6::from_column_slice(sol.rows(0, 6).as_slice());
        for i in (0..n - 1).rev() {
            let (l, zc, zb, zg) = &back[i];
            let zbdz = zb * &dz;
            let mut x = zg - zc * dx[i + 1] - Vec6::from_column_slice(zbdz.as_slice());
            dense::backward(l, &mut x);
            dx[i] = x;
        }
        Some((dx, dz))
    }
}

/// L^-1 B for a 6 x k dynamic B.
fn forward_dyn(l: &Mat6, b: &DMatrix<f64>) -> DMatrix<f64> {
    let mut z = b.clone();
    for c in 0..z.ncols() {
        for i in 0..6 {
            let mut s = z[(i, c)];
            for k in 0..i {
                s -= l[(i, k)] * z[(k, c)];
            }
            z[(i, c)] = s / l[(i, i)];
        }
    }
    z
}
