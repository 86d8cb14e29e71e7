//! What a replay is asked to do: the session, the tracker, the network,
//! the truth scored against.

use super::network::NetworkOptions;
use crate::drive::{EstimatorKind, SpinPriorMode};
use ballrig_estimator::fg::FgConfig;
use std::path::{Path, PathBuf};
use std::sync::Arc;

#[derive(Clone, Debug)]
pub struct ReplayOptions {
    pub session: PathBuf,
    pub estimator: EstimatorKind,
    pub spin_prior: SpinPriorMode,
    pub network: NetworkOptions,
    pub fg: FgConfig,
    /// The EKF's and AEKF's configuration (measurement mode, pairing).
    pub baseline: ballrig_estimator::baseline::filter::FilterConfig,
    /// Cameras whose detections are dropped before the tracker.
    pub exclude_cameras: Vec<u8>,
    /// The TCN for `--spin-prior tcn`; `None` is the model built in.
    pub tcn_model: Option<PathBuf>,
    /// The truth scored against.
    pub truth: crate::results::TruthChoice,
    /// The session read as if recalibrated (calibrate's rounds), if set.
    pub recalibration: Option<Arc<crate::session::recalibration::Recalibration>>,
}

impl ReplayOptions {
    /// The factor graph, no spin prior, the default network, the built-in
    /// ball with the default bounce and court.
    pub fn new(session: &Path) -> Self {
        Self::with_ball(
            session,
            crate::ball::DEFAULT_BOUNCE,
            crate::ball::DEFAULT_COURT,
        )
    }

    /// [`Self::new`] with the built-in ball and `bounce`, the court's
    /// constants held (what calibration, labels and fit-ball use: their
    /// figures must not move with what earlier flights taught the graph).
    pub fn with_bounce(session: &Path, bounce: crate::ball::BounceKind) -> Self {
        Self::with_ball(session, bounce, crate::ball::CourtKind::Fixed)
    }

    /// [`Self::new`] with the built-in ball, `bounce` and `court`.
    pub fn with_ball(
        session: &Path,
        bounce: crate::ball::BounceKind,
        court: crate::ball::CourtKind,
    ) -> Self {
        let mut fg = ballrig_estimator::fg::FgConfig::default();
        fg.model = crate::ball::Ball::built_in().model(bounce, court, fg.model);
        Self {
            session: session.to_owned(),
            estimator: EstimatorKind::Fg,
            spin_prior: SpinPriorMode::None,
            network: Default::default(),
            fg,
            baseline: Default::default(),
            exclude_cameras: Vec::new(),
            tcn_model: None,
            truth: Default::default(),
            recalibration: None,
        }
    }
}
