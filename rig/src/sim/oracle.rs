//! The oracle: a tracker that knows each simulated shot's true state and
//! parameters. After each detection it states the landings the estimator's
//! model family predicts from the ball's true state at that detection's
//! time, with the shot's own C_D, lift scale, friction and the truth's
//! restitution law, and the true bounce points once they are past. What it
//! scores is the floor of the model family: no estimation error, only
//! what the family leaves out (the side force, spin decay in flight, the
//! overspin after a grip).

use super::shots::Shot;
use ballrig_estimator::physics::{
    predict_landings, BallParams, Bounce, PredictOptions, SlipBounce, SLIP_SMOOTH,
};
use ballrig_estimator::tracker::{
    landing_statement, Detection, Estimate, Outcome, SpinPrior, Tracker,
};

/// Which constants the oracle predicts with.
#[derive(Clone, Copy, Debug)]
pub enum OracleBall {
    /// Each shot's own (the floor of the model family).
    PerShot,
    /// The same for every shot (say the built-in ball): the true state
    /// alone, so the gap to [`OracleBall::PerShot`] is the constants' share.
    Fixed(BallParams),
}

pub struct Oracle {
    shots: Vec<Shot>,
    ball: OracleBall,
    predict: PredictOptions,
    newest: f64,
}

impl Oracle {
    pub fn new(shots: Vec<Shot>, ball: OracleBall) -> Self {
        Self {
            shots,
            ball,
            predict: PredictOptions::default(),
            newest: f64::NEG_INFINITY,
        }
    }

    /// The model family's constants of a shot, as the truth drew them.
    pub fn params_of(shot: &Shot) -> BallParams {
        let tp = &shot.truth;
        BallParams {
            c_d: tp.c_d,
            lift_scale: tp.lift_scale,
            bounce: Bounce::Slip(SlipBounce {
                e0: tp.e_rest,
                e1: tp.e_fall,
                mu: tp.mu,
                smooth: SLIP_SMOOTH,
            }),
            ..tp.base
        }
    }
}

impl Tracker for Oracle {
    fn start_shot(&mut self, _t: f64, _prior: SpinPrior) {}

    fn feed(&mut self, det: &Detection) -> Outcome {
        self.newest = self.newest.max(det.t);
        Outcome::Used
    }

    fn estimate(&self) -> Option<Estimate> {
        let t = self.newest;
        let shot = self.shots.iter().find(|s| s.flight.state_at(t).is_some())?;
        let state = shot.flight.state_at(t)?;
        let params = match self.ball {
            OracleBall::PerShot => Self::params_of(shot),
            OracleBall::Fixed(p) => p,
        };
        let past: Vec<_> = shot.flight.bounces.iter().filter(|b| b.t <= t).collect();
        let seen = [0, 1].map(|i| past.get(i).map(|b| (b.t, b.p)));
        let pred = predict_landings(&state, t, &params, &self.predict);
        let (first, second) = landing_statement(past.len(), &seen, &pred);
        Some(Estimate {
            t,
            state,
            bounces: past.len() as u8,
            first,
            second,
        })
    }

    fn reset(&mut self) {
        self.newest = f64::NEG_INFINITY;
    }
}
