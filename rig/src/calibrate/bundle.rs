//! The joint bundle adjustment that finishes `ballrig calibrate`: every
//! flight's states and spins and every camera's pose in one sparse
//! least-squares problem, solved by Levenberg-Marquardt with faer's sparse
//! Cholesky.
//!
//! The factors are the tracker's (`fg::system::build`: projection with its
//! robust kernel, location, aerodynamic, bounce, the first state's weak
//! prior, the spin priors) plus each projection's Jacobian in its camera's
//! pose (`fg::poses::pose_terms`) and a prior on each pose around its
//! anchor. Optionally each camera's clock: a camera whose clock is d
//! ahead saw the ball at L - V d (`fg::system::add_projection_shifted`),
//! d held near 0 by a prior, one camera's held at 0 (a common offset of
//! every clock changes nothing: the physics is the same at any time).
//! Optionally each flight's own drag coefficient and lift scale, held near
//! the model's by the ball file's sigmas: a flight whose ball drags less
//! than the model says is otherwise fitted by states that run ahead of its
//! detections, and the cameras' clocks take up the difference.
//! The gauge: the court, z = 0 in the levelled world, enters
//! through the bounce factors (a bounce happens at the ball's contact
//! height), so height and tilt are fixed by the bounces; the horizontal
//! position and heading by the pose priors.
//!
//! The unknowns are ordered flight by flight (its states, then its border,
//! then its two coefficients where adjusted) and the poses last; the normal matrix's lower
//! triangle is assembled from each flight's blocks (`fg::arrow::Arrow`)
//! and the pose couplings, and faer orders and factors it.

use ballrig_estimator::camera::Camera;
use ballrig_estimator::fg::arrow::{border_offset, Arrow, NB};
use ballrig_estimator::fg::batch::{first_prior, judge, BatchConfig, Step};
use ballrig_estimator::fg::factors::projection;
use ballrig_estimator::fg::poses::{apply, pose_terms, prior_cost, PosePriors, PoseTerms};
use ballrig_estimator::fg::system::{
    add_step, build, motion_terms, Border, Context, Model, Node, Prior,
};
use ballrig_estimator::physics::Vec3;
use faer::prelude::Solve;
use faer::sparse::{SparseColMat, Triplet};

/// One flight as the batch smoother left it.
#[derive(Clone, Debug)]
pub struct Flight {
    pub nodes: Vec<Node>,
    pub spins: Border,
    pub spin_mean: Vec3,
    pub spin_sigma: f64,
}

impl Flight {
    /// The tracker's factors over this flight, as the batch smoother
    /// builds them.
    fn context<'a>(
        &self,
        cams: &'a [Option<Camera>],
        model: &'a Model,
        prior: &'a Prior,
        clocks: &'a Clocks,
    ) -> Context<'a> {
        Context {
            cams,
            model,
            prior: Some(prior),
            spin_mean: self.spin_mean,
            spin_sigma: self.spin_sigma,
            anchor: None,
            time_shift: clocks.shift.as_deref(),
            court: None,
        }
    }
}

/// The cameras' clocks in the adjustment, by camera id: how far (s) each
/// is ahead of the nodes' times, and its prior's std (s; 0 holds it);
/// `shift` None where clocks are not adjusted.
#[derive(Clone, Debug, Default)]
pub struct Clocks {
    pub shift: Option<Vec<f64>>,
    pub sigma: Vec<f64>,
}

impl Clocks {
    /// Clocks adjusted under these priors (by camera id), from 0.
    pub fn adjusted(sigma: Vec<f64>) -> Self {
        Clocks {
            shift: Some(vec![0.0; sigma.len()]),
            sigma,
        }
    }

    /// Per camera: the pose's 6 unknowns, and the clock's.
    fn per_camera(&self) -> usize {
        if self.shift.is_some() {
            7
        } else {
            6
        }
    }

    fn prior_cost(&self) -> f64 {
        let Some(shift) = &self.shift else {
            return 0.0;
        };
        shift
            .iter()
            .zip(&self.sigma)
            .filter(|(_, s)| **s > 0.0)
            .map(|(d, s)| 0.5 * (d / s).powi(2))
            .sum()
    }
}

/// Each flight's drag coefficient and lift scale in the adjustment: the
/// std of their priors around the model's values; None holds them there.
#[derive(Clone, Copy, Debug, Default)]
pub struct Coefficients {
    pub sigma: Option<[f64; 2]>,
}

/// A flight's (C_D, lift scale) as offsets from the model's.
type Coef = [f64; 2];

impl Coefficients {
    /// Unknowns per flight.
    fn per_flight(&self) -> usize {
        if self.sigma.is_some() {
            2
        } else {
            0
        }
    }

    fn prior_cost(&self, d: &[Coef]) -> f64 {
        let Some(sigma) = self.sigma else { return 0.0 };
        d.iter()
            .flat_map(|d| (0..2).map(move |k| 0.5 * (d[k] / sigma[k]).powi(2)))
            .sum()
    }

    /// The model of a flight whose coefficients are `d` from the model's.
    fn model(model: &Model, d: &Coef) -> Model {
        let mut m = *model;
        m.params.c_d += d[0];
        m.params.lift_scale += d[1];
        m
    }
}

/// What the adjustment did.
#[derive(Clone, Debug)]
pub struct Adjusted {
    pub flights: Vec<Flight>,
    pub cameras: Vec<Option<Camera>>,
    /// Each camera's clock shift (s, by id) where clocks were adjusted.
    pub clocks: Option<Vec<f64>>,
    /// The clocks' covariance at the solution (s^2, by id both ways; 0
    /// where a camera has no clock unknown), where clocks were adjusted.
    pub clock_covariance: Option<Vec<Vec<f64>>>,
    /// Each flight's (C_D, lift scale) where they were adjusted.
    pub coefficients: Option<Vec<[f64; 2]>>,
    pub cost_before: f64,
    pub cost: f64,
    pub iterations: usize,
    /// Unknowns, and the normal matrix's stored (lower-triangle) entries.
    pub unknowns: usize,
    pub nonzeros: usize,
}

/// Why it could not run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum BundleError {
    #[error("no flight to adjust")]
    Empty,
    #[error("a state is behind its camera with the starting calibration")]
    BehindCamera,
}

struct Layout {
    /// First unknown of each flight (its states, then its border, then
    /// its coefficients).
    flight: Vec<usize>,
    per_flight: usize,
    /// First unknown of each camera's pose (cameras with a calibration).
    pose: Vec<Option<usize>>,
    n: usize,
}

impl Layout {
    fn new(
        flights: &[Flight],
        cams: &[Option<Camera>],
        per_camera: usize,
        per_flight: usize,
    ) -> Self {
        let mut at = 0;
        let flight = flights
            .iter()
            .map(|f| {
                let o = at;
                at += 6 * f.nodes.len() + NB + per_flight;
                o
            })
            .collect();
        let pose = cams
            .iter()
            .map(|c| {
                c.as_ref().map(|_| {
                    at += per_camera;
                    at - per_camera
                })
            })
            .collect();
        Layout {
            flight,
            per_flight,
            pose,
            n: at,
        }
    }

    /// First unknown of flight k's coefficients, where adjusted.
    fn coefficients(&self, k: usize, f: &Flight) -> Option<usize> {
        (self.per_flight > 0).then(|| self.flight[k] + 6 * f.nodes.len() + NB)
    }
}

/// Where the adjustment is: the flights, the cameras, the clocks and each
/// flight's coefficients (from the model's).
#[derive(Clone)]
struct State {
    flights: Vec<Flight>,
    cams: Vec<Option<Camera>>,
    clocks: Clocks,
    coef: Vec<Coef>,
}

/// What holds the adjustment: its priors and its model.
struct Problem<'a> {
    pose_priors: &'a PosePriorSets<'a>,
    priors: Vec<Prior>,
    coefficients: Coefficients,
    model: &'a Model,
    lay: Layout,
}

/// The normal equations H dx = g (H's lower triangle as triplets) and
/// the cost they were linearised at.
struct System {
    h: Vec<Triplet<usize, usize, f64>>,
    diag: Vec<f64>,
    g: Vec<f64>,
    cost: f64,
}

impl System {
    fn new(n: usize) -> Self {
        Self {
            h: Vec::new(),
            diag: vec![0.0; n],
            g: vec![0.0; n],
            cost: 0.0,
        }
    }

    /// Adds block `m` (rows `r0`.., columns `c0`..), which lies in the
    /// lower triangle when r0 > c0; on the diagonal (r0 == c0) only its
    /// lower half is stored.
    fn block<const R: usize, const C: usize>(
        &mut self,
        r0: usize,
        c0: usize,
        m: &nalgebra::SMatrix<f64, R, C>,
    ) {
        for j in 0..C {
            for i in 0..R {
                let (r, c) = (r0 + i, c0 + j);
                if r < c || m[(i, j)] == 0.0 {
                    continue;
                }
                if r == c {
                    self.diag[r] += m[(i, j)];
                }
                self.h.push(Triplet::new(r, c, m[(i, j)]));
            }
        }
    }
}

fn priors_of(flights: &[Flight]) -> Vec<Prior> {
    // Centred where each flight started, as the batch smoother's.
    flights
        .iter()
        .map(|f| first_prior(&f.nodes[0].x, &f.spins, &BatchConfig::default()))
        .collect()
}

/// Priors on the poses: each set of anchors (by camera id) with its std.
pub type PosePriorSets<'a> = [(&'a [Option<Camera>], PosePriors)];

/// A projection's terms in its camera's pose and clock, the ball seen at
/// L - V shift, weighted as `build` weighs it: the state's coupling (dr/dx
/// = [J, -shift J]) to the pose and clock (dr/dshift = -J V), their block
/// and gradient.
type ClockTerms = (
    nalgebra::SMatrix<f64, 6, 7>,
    nalgebra::SMatrix<f64, 7, 7>,
    nalgebra::SVector<f64, 7>,
);

fn clock_terms(n: &Node, cam: &Camera, m: &Model, shift: f64) -> Option<ClockTerms> {
    let l = n.l() - n.v() * shift;
    let (r, jl) = projection::residual(cam, &l, &n.px)?;
    let s = r.norm() / m.pixel_sigma;
    let w = m.kernel.weight(s) / (m.pixel_sigma * m.pixel_sigma);
    let mut jc = nalgebra::SMatrix::<f64, 2, 7>::zeros();
    jc.fixed_view_mut::<2, 6>(0, 0)
        .copy_from(&projection::pose_jacobian(cam, &l, &jl));
    jc.set_column(6, &(-(jl * n.v())));
    let mut js = nalgebra::SMatrix::<f64, 2, 6>::zeros();
    js.fixed_view_mut::<2, 3>(0, 0).copy_from(&jl);
    js.fixed_view_mut::<2, 3>(0, 3).copy_from(&(jl * -shift));
    let jct = jc.transpose();
    Some((js.transpose() * jc * w, jct * jc * w, jct * r * w))
}

/// Linearises everything at `st`; None where a state is behind its
/// camera.
fn assemble(st: &State, pb: &Problem) -> Option<System> {
    let (flights, cams, clocks, lay, model) =
        (&st.flights, &st.cams, &st.clocks, &pb.lay, pb.model);
    let mut sys = System::new(lay.n);
    let mut ar = Arrow::with_capacity(flights.iter().map(|f| f.nodes.len()).max()?);
    for (k, f) in flights.iter().enumerate() {
        let fm = Coefficients::model(model, &st.coef[k]);
        sys.cost += build(
            &mut ar,
            &f.nodes,
            &f.spins,
            &f.context(cams, &fm, &pb.priors[k], clocks),
        )?;
        let o = lay.flight[k];
        let spins = o + 6 * f.nodes.len();
        for (i, n) in f.nodes.iter().enumerate() {
            let si = o + 6 * i;
            sys.block(si, si, &ar.d[i]);
            if i + 1 < f.nodes.len() {
                sys.block(si + 6, si, &ar.c[i].transpose());
            }
            sys.block(spins, si, &ar.b[i].transpose());
            for r in 0..6 {
                sys.g[si + r] += ar.g[i][r];
            }
            let (Some(cam), Some(po)) = (cams[n.cam as usize].as_ref(), lay.pose[n.cam as usize])
            else {
                continue;
            };
            if let Some(shift) = &clocks.shift {
                let Some((lp, pp, gp)) = clock_terms(n, cam, model, shift[n.cam as usize]) else {
                    continue;
                };
                sys.block(po, si, &lp.transpose());
                sys.block(po, po, &pp);
                for r in 0..7 {
                    sys.g[po + r] -= gp[r];
                }
                continue;
            }
            let Some(PoseTerms { lp, pp, gp }) = pose_terms(n, cam, model) else {
                continue;
            };
            sys.block(po, si, &lp.transpose());
            sys.block(po, po, &pp);
            for r in 0..6 {
                sys.g[po + r] -= gp[r];
            }
        }
        sys.block(spins, spins, &ar.e);
        for r in 0..NB {
            sys.g[spins + r] += ar.ge[r];
        }
        if let (Some(ck), Some(sigma)) = (lay.coefficients(k, f), pb.coefficients.sigma) {
            add_coefficients(&mut sys, f, &fm, o, ck, &st.coef[k], &sigma);
        }
    }
    for (anchors, pp) in pb.pose_priors {
        let (wr, wc) = (pp.rotation_rad.powi(-2), pp.center_m.powi(-2));
        for (c, a) in cams.iter().zip(anchors.iter()) {
            let (Some(c), Some(a)) = (c, a) else { continue };
            let Some(po) = lay.pose[c.id as usize] else {
                continue;
            };
            // The rotation's prior linearised as the identity in the
            // camera frame (exact at the anchor, as fg::poses does).
            let (dw, dc) = ballrig_estimator::fg::poses::delta(c, a);
            for k in 0..3 {
                sys.block(po + k, po + k, &nalgebra::SMatrix::<f64, 1, 1>::new(wr));
                sys.g[po + k] -= wr * dw[k];
                sys.block(
                    po + 3 + k,
                    po + 3 + k,
                    &nalgebra::SMatrix::<f64, 1, 1>::new(wc),
                );
                sys.g[po + 3 + k] -= wc * dc[k];
            }
        }
        sys.cost += prior_cost(cams, anchors, pp);
    }
    if let Some(shift) = &clocks.shift {
        for (id, po) in lay.pose.iter().enumerate() {
            let (Some(po), Some(&sigma)) = (po, clocks.sigma.get(id)) else {
                continue;
            };
            // A held clock (sigma 0) by a prior a million times a
            // microsecond's: its unknown stays, its step is nil.
            let w = if sigma > 0.0 { sigma.powi(-2) } else { 1e24 };
            sys.block(po + 6, po + 6, &nalgebra::SMatrix::<f64, 1, 1>::new(w));
            sys.g[po + 6] -= w * shift[id];
        }
        sys.cost += clocks.prior_cost();
    }
    sys.cost += pb.coefficients.prior_cost(&st.coef);
    Some(sys)
}

/// A flight's coefficients (unknowns at `ck`; its states at `o`, its
/// border after them): every motion factor's coupling to them, and their
/// prior around the model's values (the cost of both is `build`'s and
/// `Coefficients::prior_cost`'s). The bounce factors' dependence on them
/// (through the contact's propagation) is left out of the Jacobian.
fn add_coefficients(
    sys: &mut System,
    f: &Flight,
    fm: &Model,
    o: usize,
    ck: usize,
    d: &Coef,
    sigma: &[f64; 2],
) {
    let spins = o + 6 * f.nodes.len();
    let mut h = nalgebra::Matrix2::<f64>::zeros();
    let mut g = nalgebra::Vector2::<f64>::zeros();
    for (i, pair) in f.nodes.windows(2).enumerate() {
        if pair[1].seg != pair[0].seg {
            continue;
        }
        let t = motion_terms(&pair[0], &pair[1], &f.spins, fm);
        let jkt = t.jk.transpose();
        let si = o + 6 * i;
        sys.block(ck, si, &(jkt * t.ja));
        sys.block(ck, si + 6, &(jkt * t.jb));
        sys.block(ck, spins + border_offset(t.seg), &(jkt * t.jw));
        h += jkt * t.jk;
        g -= jkt * t.r;
    }
    for k in 0..2 {
        let w = sigma[k].powi(-2);
        h[(k, k)] += w;
        g[k] -= w * d[k];
        sys.g[ck + k] += g[k];
    }
    sys.block(ck, ck, &h);
}

/// The cost alone at `st`.
fn cost(st: &State, pb: &Problem) -> Option<f64> {
    let mut ar = Arrow::with_capacity(st.flights.iter().map(|f| f.nodes.len()).max()?);
    let mut c: f64 = pb
        .pose_priors
        .iter()
        .map(|(anchors, pp)| prior_cost(&st.cams, anchors, pp))
        .sum::<f64>()
        + st.clocks.prior_cost()
        + pb.coefficients.prior_cost(&st.coef);
    for (k, f) in st.flights.iter().enumerate() {
        let fm = Coefficients::model(pb.model, &st.coef[k]);
        c += build(
            &mut ar,
            &f.nodes,
            &f.spins,
            &f.context(&st.cams, &fm, &pb.priors[k], &st.clocks),
        )?;
    }
    Some(c)
}

/// H with `lambda` Marquardt damping, factored; None where it is not
/// positive definite.
fn factor(
    sys: &System,
    lambda: f64,
    n: usize,
) -> Option<faer::sparse::linalg::solvers::Llt<usize, f64>> {
    let mut h = sys.h.clone();
    h.extend(
        sys.diag
            .iter()
            .enumerate()
            .map(|(i, d)| Triplet::new(i, i, lambda * d.max(1e-9))),
    );
    let m = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &h).ok()?;
    m.sp_cholesky(faer::Side::Lower).ok()
}

/// Solves H dx = g with `lambda` Marquardt damping; None where H is not
/// positive definite.
fn solve(sys: &System, lambda: f64, n: usize) -> Option<Vec<f64>> {
    let llt = factor(sys, lambda, n)?;
    let mut x = faer::Mat::<f64>::from_fn(n, 1, |i, _| sys.g[i]);
    llt.solve_in_place(x.as_mut());
    let x: Vec<f64> = (0..n).map(|i| x[(i, 0)]).collect();
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// The marginal covariance of unknowns `at` (their block of H^-1 at the
/// solution, Gauss-Newton's: the robust kernel's weights as they stand);
/// None where it is not finite or a variance is negative.
fn marginal_covariance(sys: &System, n: usize, at: &[usize]) -> Option<Vec<Vec<f64>>> {
    let llt = factor(sys, 0.0, n)?;
    let mut x = faer::Mat::<f64>::from_fn(n, at.len(), |i, j| f64::from(u8::from(i == at[j])));
    llt.solve_in_place(x.as_mut());
    let m: Vec<Vec<f64>> = at
        .iter()
        .map(|&i| (0..at.len()).map(|j| x[(i, j)]).collect())
        .collect();
    let fine = m.iter().flatten().all(|v| v.is_finite()) && (0..at.len()).all(|k| m[k][k] >= 0.0);
    fine.then_some(m)
}

/// The detections' pixel noise as the adjustment's residuals show it: a
/// robust std (1.4826 times the median absolute residual, u and v pooled,
/// so that false detections and the kernel's outliers do not inflate it)
/// of every state's projection into its camera; None without any.
pub fn pixel_noise(adj: &Adjusted) -> Option<f64> {
    let mut abs: Vec<f64> = Vec::new();
    for n in adj.flights.iter().flat_map(|f| &f.nodes) {
        let Some(Some(cam)) = adj.cameras.get(n.cam as usize) else {
            continue;
        };
        let shift =
            (adj.clocks.as_ref()).map_or(0.0, |s| s.get(n.cam as usize).copied().unwrap_or(0.0));
        if let Some((r, _)) = projection::residual(cam, &(n.l() - n.v() * shift), &n.px) {
            abs.extend([r[0].abs(), r[1].abs()]);
        }
    }
    abs.retain(|a| a.is_finite());
    if abs.is_empty() {
        return None;
    }
    let mid = abs.len() / 2;
    let (_, median, _) = abs.select_nth_unstable_by(mid, f64::total_cmp);
    Some(1.4826 * *median)
}

fn step(st: &State, lay: &Layout, dx: &[f64]) -> State {
    let mut coef = st.coef.clone();
    let flights = st
        .flights
        .iter()
        .enumerate()
        .map(|(k, f)| {
            let o = lay.flight[k];
            let mut f = f.clone();
            for (i, n) in f.nodes.iter_mut().enumerate() {
                for r in 0..6 {
                    n.x[r] += dx[o + 6 * i + r];
                }
            }
            let s = o + 6 * f.nodes.len();
            add_step(&mut f.spins, &dx[s..s + NB]);
            if let Some(ck) = lay.coefficients(k, &f) {
                for (c, x) in coef[k].iter_mut().zip(&dx[ck..ck + 2]) {
                    *c += x;
                }
            }
            f
        })
        .collect();
    let cams = st
        .cams
        .iter()
        .zip(&lay.pose)
        .map(|(c, po)| match (c, po) {
            (Some(c), Some(po)) => Some(apply(c, &dx[*po..*po + 6])),
            (c, _) => *c,
        })
        .collect();
    let mut clocks = st.clocks.clone();
    if let Some(shift) = &mut clocks.shift {
        for (d, po) in shift.iter_mut().zip(&lay.pose) {
            if let Some(po) = po {
                *d += dx[po + 6];
            }
        }
    }
    State {
        flights,
        cams,
        clocks,
        coef,
    }
}

/// Adjusts the flights and the cameras (their poses under `pose_priors`,
/// their clocks where `clocks` says, each flight's coefficients where
/// `coefficients` says) together.
pub fn adjust(
    flights: &[Flight],
    cams: &[Option<Camera>],
    clocks: &Clocks,
    coefficients: Coefficients,
    pose_priors: &PosePriorSets,
    model: &Model,
    cfg: &BatchConfig,
) -> Result<Adjusted, BundleError> {
    if flights.is_empty() || flights.iter().any(|f| f.nodes.is_empty()) {
        return Err(BundleError::Empty);
    }
    let pb = Problem {
        pose_priors,
        priors: priors_of(flights),
        coefficients,
        model,
        lay: Layout::new(
            flights,
            cams,
            clocks.per_camera(),
            coefficients.per_flight(),
        ),
    };
    let mut st = State {
        flights: flights.to_vec(),
        cams: cams.to_vec(),
        clocks: clocks.clone(),
        coef: vec![[0.0; 2]; flights.len()],
    };
    let mut sys = assemble(&st, &pb).ok_or(BundleError::BehindCamera)?;
    let (cost_before, nonzeros) = (sys.cost, sys.h.len());
    let mut cost = sys.cost;
    let mut lambda = cfg.initial_lambda;
    let mut iterations = 0;
    for _ in 0..cfg.max_iterations {
        iterations += 1;
        let Some(dx) = solve(&sys, lambda, pb.lay.n) else {
            lambda *= 10.0;
            if lambda > 1e8 {
                break;
            }
            continue;
        };
        let trial = step(&st, &pb.lay, &dx);
        let amax = dx.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        match judge(self::cost(&trial, &pb), amax, &mut cost, &mut lambda) {
            Step::Accepted { done } => {
                st = trial;
                if done {
                    break;
                }
                sys = assemble(&st, &pb).ok_or(BundleError::BehindCamera)?;
            }
            Step::Rejected { give_up: true } => break,
            Step::Rejected { give_up: false } => {}
        }
    }
    let clock_covariance = match &st.clocks.shift {
        Some(_) => {
            let at: Vec<(usize, usize)> = (pb.lay.pose.iter().enumerate())
                .filter_map(|(id, po)| po.map(|po| (id, po + 6)))
                .collect();
            let sys = assemble(&st, &pb).ok_or(BundleError::BehindCamera)?;
            let cols: Vec<usize> = at.iter().map(|a| a.1).collect();
            marginal_covariance(&sys, pb.lay.n, &cols).map(|m| {
                let n = pb.lay.pose.len();
                let mut out = vec![vec![0.0; n]; n];
                for (j, (a, _)) in at.iter().enumerate() {
                    for (k, (b, _)) in at.iter().enumerate() {
                        out[*a][*b] = m[j][k];
                    }
                }
                out
            })
        }
        None => None,
    };
    let coefficients = coefficients.sigma.map(|_| {
        st.coef
            .iter()
            .map(|d| [model.params.c_d + d[0], model.params.lift_scale + d[1]])
            .collect()
    });
    Ok(Adjusted {
        flights: st.flights,
        cameras: st.cams,
        clocks: st.clocks.shift,
        clock_covariance,
        coefficients,
        cost_before,
        cost,
        iterations,
        unknowns: pb.lay.n,
        nonzeros,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The lower triangle given as blocks, repeated entries summed, with
    /// the damping on the diagonal: faer's solution is the dense one.
    #[test]
    fn the_sparse_solve_is_the_dense_solve_of_the_same_system() {
        let n = 9;
        let mut sys = System::new(n);
        let a = nalgebra::DMatrix::<f64>::from_fn(n, n, |i, j| ((i * 7 + j * 3) % 5) as f64 - 2.0);
        let h = &a * a.transpose() + nalgebra::DMatrix::<f64>::identity(n, n);
        // Each lower entry in two halves, as blocks of two sizes.
        for j in 0..n {
            for i in j..n {
                let half = nalgebra::SMatrix::<f64, 1, 1>::new(h[(i, j)] / 2.0);
                sys.block(i, j, &half);
                sys.block(i, j, &half);
            }
        }
        sys.g = (0..n).map(|i| i as f64 - 4.0).collect();
        let lambda = 0.5;
        let x = solve(&sys, lambda, n).unwrap();
        let mut damped = h.clone();
        for i in 0..n {
            damped[(i, i)] += lambda * h[(i, i)];
        }
        let want = damped
            .cholesky()
            .unwrap()
            .solve(&nalgebra::DVector::from_vec(sys.g.clone()));
        for i in 0..n {
            assert!(
                (x[i] - want[i]).abs() < 1e-9,
                "{i}: {} vs {}",
                x[i],
                want[i]
            );
        }
    }
}
