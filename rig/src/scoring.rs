//! Scoring: landing error by stage (results-format.md).
//!
//! The detections of a shot, in arrival order, are cut into four quarters
//! by count; after each, the tracker's stated first and second landing are
//! compared horizontally with the truth. Per shot and stage the RMSE of those
//! errors; mean and std over shots. A detection after which the tracker
//! stated nothing (no track yet) contributes no error.
//!
//! A shot keeps two f32 errors per detection while it is open, and only its
//! eight stage values once closed, so memory stays flat over long sessions.

use ballrig_estimator::physics::Vec3;
use serde::Serialize;

/// What the tracker stated after one detection of a shot.
#[derive(Clone, Copy, Debug, Default)]
pub struct Stated {
    pub first: Option<Vec3>,
    pub second: Option<Vec3>,
}

fn horiz(a: &Vec3, b: &Vec3) -> f64 {
    ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt()
}

/// An open shot: the errors after each of its detections (NaN: nothing
/// stated, or no truth).
#[derive(Clone, Debug, Default)]
pub struct ShotScore {
    pub errs: Vec<[f32; 2]>,
    pub truth: [Option<Vec3>; 2],
}

/// A closed shot: RMSE per stage of each landing.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ShotStages {
    pub stages: [[Option<f64>; 4]; 2],
    pub has_truth: bool,
}

impl ShotScore {
    pub fn push(&mut self, st: &Stated) {
        let e = |p: Option<Vec3>, t: Option<Vec3>| match (p, t) {
            (Some(p), Some(t)) => horiz(&p, &t) as f32,
            _ => f32::NAN,
        };
        self.errs
            .push([e(st.first, self.truth[0]), e(st.second, self.truth[1])]);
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

    pub fn close(&self) -> ShotStages {
        ShotStages {
            stages: [self.stage_rmse(0), self.stage_rmse(1)],
            has_truth: self.truth.iter().any(|t| t.is_some()),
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
            s.push(&Stated {
                first: (k >= 2).then(|| Vec3::new(5.0 + 0.1 * k as f64, 0.0, 0.0)),
                second: Some(Vec3::zeros()),
            });
        }
        let r = s.stage_rmse(0);
        assert_eq!(r[0], None, "no statement in the first quarter");
        assert!(
            (r[1].unwrap() - (0.2f64.powi(2) + 0.3f64.powi(2)).sqrt() / 2f64.sqrt()).abs() < 1e-6
        );
        assert_eq!(s.stage_rmse(1), [None; 4], "no truth for the second");
        let agg = landing_rmse(&[s.close(), s.close()]);
        assert_eq!(agg.first.std[1], Some(0.0));
    }
}
