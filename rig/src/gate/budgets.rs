//! The budget file (TOML): the runs a gate replays and, per profile, the
//! limits each run's results must hold. `fixtures/budgets.toml` is the
//! commented default and the template.

use crate::drive::{EstimatorKind, SpinPriorMode};
use crate::replay::Transport;
use crate::results::Mode;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BudgetFile {
    /// Profile used when `--profile` is not given.
    #[serde(default)]
    pub default_profile: Option<String>,
    #[serde(rename = "run", default)]
    pub runs: Vec<RunSpec>,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSpec {
    pub name: String,
    /// Relative to the budget file's folder.
    pub session: PathBuf,
    #[serde(default = "fg")]
    pub estimator: EstimatorKind,
    #[serde(default = "none")]
    pub spin_prior: SpinPriorMode,
    #[serde(default = "fast")]
    pub mode: Mode,
    /// The estimator's bounce (`replay --bounce`), with the built-in ball.
    #[serde(default = "default_bounce")]
    pub bounce: crate::ball::BounceKind,
    /// Whether the factor graph learns the court (`replay --court`).
    #[serde(default = "default_court")]
    pub court: crate::ball::CourtKind,
    #[serde(default)]
    pub rate: Option<f64>,
    #[serde(default)]
    pub transport: Option<Transport>,
    /// A tracker under test outside the rig (docs/protocol.md): the run is
    /// a real-time replay to it, scored from outside.
    #[serde(default)]
    pub dut: Option<std::net::SocketAddr>,
    /// The command that starts it (as `replay --dut-cmd`).
    #[serde(default)]
    pub dut_cmd: Option<String>,
    /// Limits per profile name.
    #[serde(default)]
    pub budgets: BTreeMap<String, Limits>,
}

fn fg() -> EstimatorKind {
    EstimatorKind::Fg
}
fn none() -> SpinPriorMode {
    SpinPriorMode::None
}
fn default_bounce() -> crate::ball::BounceKind {
    crate::ball::DEFAULT_BOUNCE
}
fn default_court() -> crate::ball::CourtKind {
    crate::ball::DEFAULT_COURT
}
fn fast() -> Mode {
    Mode::Fast
}

/// Every limit a run may be held to; unset ones are not checked.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    pub compute_p50_us: Option<f64>,
    pub compute_p99_us: Option<f64>,
    pub compute_max_us: Option<f64>,
    /// The statement's compute and the deferred step after it, p99.
    pub work_p99_us: Option<f64>,
    pub end_to_end_p50_us: Option<f64>,
    pub end_to_end_p99_us: Option<f64>,
    pub end_to_end_max_us: Option<f64>,
    pub pacing_p99_us: Option<f64>,
    pub pacing_max_us: Option<f64>,
    pub deadline_misses_max: Option<u64>,
    pub late_max: Option<u64>,
    pub rejected_max: Option<u64>,
    /// A tracker under test: detections it never answered.
    pub never_answered_max: Option<u64>,
    /// Upper limits on the mean landing RMSE per stage, m.
    pub landing_first_m: Option<[f64; 4]>,
    pub landing_second_m: Option<[f64; 4]>,
    pub spin_prior_rmse_hz: Option<f64>,
    /// Lower limits on the fraction of each stage's detections with a
    /// landing in force (mean over shots).
    pub coverage_first_min: Option<[f64; 4]>,
    pub coverage_second_min: Option<[f64; 4]>,
    /// Upper limits on the slowest shot's first statement, s: [first
    /// landing, second landing].
    pub first_statement_max_s: Option<[f64; 2]>,
    /// Shots in which a landing was never in force.
    pub never_stated_max: Option<u64>,
    /// Upper limits on the RMSE of the landing in force before the bounce:
    /// the first landing 0.6, 0.4, 0.2 s before, the second 1.0, 0.6, 0.3 s.
    pub horizon_first_m: Option<[f64; 3]>,
    pub horizon_second_m: Option<[f64; 3]>,
    /// Shots with nothing in force at a horizon, at each horizon.
    pub horizon_missing_max: Option<u64>,
    /// Lower limit on a fast replay's speed against real time.
    pub speed_x_min: Option<f64>,
    /// Upper limit on instructions per detection (valgrind's callgrind over
    /// a fast replay of the run's session): deterministic, for shared
    /// runners where wall-clock percentiles are noise.
    pub instructions_per_detection_max: Option<f64>,
    /// `"paired"`: with `gate --baseline DIR` (the previous release's
    /// results, `gate --results DIR` of its binary), each landing and stage
    /// fails where the paired per-shot change's bootstrap 95 % interval is
    /// wholly above the tolerance (as `report --regression paired`).
    pub regression: Option<Regression>,
    /// Relative worsening (plus 5 mm) that counts as a regression: 0.10 by
    /// default, as `report --tolerance`.
    pub regression_tolerance: Option<f64>,
}

/// How a run is compared with its baseline.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Regression {
    Paired,
}

/// `regression_tolerance` when the file leaves it out.
pub const DEFAULT_REGRESSION_TOLERANCE: f64 = 0.10;

impl Limits {
    /// Every limit set, by name, as numbers (a NaN, infinite or negative
    /// one is refused by [`BudgetFile::parse`]: it would fail or pass every
    /// run, not test it).
    fn numbers(&self) -> Vec<(&'static str, f64)> {
        let mut v: Vec<(&'static str, f64)> = [
            ("compute_p50_us", self.compute_p50_us),
            ("compute_p99_us", self.compute_p99_us),
            ("compute_max_us", self.compute_max_us),
            ("work_p99_us", self.work_p99_us),
            ("end_to_end_p50_us", self.end_to_end_p50_us),
            ("end_to_end_p99_us", self.end_to_end_p99_us),
            ("end_to_end_max_us", self.end_to_end_max_us),
            ("pacing_p99_us", self.pacing_p99_us),
            ("pacing_max_us", self.pacing_max_us),
            ("spin_prior_rmse_hz", self.spin_prior_rmse_hz),
            ("speed_x_min", self.speed_x_min),
            ("regression_tolerance", self.regression_tolerance),
            (
                "instructions_per_detection_max",
                self.instructions_per_detection_max,
            ),
        ]
        .into_iter()
        .filter_map(|(k, x)| x.map(|x| (k, x)))
        .collect();
        for (k, a) in [
            ("landing_first_m", self.landing_first_m),
            ("landing_second_m", self.landing_second_m),
            ("coverage_first_min", self.coverage_first_min),
            ("coverage_second_min", self.coverage_second_min),
        ] {
            v.extend(a.into_iter().flatten().map(|x| (k, x)));
        }
        for (k, a) in [
            ("horizon_first_m", self.horizon_first_m),
            ("horizon_second_m", self.horizon_second_m),
        ] {
            v.extend(a.into_iter().flatten().map(|x| (k, x)));
        }
        v.extend(
            self.first_statement_max_s
                .into_iter()
                .flatten()
                .map(|x| ("first_statement_max_s", x)),
        );
        v
    }
}

/// Why a budget file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum BudgetError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
    #[error("{path}: {message}")]
    Invalid { path: String, message: String },
}

impl BudgetFile {
    pub fn parse(path: &Path, text: &str) -> Result<Self, BudgetError> {
        let p = path.display().to_string();
        let f: BudgetFile = toml::from_str(text).map_err(|e| BudgetError::Parse {
            path: p.clone(),
            message: e.to_string().trim().replace('\n', " "),
        })?;
        let mut seen = std::collections::BTreeSet::new();
        for r in &f.runs {
            let bad = |m: String| BudgetError::Invalid {
                path: p.clone(),
                message: format!("run `{}`: {m}", r.name),
            };
            if !seen.insert(r.name.clone()) {
                return Err(bad("the name is used twice".into()));
            }
            if r.dut_cmd.is_some() && r.dut.is_none() {
                return Err(bad("dut_cmd needs dut, the address it listens on".into()));
            }
            if r.dut.is_some() && r.mode == Mode::Fast {
                return Err(bad(
                    "a tracker under test (dut) runs in real time: mode = \"realtime\"".into(),
                ));
            }
            if r.rate.is_some_and(|x| !(x > 0.0 && x.is_finite())) {
                return Err(bad("rate must be positive".into()));
            }
            for (profile, limits) in &r.budgets {
                if let Some((k, x)) = limits
                    .numbers()
                    .into_iter()
                    .find(|(_, x)| !(x.is_finite() && *x >= 0.0))
                {
                    return Err(bad(format!(
                        "profile `{profile}`: {k} = {x}: a limit is a finite number, not negative"
                    )));
                }
                if let Some((k, x)) = limits
                    .numbers()
                    .into_iter()
                    .find(|(k, x)| k.starts_with("coverage_") && *x > 1.0)
                {
                    return Err(bad(format!(
                        "profile `{profile}`: {k} = {x}: a coverage is a fraction, at most 1"
                    )));
                }
            }
        }
        if f.runs.is_empty() {
            return Err(BudgetError::Invalid {
                path: p,
                message: "no [[run]]".into(),
            });
        }
        Ok(f)
    }

    pub fn load(path: &Path) -> Result<Self, BudgetError> {
        let text = std::fs::read_to_string(path).map_err(|e| BudgetError::Io {
            path: path.display().to_string(),
            source: e,
        })?;
        Self::parse(path, &text)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_committed_template_parses_and_bad_files_name_the_problem() {
        let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/budgets.toml");
        let f = BudgetFile::load(&p).unwrap();
        assert!(f
            .runs
            .iter()
            .all(|r| r.budgets.contains_key("ci") && r.budgets.contains_key("rig")));
        let e = BudgetFile::parse(
            Path::new("b.toml"),
            "[[run]]\nname='a'\nsession='x'\nestimator='kf'\n",
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("b.toml")
                && e.to_string().contains("estimator='kf'")
                && e.to_string()
                    .contains("unknown variant `kf`, expected one of `fg`, `ekf`, `aekf`"),
            "{e}"
        );
        let e = BudgetFile::parse(
            Path::new("b.toml"),
            "[[run]]\nname='a'\nsession='x'\n[run.budgets.ci]\ncompute_p99 = 3\n",
        )
        .unwrap_err();
        assert!(e.to_string().contains("compute_p99"), "{e}");
        let e = BudgetFile::parse(Path::new("b.toml"), "[[run\n").unwrap_err();
        assert!(matches!(e, BudgetError::Parse { .. }));
        for bad in [
            "compute_p99_us = nan",
            "compute_p99_us = inf",
            "speed_x_min = -1.0",
            "landing_first_m = [1.0, 0.1, nan, 0.1]",
            "coverage_first_min = [0.9, 1.5, 1.0, 1.0]",
            "horizon_second_m = [1.0, -0.1, 0.1]",
            "first_statement_max_s = [0.1, inf]",
        ] {
            let e = BudgetFile::parse(
                Path::new("b.toml"),
                &format!("[[run]]\nname='a'\nsession='x'\n[run.budgets.ci]\n{bad}\n"),
            )
            .unwrap_err();
            let key = bad.split(' ').next().unwrap();
            assert!(
                matches!(e, BudgetError::Invalid { .. }) && e.to_string().contains(key),
                "{bad}: {e}"
            );
        }
    }
}
