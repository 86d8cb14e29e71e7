//! Scoring: landing error by stage (results-format.md).
//!
//! The detections of a shot, in arrival order, are cut into four quarters
//! by count; after each, the tracker's stated first and second landing are
//! compared horizontally with the truth. Per shot and stage the RMSE of those
//! errors; mean and std over shots. A detection after which the tracker
//! stated nothing (no track yet) contributes no error.
//!
//! A shot keeps two f32 errors per detection while it is open, and only its
//! stage values and timeliness once closed, so memory stays flat over long
//! sessions. [`timeliness`] scores when a landing was in force.

pub mod timeliness;

use crate::drive::{Consumer, Delivery, Event, Kind};
use crate::truth::SessionTruth;
use ballrig_estimator::physics::{Vec3, HZ};
use ballrig_estimator::tracker::Estimate;
use ballrig_timing::time::SessionTime;
use serde::Serialize;
use std::collections::BTreeMap;
pub use timeliness::InForce;
use timeliness::ShotTimeliness;

/// What the tracker stated after one detection of a shot.
#[derive(Clone, Copy, Debug, Default)]
pub struct Stated {
    pub first: Option<Vec3>,
    pub second: Option<Vec3>,
}

fn horiz(a: &Vec3, b: &Vec3) -> f64 {
    ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt()
}

/// The landing error scored: the horizontal distance (m) of a stated
/// landing from the true one; NaN where either is missing.
pub fn landing_error(stated: Option<Vec3>, truth: Option<Vec3>) -> f64 {
    match (stated, truth) {
        (Some(p), Some(t)) => horiz(&p, &t),
        _ => f64::NAN,
    }
}

/// An open shot: the errors after each of its detections (NaN: nothing
/// stated, or no truth).
#[derive(Clone, Debug, Default)]
pub struct ShotScore {
    pub errs: Vec<[f32; 2]>,
    /// Stated (x, y) of the first and second landing (NaN: none).
    pub pos: Vec<[f32; 4]>,
    pub truth: [Option<Vec3>; 2],
    pub id: u32,
    /// Estimated positions after each detection.
    pub track: Vec<[f32; 3]>,
    /// The true path (from the session), for reports.
    pub true_path: Vec<[f64; 3]>,
    /// Session time (ns) from which the statement after each detection was
    /// in force ([`InForce`]).
    pub at_ns: Vec<i64>,
    /// When the shot's first detection went on the wire, ns.
    pub first_send_ns: i64,
    pub bounce_at: [Option<SessionTime>; 2],
}

/// What a report shows of one shot: the truth, where the tracker stated
/// each landing at the end of each stage, and (for the first shots) the
/// errors against the number of detections.
#[derive(Clone, Debug, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct ShotDetail {
    pub shot: u32,
    pub detections: usize,
    pub truth: [Option<[f64; 2]>; 2],
    /// [landing][stage] this shot's landing RMSE, m (what a report pairs
    /// shot by shot against a baseline).
    #[serde(default)]
    pub rmse_by_stage: [[Option<f64>; 4]; 2],
    /// [landing][stage] stated (x, y) after the stage's last detection.
    pub stated_end_of_stage: [[Option<[f64; 2]>; 4]; 2],
    /// (detections so far, first error, second error), at most 64 points.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub error_series: Vec<(usize, Option<f32>, Option<f32>)>,
    /// The estimated and the true path (x, y, z), at most 64 points each,
    /// for the side view (same shots as the error series).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub estimated_path: Vec<[f32; 3]>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub true_path: Vec<[f32; 3]>,
}

/// A closed shot: RMSE per stage of each landing.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ShotStages {
    pub stages: [[Option<f64>; 4]; 2],
    pub has_truth: bool,
    pub timely: ShotTimeliness,
    pub detail: ShotDetail,
}

impl ShotScore {
    pub fn push_position(&mut self, p: Option<Vec3>) {
        self.track
            .push(p.map_or([f32::NAN; 3], |p| [p.x as f32, p.y as f32, p.z as f32]));
    }

    /// What was stated after one detection, in force from `at_ns`.
    pub fn push(&mut self, st: &Stated, at_ns: i64) {
        self.at_ns.push(at_ns);
        let e = |p, t| landing_error(p, t) as f32;
        self.errs
            .push([e(st.first, self.truth[0]), e(st.second, self.truth[1])]);
        let xy = |p: Option<Vec3>| p.map_or([f32::NAN; 2], |p| [p.x as f32, p.y as f32]);
        let (a, b) = (xy(st.first), xy(st.second));
        self.pos.push([a[0], a[1], b[0], b[1]]);
    }

    /// RMSE per stage for landing `which` (0 first, 1 second).
    pub fn stage_rmse(&self, which: usize) -> [Option<f64>; 4] {
        let mut out = [None; 4];
        if self.truth[which].is_none() {
            return out;
        }
        let n = self.errs.len();
        for (s, o) in out.iter_mut().enumerate() {
            let (a, b) = (s * n / 4, (s + 1) * n / 4);
            let (sum, k) = self.errs[a..b]
                .iter()
                .map(|e| e[which])
                .filter(|e| !e.is_nan())
                .fold((0.0f64, 0usize), |(s, k), e| {
                    (s + (e as f64).powi(2), k + 1)
                });
            if k > 0 {
                *o = Some((sum / k as f64).sqrt());
            }
        }
        out
    }

    /// Closes the shot; `series` keeps its error-vs-detections curve.
    pub fn close(&self, series: bool) -> ShotStages {
        let n = self.pos.len();
        let opt = |x: f32| (!x.is_nan()).then_some(x);
        let mut end = [[None; 4]; 2];
        for (s, _) in [0; 4].iter().enumerate() {
            let last = ((s + 1) * n / 4).checked_sub(1).filter(|&i| i < n);
            if let Some(i) = last {
                let p = self.pos[i];
                for (w, k) in [(0, 0), (1, 2)] {
                    if !p[k].is_nan() {
                        end[w][s] = Some([p[k] as f64, p[k + 1] as f64]);
                    }
                }
            }
        }
        let thin = |v: &[[f32; 3]]| -> Vec<[f32; 3]> {
            let step = v.len().div_ceil(64).max(1);
            v.iter()
                .step_by(step)
                .filter(|p| !p[0].is_nan())
                .copied()
                .collect()
        };
        let (estimated_path, true_path) = if series {
            let t: Vec<[f32; 3]> = self
                .true_path
                .iter()
                .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
                .collect();
            (thin(&self.track), thin(&t))
        } else {
            (Vec::new(), Vec::new())
        };
        let error_series = if series && n > 0 {
            let step = n.div_ceil(64);
            (0..n)
                .step_by(step)
                .map(|i| (i + 1, opt(self.errs[i][0]), opt(self.errs[i][1])))
                .collect()
        } else {
            Vec::new()
        };
        let stages = [self.stage_rmse(0), self.stage_rmse(1)];
        ShotStages {
            stages,
            timely: self.timeliness(),
            has_truth: self.truth.iter().any(|t| t.is_some()),
            detail: ShotDetail {
                shot: self.id,
                detections: n,
                truth: self.truth.map(|t| t.map(|t| [t.x, t.y])),
                rmse_by_stage: stages,
                stated_end_of_stage: end,
                error_series,
                estimated_path,
                true_path,
            },
        }
    }
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct StageStats {
    pub mean: [Option<f64>; 4],
    pub std: [Option<f64>; 4],
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct LandingRmse {
    pub first: StageStats,
    pub second: StageStats,
}

fn stats(per_shot: &[[Option<f64>; 4]]) -> StageStats {
    let mut mean = [None; 4];
    let mut std = [None; 4];
    for s in 0..4 {
        let v: Vec<f64> = per_shot.iter().filter_map(|r| r[s]).collect();
        if v.is_empty() {
            continue;
        }
        let m = v.iter().sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64;
        mean[s] = Some(m);
        std[s] = Some(var.sqrt());
    }
    StageStats { mean, std }
}

/// Aggregates shots into the results' landing block.
pub fn landing_rmse(shots: &[ShotStages]) -> LandingRmse {
    let first: Vec<_> = shots.iter().map(|s| s.stages[0]).collect();
    let second: Vec<_> = shots.iter().map(|s| s.stages[1]).collect();
    LandingRmse {
        first: stats(&first),
        second: stats(&second),
    }
}

/// Scores a run from its event stream against the truth: each shot's
/// landing errors after each of its detections, and the spin priors'
/// errors.
pub struct Scorer {
    truth: SessionTruth,
    /// Per shot, what the tracker stated after each of its detections.
    open: BTreeMap<u32, ShotScore>,
    pub scores: Vec<ShotStages>,
    pub spin_errors_hz: Vec<f64>,
    pub in_force: InForce,
}

impl Consumer for Scorer {
    fn on_event(&mut self, e: &Event) {
        match e {
            Event::ShotStarted {
                shot,
                prior,
                from_label: true,
                ..
            } => self.spin_error(*shot, prior.mean),
            Event::PriorSet { shot, prior, .. } => {
                // A shot the TCN gave nothing keeps the zero-mean prior.
                let used = prior.as_ref().map_or(Vec3::zeros(), |p| p.mean);
                self.spin_error(*shot, used)
            }
            Event::Detection(p) if p.outcome().is_some() => {
                if let Kind::Detection { stamp, .. } = p.delivery.kind {
                    self.score(stamp, &p.delivery, &p.estimate);
                }
            }
            Event::Finished { .. } => self.finish(),
            _ => {}
        }
    }
}

impl Scorer {
    pub fn new(truth: SessionTruth) -> Self {
        Self {
            truth,
            open: BTreeMap::new(),
            scores: Vec::new(),
            spin_errors_hz: Vec::new(),
            in_force: InForce::OnArrival,
        }
    }

    fn spin_error(&mut self, shot: u32, used: Vec3) {
        if let Some(w) = self.truth.shots.get(&shot).and_then(|s| s.spin) {
            self.spin_errors_hz.push((used - w).norm() / HZ);
        }
    }

    fn score(&mut self, stamp: SessionTime, d: &Delivery, est: &Option<Estimate>) {
        let Some((id, bounces, bounce_at)) = self
            .truth
            .shot_at(stamp)
            .map(|s| (s.id, s.bounces, s.bounce_at))
        else {
            return;
        };
        let want_path = self.scores.len() + self.open.len() < 6;
        let st = Stated {
            first: est.and_then(|e| e.first.map(|l| l.p)),
            second: est.and_then(|e| e.second.map(|l| l.p)),
        };
        if !self.open.contains_key(&id) {
            // A shot two before this one gets no more detections: close it.
            while let Some((&old, _)) = self.open.first_key_value() {
                if old + 1 >= id {
                    break;
                }
                let s = self.open.remove(&old).expect("present");
                self.scores.push(s.close(self.scores.len() < 4));
            }
        }
        let score = self.open.entry(id).or_insert_with(|| ShotScore {
            errs: Vec::with_capacity(2048),
            pos: Vec::with_capacity(2048),
            truth: bounces,
            id,
            track: Vec::new(),
            true_path: Vec::new(),
            at_ns: Vec::with_capacity(2048),
            first_send_ns: d.send.ns(),
            bounce_at,
        });
        score.first_send_ns = score.first_send_ns.min(d.send.ns());
        let at_ns = match self.in_force {
            InForce::OnArrival => d.arrival.ns(),
            InForce::AfterSend(ns) => d.send.ns() + ns,
        };
        if want_path && score.true_path.is_empty() {
            if let Some(t) = self.truth.shots.get(&id) {
                score.true_path = t.path.clone();
            }
        }
        if want_path {
            score.push_position(est.map(|e| e.state.p));
        }
        score.push(&st, at_ns);
    }

    /// Closes the open shots, in shot order.
    fn finish(&mut self) {
        let open = std::mem::take(&mut self.open);
        for s in open.into_values() {
            let series = self.scores.len() < 4;
            self.scores.push(s.close(series));
        }
    }

    /// The shots scored against a truth.
    pub fn scored(&self) -> impl Iterator<Item = &ShotStages> {
        self.scores.iter().filter(|s| s.has_truth)
    }

    /// Coverage, first statements and horizons over the shots scored.
    pub fn timeliness(&self) -> timeliness::Timeliness {
        timeliness::aggregate(self.scored().map(|s| &s.timely))
    }

    pub fn spin_prior_rmse_hz(&self) -> Option<f64> {
        if self.spin_errors_hz.is_empty() {
            return None;
        }
        let n = self.spin_errors_hz.len() as f64;
        Some((self.spin_errors_hz.iter().map(|e| e * e).sum::<f64>() / n).sqrt())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stages_are_quarters_by_count_and_skip_silence() {
        let truth = Vec3::new(5.0, 0.0, 0.0);
        let mut s = ShotScore {
            truth: [Some(truth), None],
            ..Default::default()
        };
        for k in 0..8 {
            s.push(
                &Stated {
                    first: (k >= 2).then(|| Vec3::new(5.0 + 0.1 * k as f64, 0.0, 0.0)),
                    second: Some(Vec3::zeros()),
                },
                k,
            );
        }
        let r = s.stage_rmse(0);
        assert_eq!(r[0], None, "no statement in the first quarter");
        assert!(
            (r[1].unwrap() - (0.2f64.powi(2) + 0.3f64.powi(2)).sqrt() / 2f64.sqrt()).abs() < 1e-6
        );
        assert_eq!(s.stage_rmse(1), [None; 4], "no truth for the second");
        let agg = landing_rmse(&[s.close(false), s.close(true)]);
        assert_eq!(s.close(true).detail.stated_end_of_stage[0][0], None);
        assert_eq!(
            s.close(true).detail.stated_end_of_stage[0][3],
            Some([5.7f32 as f64, 0.0])
        );
        assert_eq!(agg.first.std[1], Some(0.0));
    }
}
