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

/// A tracker: fed detections in arrival order, it keeps an estimate of the
/// ball and its next two landings.
pub trait Tracker {
    fn name(&self) -> &'static str;
    /// A new shot starts at `t` (a `/shots` event): end any track, use
    /// `prior` for the spin of the next one.
    fn start_shot(&mut self, t: f64, prior: SpinPrior);
    /// Feeds one detection.
    fn feed(&mut self, det: &Detection) -> Outcome;
    /// The current estimate, if a track stands.
    fn estimate(&self) -> Option<Estimate>;
    /// Forgets everything.
    fn reset(&mut self);
    /// Why the last track ended early, if it did (e.g. a failed solve); taken
    /// once.
    fn take_reset_reason(&mut self) -> Option<&'static str> {
        None
    }
    /// For callers that need the concrete tracker back (e.g. the factor
    /// graph's recorded tracks).
    fn as_any_mut(&mut self) -> &mut dyn std::any::Any;
}
