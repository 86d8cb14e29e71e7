//! The fixed-lag smoother: the newest N states of a track, Gauss-Newton
//! over all of them at each update, older states folded by Schur complement
//! into a Gaussian prior on (oldest kept state, spins).
//!
//! A detection is placed by its stamp, anywhere inside the window, so
//! out-of-order arrivals within the reorder window are used, not dropped.

use super::arrow::{border_offset, Arrow, Mat6, Vec6, COURT, NB, NL};
use super::error::SolveError;
use super::fold::fold_motion;
use super::system::{
    add_step, build, build_first, projection_normal, stack, Border, Context, CourtPrior, Model,
    Node, Prior,
};
use crate::camera::Camera;
use crate::physics::{
    acceleration, bounce, crosses_court, rk4_step, time_to_contact, BallParams, Mat3, Vec3,
};
use nalgebra::{SMatrix, SVector};
use std::collections::VecDeque;

/// The shortest time between two bounces a flight can have: a ball that
/// leaves the court at v_z leaves it for 2 v_z / g, and one that leaves at
/// under 0.25 m/s (3 mm of rise) is rolling, not flying to a landing. Just
/// after a slow bounce (a launcher's 2 m/s shot coming down at 1.5 m/s)
/// the new segment's velocity rests on a few detections, and without this
/// the smoother would take the ball's first millimetres off the court for
/// a second contact (lfg recording n2_n1, shot 5: a second bounce 26 ms
/// after the first, then the track lost).
pub const MIN_BOUNCE_INTERVAL_S: f64 = 2.0 * 0.25 / 9.81;

/// Moves (L, V) forward by dt under spin w (one RK4 step, dt a few ms at
/// most); reports a ground crossing on the way with the bounce applied.
pub fn propagate(x: &Vec6, w: &Vec3, dt: f64, params: &BallParams) -> (Vec6, Option<Vec3>) {
    let l = x.fixed_rows::<3>(0).into_owned();
    let v = x.fixed_rows::<3>(3).into_owned();
    let (l1, v1) = rk4_step(&l, &v, w, dt, params);
    let mut out = Vec6::zeros();
    if crosses_court(l1.z, v.z, dt, params) {
        // To the contact, the bounce, then straight on for the rest of the
        // step (a few ms: the bounce factor relates the states the same way).
        let tau = time_to_contact(&l, &v, dt, params);
        let (lc, vc) = rk4_step(&l, &v, w, tau, params);
        let (vb, wb) = bounce(&vc, w, params);
        out.fixed_rows_mut::<3>(0)
            .copy_from(&(lc + vb * (dt - tau)));
        out.fixed_rows_mut::<3>(3).copy_from(&vb);
        return (out, Some(wb));
    }
    out.fixed_rows_mut::<3>(0).copy_from(&l1);
    out.fixed_rows_mut::<3>(3).copy_from(&v1);
    (out, None)
}

pub struct Smoother {
    pub nodes: Vec<Node>,
    pub spins: Border,
    prior: Prior,
    arrow: Arrow,
    marg: Arrow,
    /// States kept (N).
    pub window: usize,
    /// Estimated (time, position) of the first and second bounce, once
    /// their straddling states have been seen.
    pub bounces: [Option<(f64, Vec3)>; 2],
    pub spin_mean: Vec3,
    pub spin_sigma: f64,
    /// The prior on the court's constants, where the model learns them.
    pub court: CourtPrior,
    /// The newest marginalised states (at most `refold.history`) and the
    /// prior on the oldest of them: what the window's prior is folded from,
    /// kept so it can be folded again at the current spins.
    hist: VecDeque<Folded>,
    base: Prior,
    /// Border the window's prior was last folded around.
    w_ref: Border,
    since_refold: usize,
    /// A re-fold under way: the next kept state to fold into `job_prior`,
    /// the prior so far.
    job: Option<usize>,
    job_prior: Prior,
    pub refold: Refold,
    /// Re-folds done since the track started (diagnostics).
    pub refolds: usize,
}

/// Normal equations of a projection factor on its location: (J^T W J,
/// J^T W r).
type Normal3 = (Mat3, Vec3);

/// A marginalised state and its projection factor.
#[derive(Clone, Copy, Debug)]
struct Folded {
    node: Node,
    proj: Normal3,
}

/// When to fold the marginalised states again.
///
/// A state is folded into the prior with the motion factor's Jacobians at
/// the spin estimate of the moment. Early in a flight, with no spin prior,
/// that estimate is near zero, where the lift's 1/(1+2S) is about twice its
/// value at 50 Hz, so the prior overstates what those states say about the
/// spin and holds it back. Once the spin has moved by `spin_hz` since the
/// last fold, and at most every `min_gap` detections, the newest `history`
/// marginalised states are folded again, oldest first, at the current
/// spins, `chunk` of them per detection (`fold::fold_motion`, about 5,600
/// instructions each) so no detection pays for all; the window's prior is
/// replaced when the re-fold has caught up. States older than `history`
/// stay folded as they were, which keeps memory (a state and its projection
/// factor each) and the cost bounded.
///
/// How often and how completely it re-folds is what separates the smoother
/// from a full relinearising smoother (GTSAM's iSAM2): with every state
/// re-folded every 5 detections, ballrig given the detections iSAM2 gets
/// matches it at every stage on both fixtures (bench/gtsam_compare.py), and
/// the second landing's stage 2 is where staleness shows first (with
/// 256 states, 0.5 Hz, every 100 and 16 per detection it is 8 mm worse on
/// the default fixture than with the defaults here). The tracker
/// runs the step after each statement (`Tracker::idle`), so it is not in
/// the detection's compute.
#[derive(Clone, Copy, Debug)]
pub struct Refold {
    pub history: usize,
    pub spin_hz: f64,
    pub min_gap: usize,
    /// Kept states re-folded per detection.
    pub chunk: usize,
}

impl Default for Refold {
    fn default() -> Self {
        Self {
            history: 2000,
            spin_hz: 0.1,
            min_gap: 20,
            chunk: 24,
        }
    }
}

impl Smoother {
    pub fn new(window: usize) -> Self {
        Self {
            nodes: Vec::with_capacity(window + 2),
            spins: [Vec3::zeros(); 4],
            prior: Prior {
                h: SMatrix::zeros(),
                b: SVector::zeros(),
                lin: SVector::zeros(),
            },
            arrow: Arrow::with_capacity(window + 2),
            marg: Arrow::with_capacity(2),
            window,
            bounces: [None; 2],
            spin_mean: Vec3::zeros(),
            spin_sigma: 1.0,
            court: CourtPrior {
                mean: Vec3::zeros(),
                info: Mat3::identity(),
            },
            hist: VecDeque::with_capacity(Refold::default().history + 1),
            base: Prior {
                h: SMatrix::zeros(),
                b: SVector::zeros(),
                lin: SVector::zeros(),
            },
            w_ref: [Vec3::zeros(); 4],
            since_refold: 0,
            job: None,
            job_prior: Prior {
                h: SMatrix::zeros(),
                b: SVector::zeros(),
                lin: SVector::zeros(),
            },
            refold: Refold::default(),
            refolds: 0,
        }
    }

    /// Sets the re-fold policy; sizes the history once (not per track).
    pub fn with_refold(mut self, refold: Refold) -> Self {
        self.hist = VecDeque::with_capacity(refold.history + 1);
        self.refold = refold;
        self
    }

    /// Starts a track from initialised nodes (sorted by time), with a prior
    /// of std `sigma_l` (m) and `sigma_v` (m/s) on the first state and
    /// `court` on the court's constants (whose mean starts the border's
    /// court block).
    #[allow(clippy::too_many_arguments)] // the track's priors, one by one
    pub fn start(
        &mut self,
        nodes: &[Node],
        spins: Border,
        sigma_l: f64,
        sigma_v: f64,
        spin_mean: Vec3,
        spin_sigma: f64,
        court: CourtPrior,
    ) {
        self.nodes.clear();
        self.nodes.extend_from_slice(nodes);
        let mut spins = spins;
        spins[COURT] = court.mean;
        self.spins = spins;
        self.bounces = [None; 2];
        self.spin_mean = spin_mean;
        self.spin_sigma = spin_sigma;
        self.court = court;
        let mut h = SMatrix::<f64, NL, NL>::zeros();
        for k in 0..3 {
            h[(k, k)] = 1.0 / (sigma_l * sigma_l);
            h[(k + 3, k + 3)] = 1.0 / (sigma_v * sigma_v);
        }
        self.prior = Prior {
            h,
            b: SVector::zeros(),
            lin: stack(&nodes[0].x, &spins),
        };
        self.base = self.prior;
        self.hist.clear();
        self.w_ref = spins;
        self.since_refold = 0;
        self.job = None;
        self.refolds = 0;
    }

    pub fn newest(&self) -> &Node {
        self.nodes.last().expect("a started track has nodes")
    }

    /// Marginal covariance of the newest state from the last solve.
    pub fn newest_cov(&self) -> Mat6 {
        self.arrow.last_state_cov().unwrap_or_else(Mat6::identity)
    }

    /// Marginal covariance of the border (laid out by
    /// [`border_offset`]) from the last solve.
    pub fn spin_cov(&self) -> Option<SMatrix<f64, NB, NB>> {
        self.arrow
            .last_cov()
            .map(|c| c.fixed_view::<NB, NB>(6, 6).into_owned())
    }

    /// The court's constants after the last solve, as a prior for the
    /// session's next flight: their estimate and marginal information;
    /// None when the last solve left no definite covariance.
    pub fn court_posterior(&self) -> Option<CourtPrior> {
        let o = 6 + border_offset(COURT);
        let cov = self.arrow.last_cov()?.fixed_view::<3, 3>(o, o).into_owned();
        let info = cov.try_inverse()?;
        let mean = self.spins[COURT];
        let finite = info.iter().chain(mean.iter()).all(|v| v.is_finite());
        (finite && info.cholesky().is_some()).then_some(CourtPrior { mean, info })
    }

    /// Gauss-Newton, at most `iters` iterations, stopping once the step is
    /// below 0.1 mm / 1 mm/s.
    pub fn solve(
        &mut self,
        cams: &[Option<Camera>],
        model: &Model,
        iters: usize,
    ) -> Result<(), SolveError> {
        for _ in 0..iters {
            let cx = Context {
                cams,
                model,
                prior: Some(&self.prior),
                spin_mean: self.spin_mean,
                spin_sigma: self.spin_sigma,
                anchor: None,
                time_shift: None,
                court: Some(&self.court),
            };
            build(&mut self.arrow, &self.nodes, &self.spins, &cx)
                .ok_or(SolveError::BehindCamera)?;
            self.arrow
                .solve()
                .map_err(|_| SolveError::NotPositiveDefinite)?;
            let mut biggest = 0.0f64;
            for (n, dx) in self.nodes.iter_mut().zip(&self.arrow.dx) {
                n.x += dx;
                biggest = biggest.max(dx.amax());
            }
            add_step(&mut self.spins, self.arrow.dw.as_slice());
            if !self.nodes.iter().all(|n| n.x.iter().all(|v| v.is_finite()))
                || !self.arrow.dw.iter().all(|v| v.is_finite())
            {
                return Err(SolveError::NonFinite);
            }
            if biggest < 1e-4 {
                break;
            }
        }
        self.update_bounces(&model.params);
        Ok(())
    }

    fn update_bounces(&mut self, params: &BallParams) {
        for pair in self.nodes.windows(2) {
            let (a, b) = (&pair[0], &pair[1]);
            if b.seg > a.seg && (a.seg as usize) < 2 {
                let tau = time_to_contact(&a.l(), &a.v(), b.t - a.t, params);
                let mut p = a.l() + a.v() * tau;
                p.z = params.contact_z();
                self.bounces[a.seg as usize] = Some((a.t + tau, p));
                return;
            }
        }
        // The straddling states have been marginalised: for a while longer
        // the oldest state after the bounce, still being refined, locates it
        // better than the frozen straddle did (model error over <= 30 ms
        // back is ~1 mm).
        let first = self.nodes[0];
        let s = first.seg as usize;
        if s == 0 || s > 2 {
            return;
        }
        let Some((tb, _)) = self.bounces[s - 1] else {
            return;
        };
        if first.t - tb > 0.03 {
            return;
        }
        let (l, v) = (first.l(), first.v());
        let g = params.gravity;
        let disc = v.z * v.z + 2.0 * g * (l.z - params.contact_z());
        if disc < 0.0 {
            return;
        }
        let tau = (-v.z + disc.sqrt()) / g;
        let a = acceleration(&v, &self.spins[s], params);
        let mut p = l - v * tau + a * (0.5 * tau * tau);
        p.z = params.contact_z();
        self.bounces[s - 1] = Some((first.t - tau, p));
    }

    /// Index at which a state at time t belongs (after any equal stamps).
    pub fn position(&self, t: f64) -> usize {
        self.nodes.partition_point(|n| n.t <= t)
    }

    /// Places a detection by its stamp, initialised from the state before
    /// it; opens a new spin segment when the ball crosses the ground in
    /// between. Returns false when it would open a fourth segment.
    pub fn insert(&mut self, t: f64, cam: u8, px: [f64; 2], params: &BallParams) -> bool {
        let at = self.position(t);
        debug_assert!(at > 0, "callers refuse states older than the window");
        let prev = self.nodes[at - 1];
        let s = prev.seg as usize;
        let (x, crossed) = propagate(&prev.x, &self.spins[s], t - prev.t, params);
        let next_seg = self.nodes.get(at).map(|n| n.seg);
        let seg = match (crossed, next_seg) {
            // Between two states of one segment: stay in it.
            (_, Some(ns)) if ns == prev.seg => prev.seg,
            // Just before a known bounce: before or after it by its time.
            (_, Some(ns)) => {
                if self.bounces[s].is_some_and(|(tb, _)| t >= tb) {
                    ns
                } else {
                    prev.seg
                }
            }
            // Not a second contact this soon after the last: the ball is
            // still rising off the court (see MIN_BOUNCE_INTERVAL_S).
            (Some(_), None)
                if s >= 1
                    && self.bounces[s - 1]
                        .is_some_and(|(tb, _)| t - tb < MIN_BOUNCE_INTERVAL_S) =>
            {
                prev.seg
            }
            (Some(wb), None) => {
                if s + 1 >= 3 {
                    return false;
                }
                self.spins[s + 1] = wb;
                prev.seg + 1
            }
            (None, None) => prev.seg,
        };
        let x = if seg == prev.seg && crossed.is_some() {
            // Kept before the bounce: do not carry the bounced velocity.
            let mut d = prev.x;
            let v = prev.v();
            let mut l = d.fixed_rows_mut::<3>(0);
            l += v * (t - prev.t);
            d
        } else {
            x
        };
        self.nodes.insert(at, Node { t, cam, px, seg, x });
        true
    }

    /// Folds the oldest state into the prior while the window is over N.
    pub fn marginalize(
        &mut self,
        cams: &[Option<Camera>],
        model: &Model,
    ) -> Result<Option<Node>, SolveError> {
        if self.nodes.len() <= self.window {
            return Ok(None);
        }
        let pair = [self.nodes[0], self.nodes[1]];
        // The state's projection factor, fixed once it leaves the window:
        // kept with it for the re-folds.
        let cam = cams
            .get(pair[0].cam as usize)
            .and_then(Option::as_ref)
            .ok_or(SolveError::BehindCamera)?;
        let proj = projection_normal(&pair[0], cam, model).ok_or(SolveError::BehindCamera)?;
        let proj = (proj.0, proj.1);
        fold(
            &mut self.marg,
            &self.spins,
            &mut self.prior,
            &pair,
            &proj,
            cams,
            model,
        )?;
        let gone = self.nodes.remove(0);
        self.hist.push_back(Folded { node: gone, proj });
        if self.hist.len() > self.refold.history {
            // The oldest kept state leaves for good: into the base prior.
            let pair = [self.hist[0].node, self.hist[1].node];
            let proj = self.hist[0].proj;
            fold(
                &mut self.marg,
                &self.spins,
                &mut self.base,
                &pair,
                &proj,
                cams,
                model,
            )?;
            self.hist.pop_front();
            // A re-fold under way has either not reached that state (it
            // then starts from the new base) or has it folded already.
            match self.job {
                Some(0) => self.job_prior = self.base,
                Some(k) => self.job = Some(k - 1),
                None => {}
            }
        }
        Ok(Some(gone))
    }

    /// Folds the kept states again at the current spins when the spins
    /// have moved since the last fold (see [`Refold`]), `chunk` states per
    /// call so no single detection pays for all of them; the window's prior
    /// is replaced once the re-fold has caught up with it. Returns whether
    /// a re-fold completed.
    pub fn maybe_refold(
        &mut self,
        cams: &[Option<Camera>],
        model: &Model,
    ) -> Result<bool, SolveError> {
        self.since_refold += 1;
        if self.job.is_none() {
            let moved = self.spins[..COURT]
                .iter()
                .zip(&self.w_ref)
                .map(|(a, b)| (a - b).norm())
                .fold(0.0, f64::max);
            if self.hist.is_empty()
                || self.since_refold < self.refold.min_gap
                || moved < self.refold.spin_hz * crate::physics::HZ
            {
                return Ok(false);
            }
            self.job = Some(0);
            self.job_prior = self.base;
            self.w_ref = self.spins;
            self.since_refold = 0;
        }
        let Some(mut k) = self.job else {
            return Ok(false);
        };
        let end = (k + self.refold.chunk).min(self.hist.len());
        while k < end {
            let next = if k + 1 < self.hist.len() {
                self.hist[k + 1].node
            } else {
                self.nodes[0]
            };
            let (pair, proj) = ([self.hist[k].node, next], self.hist[k].proj);
            let prior = &mut self.job_prior;
            fold(
                &mut self.marg,
                &self.spins,
                prior,
                &pair,
                &proj,
                cams,
                model,
            )?;
            k += 1;
        }
        if k == self.hist.len() {
            self.prior = self.job_prior;
            self.job = None;
            self.refolds += 1;
            return Ok(true);
        }
        self.job = Some(k);
        Ok(false)
    }
}

/// Replaces `prior`, on (pair[0], spins), by the prior on (pair[1], spins)
/// left by eliminating pair[0], linearised at the current estimates;
/// unchanged on an error. `proj` is pair[0]'s projection factor
/// ([`projection_normal`]); `marg` is the two-state system's storage.
fn fold(
    marg: &mut Arrow,
    spins: &Border,
    prior: &mut Prior,
    pair: &[Node; 2],
    proj: &Normal3,
    cams: &[Option<Camera>],
    model: &Model,
) -> Result<(), SolveError> {
    if pair[1].seg == pair[0].seg {
        return fold_motion(prior, pair, spins, proj, model);
    }
    // A bounce between the two: the general path.
    let cx = Context {
        cams,
        model,
        prior: Some(prior),
        // Unused: the fold adds no spin prior (it stays in every solve).
        spin_mean: Vec3::zeros(),
        spin_sigma: 1.0,
        anchor: None,
        time_shift: None,
        court: None,
    };
    build_first(marg, pair, spins, &cx).ok_or(SolveError::BehindCamera)?;
    marg.eliminate_first()
        .map_err(|_| SolveError::NotPositiveDefinite)?;
    let mut h = SMatrix::<f64, NL, NL>::zeros();
    h.fixed_view_mut::<6, 6>(0, 0).copy_from(&marg.d[1]);
    h.fixed_view_mut::<6, NB>(0, 6).copy_from(&marg.b[1]);
    h.fixed_view_mut::<NB, 6>(6, 0)
        .copy_from(&marg.b[1].transpose());
    h.fixed_view_mut::<NB, NB>(6, 6).copy_from(&marg.e);
    // Symmetrise: elimination round-off would otherwise accumulate.
    prior.h = (h + h.transpose()) * 0.5;
    prior.b.fixed_rows_mut::<6>(0).copy_from(&(-marg.g[1]));
    prior.b.fixed_rows_mut::<NB>(6).copy_from(&(-marg.ge));
    prior.lin = stack(&pair[1].x, spins);
    Ok(())
}
