//! The batch smoother: Levenberg-Marquardt over every state of a shot. The
//! reference the incremental smoother is tested against, and the tool for
//! hindsight truth and spin labels.

use super::arrow::Arrow;
use super::arrow::NL;
use super::error::SolveError;
use super::system::{add_step, build, stack, Border, Context, CourtPrior, Model, Node, Prior};
use crate::camera::Camera;
use crate::physics::Vec3;
use nalgebra::{SMatrix, SVector};

#[derive(Clone, Copy, Debug)]
pub struct BatchConfig {
    pub max_iterations: usize,
    pub initial_lambda: f64,
    /// Weak prior on the first state: std of L (m) and V (m/s).
    pub first_sigma_l: f64,
    pub first_sigma_v: f64,
}

impl Default for BatchConfig {
    fn default() -> Self {
        Self {
            max_iterations: 50,
            initial_lambda: 1.0,
            first_sigma_l: 1.0,
            first_sigma_v: 10.0,
        }
    }
}

#[derive(Clone, Debug)]
pub struct BatchResult {
    pub nodes: Vec<Node>,
    pub spins: Border,
    pub cost: f64,
    pub iterations: usize,
}

/// Solves the whole chain from its initial estimates (e.g. the incremental
/// tracker's). The segments of the nodes are taken as given.
///
/// Two stages: first with every spin held near its initial value, which
/// makes the states consistent with each other (a fixed-lag smoother's
/// history is not: each state was last updated at a different time), then
/// free. Started free, LM can trade a wrong spin for the inconsistencies and
/// settle in a worse minimum.
pub fn solve(
    nodes: &[Node],
    spins: Border,
    cams: &[Option<Camera>],
    model: &Model,
    spin_mean: Vec3,
    spin_sigma: f64,
    cfg: &BatchConfig,
) -> Result<BatchResult, SolveError> {
    solve_with_court(nodes, spins, cams, model, spin_mean, spin_sigma, None, cfg)
}

/// [`solve`] with the prior on the court's constants a track started from
/// (`TrackRecord::court`; None: the model's), where the model learns them.
#[allow(clippy::too_many_arguments)] // the chain's priors, one by one
pub fn solve_with_court(
    nodes: &[Node],
    spins: Border,
    cams: &[Option<Camera>],
    model: &Model,
    spin_mean: Vec3,
    spin_sigma: f64,
    court: Option<&CourtPrior>,
    cfg: &BatchConfig,
) -> Result<BatchResult, SolveError> {
    // The weak prior on the first state stays centred on the initial
    // estimate in both stages.
    let first = nodes.first().ok_or(SolveError::NonFinite)?.x;
    let anchored = solve_stage(
        nodes,
        spins,
        cams,
        model,
        spin_mean,
        spin_sigma,
        court,
        cfg,
        &first,
        Some((spins, 0.5)),
    )?;
    let mut free = solve_stage(
        &anchored.nodes,
        anchored.spins,
        cams,
        model,
        spin_mean,
        spin_sigma,
        court,
        cfg,
        &first,
        None,
    )?;
    free.iterations += anchored.iterations;
    Ok(free)
}

#[allow(clippy::too_many_arguments)]
fn solve_stage(
    nodes: &[Node],
    spins: Border,
    cams: &[Option<Camera>],
    model: &Model,
    spin_mean: Vec3,
    spin_sigma: f64,
    court: Option<&CourtPrior>,
    cfg: &BatchConfig,
    first: &super::arrow::Vec6,
    anchor: Option<(Border, f64)>,
) -> Result<BatchResult, SolveError> {
    let mut nodes = nodes.to_vec();
    let mut spins = spins;
    let prior = first_prior(first, &spins, cfg);
    let cx = Context {
        cams,
        model,
        prior: Some(&prior),
        spin_mean,
        spin_sigma,
        anchor,
        time_shift: None,
        court,
    };
    let mut ar = Arrow::with_capacity(nodes.len());
    let mut lambda = cfg.initial_lambda;
    let mut cost = build(&mut ar, &nodes, &spins, &cx).ok_or(SolveError::BehindCamera)?;
    let mut iterations = 0;
    for _ in 0..cfg.max_iterations {
        iterations += 1;
        build(&mut ar, &nodes, &spins, &cx).ok_or(SolveError::BehindCamera)?;
        ar.damp(lambda);
        if ar.solve().is_err() {
            lambda *= 10.0;
            continue;
        }
        let mut trial = nodes.clone();
        for (n, dx) in trial.iter_mut().zip(&ar.dx) {
            n.x += dx;
        }
        let mut tw = spins;
        add_step(&mut tw, ar.dw.as_slice());
        let step = ar.dx.iter().map(|d| d.amax()).fold(ar.dw.amax(), f64::max);
        match judge(
            build(&mut ar, &trial, &tw, &cx),
            step,
            &mut cost,
            &mut lambda,
        ) {
            Step::Accepted { done } => {
                nodes = trial;
                spins = tw;
                if done {
                    break;
                }
            }
            Step::Rejected { give_up: true } => break,
            Step::Rejected { give_up: false } => {}
        }
    }
    if !cost.is_finite() {
        return Err(SolveError::NonFinite);
    }
    Ok(BatchResult {
        nodes,
        spins,
        cost,
        iterations,
    })
}

/// What a Levenberg-Marquardt trial step came to.
pub enum Step {
    Accepted { done: bool },
    Rejected { give_up: bool },
}

/// Accepts a trial whose cost did not grow (and relaxes the damping) or
/// rejects it (and stiffens it); `done` once the step or the decrease is
/// negligible, `give_up` once the damping is beyond use.
pub fn judge(trial: Option<f64>, step: f64, cost: &mut f64, lambda: &mut f64) -> Step {
    match trial {
        Some(c) if c.is_finite() && c <= *cost => {
            let done = (*cost - c) < 1e-9 * cost.max(1.0) || step < 1e-7;
            *cost = c;
            *lambda = (*lambda * 0.3).max(1e-9);
            Step::Accepted { done }
        }
        _ => {
            *lambda *= 10.0;
            Step::Rejected {
                give_up: *lambda > 1e8,
            }
        }
    }
}

/// The weak prior on the first state, centred on `first`.
pub fn first_prior(first: &super::arrow::Vec6, spins: &Border, cfg: &BatchConfig) -> Prior {
    let mut h = SMatrix::<f64, NL, NL>::zeros();
    for k in 0..3 {
        h[(k, k)] = 1.0 / cfg.first_sigma_l.powi(2);
        h[(k + 3, k + 3)] = 1.0 / cfg.first_sigma_v.powi(2);
    }
    Prior {
        h,
        b: SVector::zeros(),
        lin: stack(first, spins),
    }
}
