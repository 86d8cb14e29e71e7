//! The tracker's options, one definition for `replay` and `serve`.

use crate::cli::ball::BallArgs;
use crate::cli::paths::Paths;
use crate::drive::{EstimatorKind, SpinPriorMode};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct TrackerArgs {
    /// Which tracker.
    #[arg(long, value_enum, default_value_t = EstimatorKind::Fg)]
    pub estimator: EstimatorKind,
    /// Where the spin prior on W_0 comes from (`label` needs the session's
    /// truth, which a field service does not have).
    #[arg(long, value_enum, default_value_t = SpinPriorMode::None)]
    pub spin_prior: SpinPriorMode,
    #[command(flatten)]
    pub ball: BallArgs,
    /// The TCN (ONNX, with its JSON beside it) for `--spin-prior tcn`;
    /// the committed fixtures/models/spin_tcn.onnx, built in, by default.
    #[arg(long)]
    pub tcn_model: Option<PathBuf>,
}

impl TrackerArgs {
    /// Its input files (`--tcn-model`, `--ball`) added to a command's checks.
    pub fn inputs<'a>(&'a self, mut paths: Paths<'a>) -> Paths<'a> {
        if let Some(m) = &self.tcn_model {
            paths = paths.input("--tcn-model", m);
        }
        if let Some(b) = &self.ball.ball {
            paths = paths.input("--ball", b);
        }
        paths
    }
}
