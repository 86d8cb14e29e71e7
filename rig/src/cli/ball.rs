//! `--ball FILE` and `--bounce`: the estimator's ball, shared by `replay`
//! and `serve`.

use crate::ball::{Ball, BounceKind, CourtKind};
use ballrig_estimator::fg::system::Model;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug, Clone)]
pub struct BallArgs {
    /// The ball's and court's constants (TOML, as fixtures/ball.toml); by
    /// default the ball the session's metadata carries, else the built-in
    /// fixtures/ball.toml.
    #[arg(long, value_name = "FILE")]
    pub ball: Option<PathBuf>,
    /// The bounce of the estimator's model (the factor graph's bounce
    /// factor, its landing prediction and the AEKF's): the published
    /// grip-only bounce, or the friction-limited one with the ball file's
    /// restitution law and friction.
    #[arg(long, value_enum, default_value_t = crate::ball::DEFAULT_BOUNCE)]
    pub bounce: BounceKind,
    /// The court's constants (e_0, e_1, mu) in the factor graph: held at
    /// the ball file's values, or learned online under them (the ball
    /// file's sigmas as the prior, each flight's posterior the next one's);
    /// `--bounce slip` only.
    #[arg(long, value_enum, default_value_t = crate::ball::DEFAULT_COURT)]
    pub court: CourtKind,
}

impl BallArgs {
    /// The ball: `--ball FILE`, else the one `session`'s metadata carries,
    /// else the built-in one; read and checked (an error names the file or
    /// session and the key).
    pub fn ball(
        &self,
        session: &Path,
        metadata: &BTreeMap<String, String>,
    ) -> anyhow::Result<Ball> {
        Ok(match &self.ball {
            Some(p) => Ball::read(p)?,
            None => Ball::of_session(session, metadata)?.unwrap_or_else(Ball::built_in),
        })
    }

    /// Reads and checks `--ball FILE`, if given (to refuse it before any
    /// session is read).
    pub fn check(&self) -> anyhow::Result<()> {
        if let Some(p) = &self.ball {
            Ball::read(p)?;
        }
        Ok(())
    }

    /// The factor graph's model these arguments name for `session`: the
    /// ball, the bounce and whether the court is learned.
    pub fn model(
        &self,
        session: &Path,
        metadata: &BTreeMap<String, String>,
        base: Model,
    ) -> anyhow::Result<Model> {
        Ok(self
            .ball(session, metadata)?
            .model(self.bounce, self.court, base))
    }
}
