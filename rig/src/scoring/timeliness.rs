//! When a tracker had an answer, not only how good it was
//! (results-format.md, "Additions, second round"):
//!
//! - coverage: per stage, the fraction of its detections after which a
//!   landing was in force (a tracker that stays silent when unsure has low
//!   coverage, not a low error);
//! - first statement: from the shot's first detection on the wire to the
//!   first landing in force;
//! - the error at fixed times before the true bounce: the landing in force
//!   then, or `missing` when nothing was (also when the instant is before
//!   the shot's first detection).
//!
//! "In force" is the same rule for every tracker: an in-process tracker's
//! statement from its detection's arrival (its own compute left out, so a
//! fast replay stays deterministic); a tracker under test's answer from the
//! detection's deadline, as the rig scores it (`InForce`).

use super::ShotScore;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// From when a detection's statement counts as in force.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum InForce {
    /// From the detection's arrival at the tracker (in process).
    #[default]
    OnArrival,
    /// From its send plus this much session time: the deadline a tracker
    /// under test is scored at, whose answer is what had arrived by then.
    AfterSend(i64),
}

/// The horizons the results report, ms before the bounce: the first
/// landing's and the second's (results-format.md).
pub const FIRST_HORIZONS_MS: [i64; 3] = [600, 400, 200];
pub const SECOND_HORIZONS_MS: [i64; 3] = [1000, 600, 300];
/// The report's curve: every 50 ms up to 1.2 s before the bounce (the
/// horizons above are on it).
pub const CURVE_STEP_MS: i64 = 50;
pub const CURVE_POINTS: usize = 24;

fn curve_index(ms: i64) -> usize {
    (ms / CURVE_STEP_MS) as usize - 1
}

/// One closed shot's timeliness, per landing (0 first, 1 second); `None`
/// throughout for a landing the shot has no truth for.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ShotTimeliness {
    pub scored: [bool; 2],
    /// Per stage, the fraction of its detections with a landing in force.
    pub coverage: [[Option<f64>; 4]; 2],
    /// Seconds to the first landing in force; `None`: never stated.
    pub first_statement_s: [Option<f64>; 2],
    /// The error of the landing in force `(k + 1) * CURVE_STEP_MS` before
    /// the bounce; `None`: missing.
    pub before_bounce: [[Option<f64>; CURVE_POINTS]; 2],
}

impl ShotScore {
    pub(super) fn timeliness(&self) -> ShotTimeliness {
        let mut t = ShotTimeliness::default();
        let n = self.pos.len();
        for w in 0..2 {
            if self.truth[w].is_none() {
                continue;
            }
            t.scored[w] = true;
            let stated = |i: usize| !self.pos[i][2 * w].is_nan();
            for s in 0..4 {
                let (a, b) = (s * n / 4, (s + 1) * n / 4);
                if b > a {
                    let k = (a..b).filter(|&i| stated(i)).count();
                    t.coverage[w][s] = Some(k as f64 / (b - a) as f64);
                }
            }
            t.first_statement_s[w] = (0..n)
                .filter(|&i| stated(i))
                .map(|i| self.at_ns[i])
                .min()
                .map(|at| (at - self.first_send_ns) as f64 * 1e-9);
            let Some(bounce) = self.bounce_at[w] else {
                continue;
            };
            for (k, e) in t.before_bounce[w].iter_mut().enumerate() {
                let instant = bounce.ns() - (k as i64 + 1) * CURVE_STEP_MS * 1_000_000;
                // The statement in force then: the newest in force by it.
                let newest = (0..n)
                    .filter(|&i| self.at_ns[i] <= instant)
                    .max_by_key(|&i| (self.at_ns[i], i));
                *e = newest
                    .map(|i| self.errs[i][w])
                    .filter(|x| !x.is_nan())
                    .map(f64::from);
            }
        }
        t
    }
}

/// `landing_coverage`: per landing the mean over shots per stage, or null
/// with the reason in `why`.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct CoverageBlock {
    pub first: Option<[Option<f64>; 4]>,
    pub second: Option<[Option<f64>; 4]>,
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub why: BTreeMap<String, String>,
}

/// A landing's first statement over shots.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct FirstStatement {
    pub mean: Option<f64>,
    pub max: Option<f64>,
    /// Shots in which this landing was never in force.
    pub never_stated: u64,
}

#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct FirstStatementBlock {
    pub first: Option<FirstStatement>,
    pub second: Option<FirstStatement>,
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub why: BTreeMap<String, String>,
}

/// The error at one horizon over shots: RMSE over those with a landing in
/// force then, and how many had none.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct HorizonScore {
    pub rmse: Option<f64>,
    pub missing: u64,
}

/// `landing_at_horizon_m`: keyed by seconds before the bounce ("0.6").
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct HorizonBlock {
    pub first: Option<BTreeMap<String, HorizonScore>>,
    pub second: Option<BTreeMap<String, HorizonScore>>,
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub why: BTreeMap<String, String>,
}

/// The report's curve: (seconds before the bounce, RMSE, missing) every
/// 50 ms, per landing.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct BeforeBounceCurve {
    #[serde(default)]
    pub first: Vec<(f64, Option<f64>, u64)>,
    #[serde(default)]
    pub second: Vec<(f64, Option<f64>, u64)>,
}

impl CoverageBlock {
    /// Landing `w`'s (0 first, 1 second).
    pub fn landing(&self, w: usize) -> Option<[Option<f64>; 4]> {
        [self.first, self.second][w]
    }
}

impl FirstStatementBlock {
    pub fn landing(&self, w: usize) -> Option<FirstStatement> {
        [self.first, self.second][w]
    }
}

impl HorizonBlock {
    pub fn landing(&self, w: usize) -> Option<&BTreeMap<String, HorizonScore>> {
        [&self.first, &self.second][w].as_ref()
    }
}

impl BeforeBounceCurve {
    pub fn landing(&self, w: usize) -> &[(f64, Option<f64>, u64)] {
        [&self.first, &self.second][w]
    }
}

/// The results' timeliness blocks, from the closed shots.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Timeliness {
    pub coverage: CoverageBlock,
    pub first_statement: FirstStatementBlock,
    pub horizons: HorizonBlock,
    pub curve: BeforeBounceCurve,
}

pub fn horizon_key(ms: i64) -> String {
    format!("{:.1}", ms as f64 / 1000.0)
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

fn at_horizon(shots: &[&ShotTimeliness], w: usize, ms: i64) -> HorizonScore {
    let k = curve_index(ms);
    let errs: Vec<f64> = shots.iter().filter_map(|s| s.before_bounce[w][k]).collect();
    HorizonScore {
        rmse: mean(&errs.iter().map(|e| e * e).collect::<Vec<_>>()).map(f64::sqrt),
        missing: (shots.len() - errs.len()) as u64,
    }
}

pub fn aggregate<'a>(shots: impl IntoIterator<Item = &'a ShotTimeliness>) -> Timeliness {
    let shots: Vec<&ShotTimeliness> = shots.into_iter().collect();
    let mut out = Timeliness::default();
    for (w, name, horizons) in [
        (0, "first", FIRST_HORIZONS_MS),
        (1, "second", SECOND_HORIZONS_MS),
    ] {
        let scored: Vec<&ShotTimeliness> = shots.iter().copied().filter(|s| s.scored[w]).collect();
        if scored.is_empty() {
            let why = format!("no shot has a true {name} bounce: nothing to score it against");
            for map in [
                &mut out.coverage.why,
                &mut out.first_statement.why,
                &mut out.horizons.why,
            ] {
                map.insert(name.into(), why.clone());
            }
            continue;
        }
        let mut cov = [None; 4];
        for (s, c) in cov.iter_mut().enumerate() {
            *c = mean(
                &scored
                    .iter()
                    .filter_map(|x| x.coverage[w][s])
                    .collect::<Vec<_>>(),
            );
        }
        let times: Vec<f64> = scored
            .iter()
            .filter_map(|x| x.first_statement_s[w])
            .collect();
        let first = FirstStatement {
            mean: mean(&times),
            max: times.iter().copied().reduce(f64::max),
            never_stated: (scored.len() - times.len()) as u64,
        };
        let at: BTreeMap<String, HorizonScore> = horizons
            .iter()
            .map(|&ms| (horizon_key(ms), at_horizon(&scored, w, ms)))
            .collect();
        let curve: Vec<(f64, Option<f64>, u64)> = (1..=CURVE_POINTS as i64)
            .map(|k| {
                let h = at_horizon(&scored, w, k * CURVE_STEP_MS);
                (k as f64 * CURVE_STEP_MS as f64 / 1000.0, h.rmse, h.missing)
            })
            .collect();
        if w == 0 {
            out.coverage.first = Some(cov);
            out.first_statement.first = Some(first);
            out.horizons.first = Some(at);
            out.curve.first = curve;
        } else {
            out.coverage.second = Some(cov);
            out.first_statement.second = Some(first);
            out.horizons.second = Some(at);
            out.curve.second = curve;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scoring::Stated;
    use ballrig_estimator::physics::Vec3;
    use ballrig_timing::time::SessionTime;

    /// A shot of 100 detections 10 ms apart from t = 0 (sent 1 ms before
    /// arrival), its first bounce at 1.0 s: a tracker silent for the first
    /// 40 detections, then 0.5 m off until 0.5 s, then exact.
    fn shot() -> ShotScore {
        let mut s = ShotScore {
            truth: [Some(Vec3::new(5.0, 0.0, 0.0)), None],
            bounce_at: [Some(SessionTime(1_000_000_000)), None],
            first_send_ns: -1_000_000,
            ..Default::default()
        };
        for k in 0..100i64 {
            let at = k * 10_000_000;
            let off = if at < 500_000_000 { 0.5 } else { 0.0 };
            s.push(
                &Stated {
                    first: (k >= 40).then(|| Vec3::new(5.0 + off, 0.0, 0.0)),
                    second: None,
                },
                at,
            );
        }
        s
    }

    #[test]
    fn silence_lowers_coverage_and_the_horizons_read_what_was_in_force() {
        let t = shot().timeliness();
        assert_eq!(t.scored, [true, false]);
        // Stage 2 is detections 25-49, stated from 40.
        assert_eq!(t.coverage[0], [Some(0.0), Some(0.4), Some(1.0), Some(1.0)]);
        assert_eq!(t.coverage[1], [None; 4], "no truth: not 0");
        // Stated from detection 40 (0.40 s), the shot's first send at -1 ms.
        assert!((t.first_statement_s[0].unwrap() - 0.401).abs() < 1e-12);
        let at = |ms: i64| t.before_bounce[0][curve_index(ms)];
        assert_eq!(at(200), Some(0.0), "0.8 s: exact by then");
        assert_eq!(at(600), Some(0.5), "0.4 s: the 0.5 m landing in force");
        assert_eq!(at(700), None, "0.3 s: nothing stated yet");
        let agg = aggregate([&t, &t]);
        assert_eq!(agg.horizons.first.as_ref().unwrap()["0.6"].missing, 0);
        assert_eq!(agg.horizons.first.as_ref().unwrap()["0.6"].rmse, Some(0.5));
        assert_eq!(agg.coverage.second, None);
        assert!(agg.coverage.why["second"].contains("no shot has a true second bounce"));
        assert_eq!(agg.first_statement.first.unwrap().never_stated, 0);
        assert_eq!(agg.curve.first.len(), CURVE_POINTS);
        assert_eq!(agg.curve.first[13], (0.7, None, 2));
    }

    #[test]
    fn a_horizon_before_the_first_detection_is_missing_not_an_error() {
        let mut s = shot();
        // The bounce 0.1 s after the first detection: 0.2 s before it no
        // detection had arrived.
        s.bounce_at[0] = Some(SessionTime(100_000_000));
        let t = s.timeliness();
        assert_eq!(t.before_bounce[0][curve_index(200)], None);
        let agg = aggregate([&t]);
        let h = &agg.horizons.first.unwrap()["0.2"];
        assert_eq!((h.rmse, h.missing), (None, 1));
    }
}
