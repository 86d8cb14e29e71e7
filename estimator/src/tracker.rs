//! The interface every tracker implements (factor graph, EKF, AEKF), so the
//! replay rig can swap them with one option.

use crate::physics::{BallState, Vec3};

/// One ball detection as the tracker sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Detection {
    pub camera: u8,
    /// Exposure time, s, on the session's time axis (stamp, corrected for
    /// the camera's clock offset where known).
    pub t: f64,
    /// Pixel (u, v), raw (distorted) image.
    pub px: [f64; 2],
}

/// Why a detection was not used.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Refusal {
    NonFinite,
    OutsideImage,
    UnknownCamera,
    /// Inconsistent with the standing track (Mahalanobis gate).
    Gated,
}

/// What happened to a fed detection.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// Updated the track.
    Used,
    /// Kept while a track is being started.
    Buffered,
    /// Bad input or an outlier; never reached the solver.
    Refused(Refusal),
    /// Older than the track's newest state by more than the reorder window.
    Late,
}

/// A prior on the spin just after the hit, W_0 (rad/s, world frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpinPrior {
    pub mean: Vec3,
    /// Isotropic std, rad/s.
    pub sigma: f64,
}

impl SpinPrior {
    /// The `none` prior: zero mean, 30 Hz.
    pub fn none() -> Self {
        Self {
            mean: Vec3::zeros(),
            sigma: 30.0 * crate::physics::HZ,
        }
    }
}

/// A landing the tracker states: predicted, or observed once it happened.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LandingEstimate {
    pub t: f64,
    pub p: Vec3,
    pub observed: bool,
}

/// The two landings a tracker states after `bounces_seen` bounces: the ones
/// seen stand as estimated (`seen`), the rest come from the prediction
/// from the newest state.
pub fn landing_statement(
    bounces_seen: usize,
    seen: &[Option<(f64, Vec3)>; 2],
    pred: &crate::physics::LandingPrediction,
) -> (Option<LandingEstimate>, Option<LandingEstimate>) {
    let seen_at = |b: Option<(f64, Vec3)>| {
        b.map(|(t, p)| LandingEstimate {
            t,
            p,
            observed: true,
        })
    };
    let predicted = |l: Option<crate::physics::Landing>| {
        l.map(|l| LandingEstimate {
            t: l.t,
            p: l.p,
            observed: false,
        })
    };
    match bounces_seen {
        0 => (predicted(pred.first), predicted(pred.second)),
        1 => (seen_at(seen[0]), predicted(pred.first)),
        _ => (seen_at(seen[0]), seen_at(seen[1])),
    }
}

/// The tracker's current belief.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    /// Time of the newest state.
    pub t: f64,
    pub state: BallState,
    /// Bounces seen so far in this shot.
    pub bounces: u8,
    pub first: Option<LandingEstimate>,
    pub second: Option<LandingEstimate>,
}

/// Reprojection residuals of one camera's used detections against the
/// track (px), in fixed bins: what calibration health is judged on.
#[derive(Clone, Copy, Debug)]
pub struct ResidualHistogram {
    /// Bin k holds residuals in [k, k+1) * BIN px; the last, everything beyond.
    pub bins: [u32; 64],
}

impl ResidualHistogram {
    pub const BIN: f64 = 0.25;

    pub fn new() -> Self {
        Self { bins: [0; 64] }
    }

    pub fn record(&mut self, px: f64) {
        let k = ((px / Self::BIN) as usize).min(63);
        self.bins[k] += 1;
    }

    pub fn count(&self) -> u64 {
        self.bins.iter().map(|&b| b as u64).sum()
    }

    /// The q-quantile (bin upper edge), px; None when empty.
    pub fn quantile(&self, q: f64) -> Option<f64> {
        let n = self.count();
        if n == 0 {
            return None;
        }
        let target = (q * n as f64).ceil().max(1.0) as u64;
        let mut acc = 0;
        for (k, &b) in self.bins.iter().enumerate() {
            acc += b as u64;
            if acc >= target {
                return Some((k + 1) as f64 * Self::BIN);
            }
        }
        Some(64.0 * Self::BIN)
    }
}

impl Default for ResidualHistogram {
    fn default() -> Self {
        Self::new()
    }
}

/// A tracker: fed detections in arrival order, it keeps an estimate of the
/// ball and its next two landings.
pub trait Tracker {
    /// A new shot starts at `t` (a `/shots` event): end any track, use
    /// `prior` for the spin of the next one.
    fn start_shot(&mut self, t: f64, prior: SpinPrior);
    /// A better prior on the current shot's spin arrived after the shot
    /// started (the TCN's, once the pose window is complete): it replaces
    /// the one given to `start_shot`. Trackers that cannot use it ignore it.
    fn update_spin_prior(&mut self, _prior: SpinPrior) {}
    /// Feeds one detection.
    fn feed(&mut self, det: &Detection) -> Outcome;
    /// The current estimate, if a track stands.
    fn estimate(&self) -> Option<Estimate>;
    /// Work a tracker defers past a detection's statement (the factor
    /// graph's re-folds): drivers call it once the prediction is out, so
    /// its time is not in the detection's compute (end-to-end latency still
    /// sees it if the next detection has to wait). Calling it or not
    /// changes no estimate: the next `feed` does what is left first.
    fn idle(&mut self) {}
    /// Forgets everything.
    fn reset(&mut self);
    /// Why the last track ended early, if it did (e.g. a failed solve); taken
    /// once.
    fn take_reset_reason(&mut self) -> Option<&'static str> {
        None
    }
    /// Per camera, the reprojection residuals of its used detections
    /// against the track (the factor graph's post-fit ones); empty for
    /// trackers that do not keep them.
    fn camera_residuals(&self) -> &[ResidualHistogram] {
        &[]
    }
    /// What the tracker learned of the court over the session, where it
    /// learns it (the factor graph's learnable bounce).
    fn learned_court(&self) -> Option<LearnedCourt> {
        None
    }
}

/// A tracker's estimate of the court's bounce constants (e_0, e_1, mu)
/// after the flights it has seen: what it starts the next flight from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LearnedCourt {
    pub mean: crate::physics::Vec3,
    /// Marginal std of each.
    pub sigma: crate::physics::Vec3,
    /// Flights with a bounce that informed it.
    pub flights: u32,
}
