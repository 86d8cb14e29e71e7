//! Builds the Gauss-Newton system of a chain of states from the factors:
//! whitening by each factor's noise, reweighting by the robust kernel.

use super::arrow::{border_offset, Arrow, Vec6, COURT, NB, NL};
use super::dense::{col, dot, Col};
use super::factors::{aerodynamic, bounce, location, projection};
use super::robust::Kernel;
use crate::camera::Camera;
use crate::physics::{
    acceleration, acceleration_coefficient_jacobian, acceleration_jacobians, BallParams, Mat3, Vec3,
};
use nalgebra::{SMatrix, SVector};

/// Noise and kernel settings of the graph.
#[derive(Clone, Copy, Debug)]
pub struct Model {
    pub params: BallParams,
    /// Pixel noise std, px.
    pub pixel_sigma: f64,
    /// Robust kernel on the whitened projection residual.
    pub kernel: Kernel,
    /// Std of the aerodynamic model's error, m/s^2 (unmodelled forces,
    /// C_D and C_L error): velocity factor sigma = q dt.
    pub accel_sigma: f64,
    /// Floors of the location and velocity sigmas (conditioning at tiny dt).
    pub min_sigma_l: f64,
    pub min_sigma_v: f64,
    /// Bounce factor sigmas: velocity (m/s), spin (rad/s), location (m).
    pub bounce_sigma_v: f64,
    pub bounce_sigma_w: f64,
    pub bounce_sigma_l: f64,
    /// Weak prior on spins with no factor yet, rad/s.
    pub free_spin_sigma: f64,
    /// Prior std of the court's constants (e_0, e_1, mu) when the graph
    /// learns them (the friction-limited bounce: the learnable bounce
    /// factor), centred on `params`' values; None holds them there.
    pub court_sigma: Option<Vec3>,
}

impl Default for Model {
    fn default() -> Self {
        Self {
            params: BallParams::default(),
            pixel_sigma: 1.5,
            kernel: Kernel::Huber(2.5),
            accel_sigma: 4.0,
            min_sigma_l: 1e-4,
            min_sigma_v: 2e-3,
            bounce_sigma_v: 0.4,
            bounce_sigma_w: 40.0,
            bounce_sigma_l: 5e-3,
            free_spin_sigma: 1e3,
            court_sigma: None,
        }
    }
}

impl Model {
    /// Whether the court's constants are variables (a friction-limited
    /// bounce with a prior on them).
    pub fn learns_court(&self) -> bool {
        self.court_sigma.is_some() && self.params.court().is_some()
    }

    /// The ball's constants with the court's at the border's estimate
    /// where the graph learns them.
    pub fn params_at(&self, w: &Border) -> BallParams {
        if self.learns_court() {
            self.params.with_court(&w[COURT])
        } else {
            self.params
        }
    }

    /// The prior on the court's constants before any flight: the ball
    /// file's values and sigmas (identity information where not learned,
    /// which holds variables no factor touches).
    pub fn court_prior(&self) -> CourtPrior {
        match (self.params.court(), self.court_sigma) {
            (Some(mean), Some(s)) => CourtPrior {
                mean,
                info: Mat3::from_diagonal(&s.map(|x| 1.0 / (x * x))),
            },
            (mean, _) => CourtPrior {
                mean: mean.unwrap_or_else(Vec3::zeros),
                info: Mat3::identity(),
            },
        }
    }
}

/// A Gaussian prior on the court's constants (e_0, e_1, mu): the ball
/// file's, or the posterior of the session's flights so far.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CourtPrior {
    pub mean: Vec3,
    pub info: Mat3,
}

/// One state of the chain: a detection's time, camera and pixel, its
/// segment (0 before the first bounce) and its estimate x = (L, V).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Node {
    pub t: f64,
    pub cam: u8,
    pub px: [f64; 2],
    pub seg: u8,
    pub x: Vec6,
}

impl Node {
    pub fn l(&self) -> Vec3 {
        self.x.fixed_rows::<3>(0).into_owned()
    }
    pub fn v(&self) -> Vec3 {
        self.x.fixed_rows::<3>(3).into_owned()
    }
}

/// A Gaussian prior on (first state, spins), linearised at `lin`: it adds
/// H and -(H (x - lin) + b) to the system.
#[derive(Clone, Copy, Debug)]
pub struct Prior {
    pub h: SMatrix<f64, NL, NL>,
    pub b: SVector<f64, NL>,
    pub lin: SVector<f64, NL>,
}

/// The border's variables by block: the spins of segments 0, 1, 2 and, at
/// [`COURT`], the court's constants (e_0, e_1, mu).
pub type Border = [Vec3; 4];

pub fn stack(x: &Vec6, w: &Border) -> SVector<f64, NL> {
    let mut s = SVector::<f64, NL>::zeros();
    s.fixed_rows_mut::<6>(0).copy_from(x);
    for (k, wk) in w.iter().enumerate() {
        s.fixed_rows_mut::<3>(6 + border_offset(k)).copy_from(wk);
    }
    s
}

/// Adds a border step `dw` (laid out as the border, [`border_offset`]).
pub fn add_step(w: &mut Border, dw: &[f64]) {
    for (k, wk) in w.iter_mut().enumerate() {
        let o = border_offset(k);
        *wk += Vec3::new(dw[o], dw[o + 1], dw[o + 2]);
    }
}

/// Adds the prior at node 0.
pub fn add_prior(ar: &mut Arrow, prior: &Prior, x0: &Vec6, w: &Border) -> f64 {
    let d = stack(x0, w) - prior.lin;
    let grad = prior.h * d + prior.b;
    ar.d[0] += prior.h.fixed_view::<6, 6>(0, 0);
    ar.b[0] += prior.h.fixed_view::<6, NB>(0, 6);
    ar.e += prior.h.fixed_view::<NB, NB>(6, 6);
    ar.g[0] -= grad.fixed_rows::<6>(0);
    ar.ge -= grad.fixed_rows::<NB>(6);
    0.5 * d.dot(&(prior.h * d)) + prior.b.dot(&d)
}

/// A node's projection factor as normal equations on its location:
/// (J^T W J, J^T W r, robust cost), or None when the state is behind the
/// camera.
pub(super) fn projection_normal(node: &Node, cam: &Camera, m: &Model) -> Option<(Mat3, Vec3, f64)> {
    let (r, j) = projection::residual(cam, &node.l(), &node.px)?;
    let s = r.norm() / m.pixel_sigma;
    let w = m.kernel.weight(s) / (m.pixel_sigma * m.pixel_sigma);
    let jt = j.transpose();
    Some((jt * j * w, jt * r * w, m.kernel.loss(s)))
}

/// Adds a node's projection factor; returns its robust cost, or None when
/// the state is behind the camera.
pub fn add_projection(
    ar: &mut Arrow,
    i: usize,
    node: &Node,
    cam: &Camera,
    m: &Model,
) -> Option<f64> {
    let (jtj, jtr, cost) = projection_normal(node, cam, m)?;
    let mut d = ar.d[i].fixed_view_mut::<3, 3>(0, 0);
    d += jtj;
    let mut g = ar.g[i].fixed_rows_mut::<3>(0);
    g -= jtr;
    Some(cost)
}

/// [`add_projection`] of a camera whose clock is `shift` (s) ahead of the
/// node's time: it saw the ball at t - shift, L - V shift to first order
/// (the ball moves millimetres in the milliseconds a clock is off), so the
/// projection couples the velocity too. Used where clock offsets are
/// estimated (calibrate's joint adjustment); the tracker has none.
pub fn add_projection_shifted(
    ar: &mut Arrow,
    i: usize,
    node: &Node,
    cam: &Camera,
    m: &Model,
    shift: f64,
) -> Option<f64> {
    let (r, j) = projection::residual(cam, &(node.l() - node.v() * shift), &node.px)?;
    let s = r.norm() / m.pixel_sigma;
    let w = m.kernel.weight(s) / (m.pixel_sigma * m.pixel_sigma);
    let mut jx = SMatrix::<f64, 2, 6>::zeros();
    jx.fixed_view_mut::<2, 3>(0, 0).copy_from(&j);
    jx.fixed_view_mut::<2, 3>(0, 3).copy_from(&(j * -shift));
    let jt = jx.transpose();
    ar.d[i] += jt * jx * w;
    ar.g[i] -= jt * r * w;
    Some(m.kernel.loss(s))
}

/// A factor between states i and i+1: whitened residual and Jacobians
/// wrt x_i, x_{i+1} and up to three border blocks.
pub(super) struct Binary<const M: usize> {
    pub r: SVector<f64, M>,
    pub ja: SMatrix<f64, M, 6>,
    pub jb: SMatrix<f64, M, 6>,
    /// (border block, Jacobian)
    pub jw: [(usize, SMatrix<f64, M, 3>); 3],
    pub nw: usize,
}

impl<const M: usize> Binary<M> {
    fn add(&self, ar: &mut Arrow, i: usize) -> f64 {
        let jat = self.ja.transpose();
        let jbt = self.jb.transpose();
        ar.d[i] += jat * self.ja;
        ar.d[i + 1] += jbt * self.jb;
        ar.c[i] += jat * self.jb;
        ar.g[i] -= jat * self.r;
        ar.g[i + 1] -= jbt * self.r;
        for a in 0..self.nw {
            let (sa, ja) = &self.jw[a];
            let oa = border_offset(*sa);
            let jwt = ja.transpose();
            let mut bi = ar.b[i].fixed_view_mut::<6, 3>(0, oa);
            bi += jat * ja;
            let mut bj = ar.b[i + 1].fixed_view_mut::<6, 3>(0, oa);
            bj += jbt * ja;
            let mut ge = ar.ge.fixed_rows_mut::<3>(oa);
            ge -= jwt * self.r;
            for b in 0..self.nw {
                let (sb, jb) = &self.jw[b];
                let mut e = ar.e.fixed_view_mut::<3, 3>(oa, border_offset(*sb));
                e += jwt * jb;
            }
        }
        0.5 * self.r.norm_squared()
    }
}

fn whiten<const M: usize>(f: &mut Binary<M>, sig: &[f64; M]) {
    // Row k scaled by 1/sig[k], column by column (contiguous storage).
    let w = SVector::<f64, M>::from_fn(|k, _| 1.0 / sig[k]);
    f.r.component_mul_assign(&w);
    for j in 0..6 {
        f.ja.column_mut(j).component_mul_assign(&w);
        f.jb.column_mut(j).component_mul_assign(&w);
    }
    for (_, jw) in &mut f.jw[..f.nw] {
        for j in 0..3 {
            jw.column_mut(j).component_mul_assign(&w);
        }
    }
}

/// Location and aerodynamic factors between two states of one segment.
pub fn add_motion(ar: &mut Arrow, i: usize, n0: &Node, n1: &Node, w: &Border, m: &Model) -> f64 {
    let f = motion(n0, n1, w, m);
    // `Binary::add` with the factor's structure: jb diagonal, one spin.
    let a: [Col; 6] = std::array::from_fn(|j| col(f.ja.column(j).as_slice()));
    let jw: [Col; 3] = std::array::from_fn(|c| col(f.jw[0].1.column(c).as_slice()));
    let r = col(f.r.as_slice());
    let bd: Col = std::array::from_fn(|k| f.jb[(k, k)]);
    let ws = border_offset(f.jw[0].0);
    let (d0, g0, c0, b0) = (&mut ar.d[i], &mut ar.g[i], &mut ar.c[i], &mut ar.b[i]);
    for p in 0..6 {
        for q in p..6 {
            let v = dot(&a[p], &a[q]);
            d0[(p, q)] += v;
            if q != p {
                d0[(q, p)] += v;
            }
        }
        for q in 0..6 {
            c0[(p, q)] += a[p][q] * bd[q];
        }
        g0[p] -= dot(&a[p], &r);
        for c in 0..3 {
            b0[(p, ws + c)] += dot(&a[p], &jw[c]);
        }
    }
    let (d1, g1, b1) = (&mut ar.d[i + 1], &mut ar.g[i + 1], &mut ar.b[i + 1]);
    for p in 0..6 {
        d1[(p, p)] += bd[p] * bd[p];
        g1[p] -= bd[p] * r[p];
        for c in 0..3 {
            b1[(p, ws + c)] += bd[p] * jw[c][p];
        }
    }
    for c in 0..3 {
        for c2 in c..3 {
            let v = dot(&jw[c], &jw[c2]);
            ar.e[(ws + c, ws + c2)] += v;
            if c2 != c {
                ar.e[(ws + c2, ws + c)] += v;
            }
        }
        ar.ge[ws + c] -= dot(&jw[c], &r);
    }
    0.5 * f.r.norm_squared()
}

/// The whitened location and aerodynamic factor between two states of one
/// segment. Its `jb` is diagonal (the identity, whitened) and its one spin
/// Jacobian is on the segment's spin.
pub(super) fn motion(n0: &Node, n1: &Node, w: &Border, m: &Model) -> Binary<6> {
    let s = n0.seg as usize;
    let dt = n1.t - n0.t;
    let (l0, v0, l1, v1) = (n0.l(), n0.v(), n1.l(), n1.v());
    let a = acceleration(&v0, &w[s], &m.params);
    let ja = acceleration_jacobians(&v0, &w[s], &m.params);
    let (rl, dl_dv, dl_dw) = location::residual(&l0, &v0, &l1, &a, &ja, dt);
    let (rv, dv_dv, dv_dw) = aerodynamic::residual(&v0, &v1, &a, &ja, dt);
    let mut f = Binary::<6> {
        r: SVector::zeros(),
        ja: SMatrix::zeros(),
        jb: SMatrix::identity(),
        jw: [
            (s, SMatrix::zeros()),
            (0, SMatrix::zeros()),
            (0, SMatrix::zeros()),
        ],
        nw: 1,
    };
    f.r.fixed_rows_mut::<3>(0).copy_from(&rl);
    f.r.fixed_rows_mut::<3>(3).copy_from(&rv);
    f.ja.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(-Mat3::identity()));
    f.ja.fixed_view_mut::<3, 3>(0, 3).copy_from(&dl_dv);
    f.ja.fixed_view_mut::<3, 3>(3, 3).copy_from(&dv_dv);
    f.jw[0].1.fixed_view_mut::<3, 3>(0, 0).copy_from(&dl_dw);
    f.jw[0].1.fixed_view_mut::<3, 3>(3, 0).copy_from(&dv_dw);
    let (sl, sv) = motion_sigmas(dt, m);
    whiten(&mut f, &[sl, sl, sl, sv, sv, sv]);
    f
}

/// The motion factor's location and velocity sigmas over a step of `dt`.
fn motion_sigmas(dt: f64, m: &Model) -> (f64, f64) {
    let dt = dt.abs();
    (
        (0.5 * m.accel_sigma * dt * dt).max(m.min_sigma_l),
        (m.accel_sigma * dt).max(m.min_sigma_v),
    )
}

/// [`motion`]'s whitened factor with its Jacobian in the ball's C_D and
/// lift scale besides, for an adjustment that estimates each flight's own
/// (`jw` is on border block `seg`, the segment's spin).
pub struct MotionTerms {
    pub r: SVector<f64, 6>,
    pub ja: SMatrix<f64, 6, 6>,
    pub jb: SMatrix<f64, 6, 6>,
    pub jw: SMatrix<f64, 6, 3>,
    pub seg: usize,
    /// d r / d (C_D, lift scale).
    pub jk: SMatrix<f64, 6, 2>,
}

/// The motion factor between two states of one segment as [`MotionTerms`].
pub fn motion_terms(n0: &Node, n1: &Node, w: &Border, m: &Model) -> MotionTerms {
    let f = motion(n0, n1, w, m);
    let dt = n1.t - n0.t;
    let da = acceleration_coefficient_jacobian(&n0.v(), &w[n0.seg as usize], &m.params);
    // r_L = L1 - (L0 + V0 dt + a dt^2 / 2), r_V = V1 - (V0 + a dt).
    let (sl, sv) = motion_sigmas(dt, m);
    let mut jk = SMatrix::<f64, 6, 2>::zeros();
    jk.fixed_view_mut::<3, 2>(0, 0)
        .copy_from(&(da * (-0.5 * dt * dt / sl)));
    jk.fixed_view_mut::<3, 2>(3, 0)
        .copy_from(&(da * (-dt / sv)));
    MotionTerms {
        r: f.r,
        ja: f.ja,
        jb: f.jb,
        jw: f.jw[0].1,
        seg: f.jw[0].0,
        jk,
    }
}

/// The bounce factor between the states that straddle a ground crossing;
/// where the graph learns the court's constants it is the learnable
/// bounce factor, on them too.
pub fn add_bounce(ar: &mut Arrow, i: usize, n0: &Node, n1: &Node, w: &Border, m: &Model) -> f64 {
    bounce_factor(n0, n1, w, m).add(ar, i)
}

/// The whitened bounce factor of [`add_bounce`].
pub(super) fn bounce_factor(n0: &Node, n1: &Node, w: &Border, m: &Model) -> Binary<9> {
    let s = n0.seg as usize;
    let dt = (n1.t - n0.t).max(0.0);
    let (l0, v0, l1, v1) = (n0.l(), n0.v(), n1.l(), n1.v());
    let params = m.params_at(w);
    let tau1 = crate::physics::time_to_contact(&l0, &v0, dt, &params);
    let tau2 = dt - tau1;
    let b = bounce::residual(&l0, &v0, &w[s], &l1, &v1, &w[s + 1], tau1, tau2, &params);
    let id = Mat3::identity();
    let mut f = Binary::<9> {
        r: SVector::zeros(),
        ja: SMatrix::zeros(),
        jb: SMatrix::zeros(),
        jw: [
            (s, SMatrix::zeros()),
            (s + 1, SMatrix::zeros()),
            (COURT, SMatrix::zeros()),
        ],
        nw: if m.learns_court() { 3 } else { 2 },
    };
    f.r.fixed_rows_mut::<3>(0).copy_from(&b.r_l);
    f.r.fixed_rows_mut::<3>(3).copy_from(&b.r_v);
    f.r.fixed_rows_mut::<3>(6).copy_from(&b.r_w);
    f.ja.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-id));
    f.ja.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-id * tau1));
    f.ja.fixed_view_mut::<3, 3>(3, 3).copy_from(&(-b.jac.dv_dv));
    f.ja.fixed_view_mut::<3, 3>(6, 3).copy_from(&(-b.jac.dw_dv));
    f.jb.fixed_view_mut::<3, 3>(0, 0).copy_from(&id);
    f.jb.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-id * tau2));
    f.jb.fixed_view_mut::<3, 3>(3, 3).copy_from(&id);
    f.jw[0]
        .1
        .fixed_view_mut::<3, 3>(3, 0)
        .copy_from(&(-b.jac.dv_dw));
    f.jw[0]
        .1
        .fixed_view_mut::<3, 3>(6, 0)
        .copy_from(&(-b.jac.dw_dw));
    f.jw[1].1.fixed_view_mut::<3, 3>(6, 0).copy_from(&id);
    f.jw[2]
        .1
        .fixed_view_mut::<3, 3>(3, 0)
        .copy_from(&(-b.jac.dv_dc));
    f.jw[2]
        .1
        .fixed_view_mut::<3, 3>(6, 0)
        .copy_from(&(-b.jac.dw_dc));
    let (sl, sv, sw) = (m.bounce_sigma_l, m.bounce_sigma_v, m.bounce_sigma_w);
    whiten(&mut f, &[sl, sl, sl, sv, sv, sv, sw, sw, sw]);
    f
}

/// A unary prior on spin `s`.
pub fn add_spin_prior(ar: &mut Arrow, s: usize, w: &Vec3, mean: &Vec3, sigma: f64) -> f64 {
    let r = super::factors::priors::spin(w, mean);
    let k = 1.0 / (sigma * sigma);
    let o = border_offset(s);
    let mut e = ar.e.fixed_view_mut::<3, 3>(o, o);
    e += Mat3::identity() * k;
    let mut g = ar.ge.fixed_rows_mut::<3>(o);
    g -= r * k;
    0.5 * r.norm_squared() * k
}

/// The prior on the court's constants `c`.
pub fn add_court_prior(ar: &mut Arrow, c: &Vec3, prior: &CourtPrior) -> f64 {
    let r = c - prior.mean;
    let o = border_offset(COURT);
    let mut e = ar.e.fixed_view_mut::<3, 3>(o, o);
    e += prior.info;
    let mut g = ar.ge.fixed_rows_mut::<3>(o);
    g -= prior.info * r;
    0.5 * r.dot(&(prior.info * r))
}

/// Everything a chain needs besides its nodes.
pub struct Context<'a> {
    pub cams: &'a [Option<Camera>],
    pub model: &'a Model,
    pub prior: Option<&'a Prior>,
    pub spin_mean: Vec3,
    pub spin_sigma: f64,
    /// Holds every spin near given values (the batch smoother's first stage).
    pub anchor: Option<(Border, f64)>,
    /// The prior on the court's constants (None: the model's,
    /// [`Model::court_prior`]); it counts once in every solve, like the
    /// hit's spin prior, and is never folded.
    pub court: Option<&'a CourtPrior>,
    /// Per camera id, how far (s) its clock is ahead of the nodes' times
    /// (`add_projection_shifted`); None, as in the tracker, for none.
    pub time_shift: Option<&'a [f64]>,
}

/// Assembles the whole chain; returns its cost, or None when a state is
/// behind its camera (a diverged solve).
pub fn build(ar: &mut Arrow, nodes: &[Node], w: &Border, cx: &Context) -> Option<f64> {
    ar.reset(nodes.len());
    let mut cost = 0.0;
    if let Some(p) = cx.prior {
        cost += add_prior(ar, p, &nodes[0].x, w);
    }
    for (i, n) in nodes.iter().enumerate() {
        let cam = cx.cams.get(n.cam as usize)?.as_ref()?;
        let shift = cx
            .time_shift
            .and_then(|s| s.get(n.cam as usize).copied())
            .unwrap_or(0.0);
        cost += if shift == 0.0 {
            add_projection(ar, i, n, cam, cx.model)?
        } else {
            add_projection_shifted(ar, i, n, cam, cx.model, shift)?
        };
        if i + 1 < nodes.len() {
            let n1 = &nodes[i + 1];
            cost += if n1.seg > n.seg {
                add_bounce(ar, i, n, n1, w, cx.model)
            } else {
                add_motion(ar, i, n, n1, w, cx.model)
            };
        }
    }
    let first = nodes[0].seg as usize;
    let last = nodes[nodes.len() - 1].seg as usize;
    // The hit's spin prior counts once, in every solve (it is not folded
    // into the marginal prior).
    cost += add_spin_prior(ar, 0, &w[0], &cx.spin_mean, cx.spin_sigma);
    for (s, ws) in w.iter().enumerate().take(COURT).skip(1) {
        if s > last || (s < first && cx.prior.is_none()) {
            cost += add_spin_prior(ar, s, ws, ws, cx.model.free_spin_sigma);
        }
    }
    if let Some((anchor, sigma)) = &cx.anchor {
        for s in 0..COURT {
            cost += add_spin_prior(ar, s, &w[s], &anchor[s], *sigma);
        }
    }
    if cx.model.learns_court() {
        let prior = cx.court.copied().unwrap_or_else(|| cx.model.court_prior());
        cost += add_court_prior(ar, &w[COURT], &prior);
    } else {
        // Held: no factor touches the court's block; the identity keeps the
        // system definite and its step zero.
        let mut e =
            ar.e.fixed_view_mut::<3, 3>(border_offset(COURT), border_offset(COURT));
        e += Mat3::identity();
    }
    Some(cost)
}

/// The factors that touch node 0, on a two-node system, for
/// marginalisation (no spin priors: they stay in every solve).
pub fn build_first(ar: &mut Arrow, nodes: &[Node], w: &Border, cx: &Context) -> Option<()> {
    ar.reset(2);
    if let Some(p) = cx.prior {
        add_prior(ar, p, &nodes[0].x, w);
    }
    let cam = cx.cams.get(nodes[0].cam as usize)?.as_ref()?;
    add_projection(ar, 0, &nodes[0], cam, cx.model)?;
    if nodes[1].seg > nodes[0].seg {
        add_bounce(ar, 0, &nodes[0], &nodes[1], w, cx.model);
    } else {
        add_motion(ar, 0, &nodes[0], &nodes[1], w, cx.model);
    }
    Some(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A border with a spin in every segment and a court.
    fn motion_border() -> Border {
        [
            Vec3::new(-40.0, 150.0, 20.0),
            Vec3::new(-10.0, 80.0, 5.0),
            Vec3::new(0.0, 30.0, 2.0),
            Vec3::new(0.95, 0.0175, 0.6),
        ]
    }

    /// Two states 7.1 ms apart in segment `seg`, a ball at 22 m/s.
    fn motion_pair(seg: u8) -> (Node, Node) {
        let node = |t: f64, x: [f64; 6]| Node {
            t,
            cam: 0,
            px: [0.0; 2],
            seg,
            x: Vec6::from_column_slice(&x),
        };
        (
            node(0.2, [1.0, -8.0, 1.4, 22.0, 1.5, 2.0]),
            node(0.2071, [1.156, -7.99, 1.41, 21.9, 1.49, 1.93]),
        )
    }

    /// The motion factor's Jacobian in (C_D, lift scale) is the central
    /// difference of its whitened residual.
    #[test]
    fn the_motion_factor_has_its_residuals_coefficients_jacobian() {
        let m = Model::default();
        let w = motion_border();
        for seg in 0..3u8 {
            let (n0, n1) = motion_pair(seg);
            let t = motion_terms(&n0, &n1, &w, &m);
            let at = |d: [f64; 2]| {
                let mut p = m;
                p.params.c_d += d[0];
                p.params.lift_scale += d[1];
                motion(&n0, &n1, &w, &p).r
            };
            let h = 1e-6;
            for k in 0..2 {
                let mut d = [0.0; 2];
                d[k] = h;
                let up = at(d);
                d[k] = -h;
                let num = (up - at(d)) / (2.0 * h);
                let err = (t.jk.column(k) - num).amax();
                assert!(
                    err < 1e-5 * (1.0 + num.amax()),
                    "segment {seg}, column {k}: {err}"
                );
                assert!(num.amax() > 0.0, "segment {seg}, column {k}: no effect");
            }
            assert_eq!(t.r, motion(&n0, &n1, &w, &m).r);
        }
    }

    /// `add_motion` uses the factor's structure; the general `Binary::add`
    /// of the same factor must give the same system.
    #[test]
    fn add_motion_matches_the_general_add() {
        let m = Model::default();
        let w = motion_border();
        for seg in 0..3u8 {
            let (n0, n1) = motion_pair(seg);
            let (mut fast, mut general) = (Arrow::with_capacity(3), Arrow::with_capacity(3));
            fast.reset(3);
            general.reset(3);
            let c1 = add_motion(&mut fast, 1, &n0, &n1, &w, &m);
            let c2 = motion(&n0, &n1, &w, &m).add(&mut general, 1);
            assert_eq!(c1, c2);
            let tol = 1e-12 * general.d[1].amax();
            for k in 0..3 {
                assert!(
                    (fast.d[k] - general.d[k]).amax() <= tol,
                    "d[{k}], segment {seg}"
                );
                assert!(
                    (fast.c[k] - general.c[k]).amax() <= tol,
                    "c[{k}], segment {seg}"
                );
                assert!(
                    (fast.b[k] - general.b[k]).amax() <= tol,
                    "b[{k}], segment {seg}"
                );
                assert!(
                    (fast.g[k] - general.g[k]).amax() <= tol,
                    "g[{k}], segment {seg}"
                );
            }
            assert!((fast.e - general.e).amax() <= tol, "e, segment {seg}");
            assert!((fast.ge - general.ge).amax() <= tol, "ge, segment {seg}");
            assert!(general.b[1].amax() > 0.0, "the factor touches the spins");
        }
    }

    /// The learnable bounce factor's Jacobian on the court's constants is
    /// its residual's (central differences), sliding and gripping; with the
    /// court held the factor does not touch them.
    #[test]
    fn the_learnable_bounce_factor_has_its_residuals_court_jacobian() {
        use crate::physics::{Bounce, SlipBounce, SLIP_SMOOTH};
        let mut m = Model::default();
        m.params.bounce = Bounce::Slip(SlipBounce {
            e0: 0.9,
            e1: 0.012,
            mu: 0.6,
            smooth: SLIP_SMOOTH,
        });
        m.court_sigma = Some(Vec3::new(0.04, 0.01, 0.06));
        let zc = m.params.contact_z();
        let node = |t: f64, x: [f64; 6], seg: u8| Node {
            t,
            cam: 0,
            px: [0.0; 2],
            seg,
            x: Vec6::from_column_slice(&x),
        };
        let n0 = node(0.1, [5.0, 0.0, zc + 0.008, 20.0, 1.0, -8.0], 0);
        let n1 = node(0.1015, [5.03, 0.0015, zc + 0.004, 15.0, 0.8, 6.2], 1);
        // Flat (it slides) and heavy topspin (it grips).
        for w0 in [Vec3::new(0.0, 20.0, 0.0), Vec3::new(-30.0, 560.0, 10.0)] {
            let w: Border = [
                w0,
                Vec3::new(5.0, 300.0, 0.0),
                Vec3::zeros(),
                m.params.court().unwrap(),
            ];
            let f = bounce_factor(&n0, &n1, &w, &m);
            assert_eq!((f.nw, f.jw[2].0), (3, COURT));
            for k in 0..3 {
                let h = 1e-6;
                let (mut wp, mut wm) = (w, w);
                wp[COURT][k] += h;
                wm[COURT][k] -= h;
                let fd = (bounce_factor(&n0, &n1, &wp, &m).r - bounce_factor(&n0, &n1, &wm, &m).r)
                    / (2.0 * h);
                let an = f.jw[2].1.column(k);
                assert!(
                    (an - fd).amax() <= 1e-5 * (1.0 + fd.amax()),
                    "constant {k}: analytic {an} numeric {fd}"
                );
            }
            assert!(f.jw[2].1.amax() > 0.0, "the bounce depends on its court");
        }
        m.court_sigma = None;
        let w: Border = [Vec3::zeros(), Vec3::zeros(), Vec3::zeros(), Vec3::zeros()];
        assert_eq!(bounce_factor(&n0, &n1, &w, &m).nw, 2);
    }

    /// A shifted projection is the plain one at L - V shift, its gradient
    /// that of its cost (finite differences in L and V), and with no shift
    /// it is `add_projection`.
    #[test]
    fn a_shifted_projection_sees_the_ball_where_it_was_shift_earlier() {
        use crate::camera::{Distortion, Intrinsics};
        let k = Intrinsics::test_1440(Distortion::None);
        let cam = Camera::looking_at(0, k, Vec3::new(-18.0, 0.0, 5.5), Vec3::zeros());
        let m = Model::default();
        let x = Vec6::from_column_slice(&[1.0, -2.0, 1.2, 22.0, 1.5, -4.0]);
        let mut node = Node {
            t: 0.1,
            cam: 0,
            px: [0.0; 2],
            seg: 0,
            x,
        };
        let shift = 0.002;
        let seen = cam.project(&(node.l() - node.v() * shift)).unwrap();
        node.px = [seen[0] + 0.7, seen[1] - 0.4];
        let (mut a, mut b) = (Arrow::with_capacity(1), Arrow::with_capacity(1));
        a.reset(1);
        b.reset(1);
        let cost = |x: &Vec6| {
            let mut ar = Arrow::with_capacity(1);
            ar.reset(1);
            add_projection_shifted(&mut ar, 0, &Node { x: *x, ..node }, &cam, &m, shift).unwrap()
        };
        let c0 = add_projection_shifted(&mut a, 0, &node, &cam, &m, shift).unwrap();
        assert!((c0 - cost(&x)).abs() < 1e-15);
        for r in 0..6 {
            let h = 1e-6;
            let (mut xp, mut xm) = (x, x);
            xp[r] += h;
            xm[r] -= h;
            let fd = (cost(&xp) - cost(&xm)) / (2.0 * h);
            // g holds -J' W r, the negative half-gradient of the cost
            // 1/2 |r|^2 / sigma^2 (the kernel is quadratic this close).
            assert!(
                (fd + a.g[0][r]).abs() < 1e-4 * (1.0 + fd.abs()),
                "{r}: {fd} vs {}",
                -a.g[0][r]
            );
        }
        assert!(
            a.g[0].fixed_rows::<3>(3).amax() > 0.0,
            "the velocity is coupled"
        );
        add_projection_shifted(&mut b, 0, &node, &cam, &m, 0.0).unwrap();
        let mut c = Arrow::with_capacity(1);
        c.reset(1);
        add_projection(&mut c, 0, &node, &cam, &m).unwrap();
        assert!((b.d[0] - c.d[0]).amax() < 1e-12 && (b.g[0] - c.g[0]).amax() < 1e-12);
    }
}
