//! Where each shot's spin prior comes from.

use ballrig_estimator::physics::{Vec3, HZ};
use ballrig_estimator::tracker::SpinPrior;
use std::collections::BTreeMap;

/// Where the spin prior of each shot comes from.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum SpinPriorMode {
    /// The TCN on the hitter's pose.
    Tcn,
    /// Zero mean, 30 Hz.
    None,
    /// The session's /truth/spin, 3 Hz.
    Label,
}

impl SpinPriorMode {
    pub fn name(self) -> &'static str {
        match self {
            SpinPriorMode::Tcn => "tcn",
            SpinPriorMode::None => "none",
            SpinPriorMode::Label => "label",
        }
    }
}

impl std::fmt::Display for SpinPriorMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The priors a shot starts with.
#[derive(Clone, Debug)]
pub struct SpinPriors {
    pub mode: SpinPriorMode,
    /// The spin labels by shot (`label` mode).
    pub labels: BTreeMap<u32, Vec3>,
    pub label_sigma_hz: f64,
    pub none_sigma_hz: f64,
}

impl SpinPriors {
    pub fn new(mode: SpinPriorMode, labels: BTreeMap<u32, Vec3>) -> Self {
        Self {
            mode,
            labels,
            label_sigma_hz: 3.0,
            none_sigma_hz: 30.0,
        }
    }

    /// The prior a shot starts with, and whether it is its label. The TCN's
    /// replaces it once the pose window is in.
    pub fn at_start(&self, shot: u32) -> (SpinPrior, bool) {
        match (self.mode, self.labels.get(&shot)) {
            (SpinPriorMode::Label, Some(&w)) => (
                SpinPrior {
                    mean: w,
                    sigma: self.label_sigma_hz * HZ,
                },
                true,
            ),
            _ => (
                SpinPrior {
                    mean: Vec3::zeros(),
                    sigma: self.none_sigma_hz * HZ,
                },
                false,
            ),
        }
    }
}
