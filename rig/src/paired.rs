//! Deltas a reader can trust: per landing and stage, the paired per-shot
//! difference between a run and its baseline (the same shots replayed by
//! both), its mean and a bootstrap 95 % interval. A mean over 20 shots
//! moves with one unlucky flight; the interval says whether the change is
//! more than the shots' own spread.
//!
//! A regression is an interval wholly above the tolerance (`tol` times the
//! baseline's mean plus 5 mm, the same tolerance as the mean rule), an
//! improvement one wholly below its negative, the rest "no change shown".

use crate::results::Results;
use rand::{Rng, SeedableRng};
use std::collections::BTreeMap;

/// Bootstrap resamples per interval, and the seed of the first (each
/// metric's stream is seeded apart, so the report is the same every time).
pub const RESAMPLES: usize = 2000;
pub const SEED: u64 = 1;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    Regression,
    Improvement,
    NoChangeShown,
}

impl Verdict {
    pub fn name(self) -> &'static str {
        match self {
            Verdict::Regression => "REGRESSION",
            Verdict::Improvement => "improvement",
            Verdict::NoChangeShown => "no change shown",
        }
    }
}

/// One metric of one run against its baseline, paired shot by shot.
#[derive(Clone, Debug, PartialEq)]
pub struct Paired {
    /// A results file's name, or a corpus's session kind and run
    /// (`corpus simulated/fg`) pooled over its cells.
    pub run: String,
    pub metric: String,
    /// Shots both scored at this stage.
    pub shots: usize,
    pub baseline_mean: f64,
    /// Mean of (now - baseline) over the paired shots, and its 95 %
    /// bootstrap interval.
    pub mean: f64,
    pub lo: f64,
    pub hi: f64,
    pub tolerance: f64,
    pub verdict: Verdict,
    /// The shots that moved most: (shot, baseline, now), largest change
    /// first, at most three, none that did not move; a shot is its id, or
    /// `CELL#id` pooled.
    pub moved: Vec<(String, f64, f64)>,
}

/// Per-shot values of `r` by shot id, for landing `w` and stage `s`.
fn per_shot(r: &Results, w: usize, s: usize) -> BTreeMap<u32, f64> {
    r.shots_detail
        .iter()
        .filter_map(|d| Some((d.shot, d.rmse_by_stage[w][s]?)))
        .collect()
}

/// The mean of `d` and the 2.5 and 97.5 percentiles of the means of
/// `RESAMPLES` resamples with replacement.
pub fn bootstrap(d: &[f64], seed: u64) -> (f64, f64, f64) {
    let n = d.len();
    let mean = d.iter().sum::<f64>() / n as f64;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut means: Vec<f64> = (0..RESAMPLES)
        .map(|_| (0..n).map(|_| d[rng.random_range(0..n)]).sum::<f64>() / n as f64)
        .collect();
    means.sort_by(f64::total_cmp);
    let at = |q: f64| means[((q * RESAMPLES as f64) as usize).min(RESAMPLES - 1)];
    (mean, at(0.025), at(0.975))
}

/// Every landing-by-stage metric with at least two shots paired: for a
/// corpus (`kinds`: results name -> session kind and run), each kind and
/// run pooled over its cells first, the same shots of every session
/// paired; then every run both folders hold on the same session.
pub fn paired(
    new: &BTreeMap<String, Results>,
    old: &BTreeMap<String, Results>,
    kinds: &BTreeMap<String, (String, String)>,
    tol: f64,
) -> Vec<Paired> {
    let both: BTreeMap<&str, (&Results, &Results)> = new
        .iter()
        .filter_map(|(name, n)| {
            let o = old.get(name).filter(|o| o.session == n.session)?;
            Some((name.as_str(), (n, o)))
        })
        .collect();
    let mut out = Vec::new();
    let mut stream = SEED;
    let mut pooled: BTreeMap<String, Vec<Cell<'_>>> = BTreeMap::new();
    for (name, &pair) in &both {
        if let Some((kind, run)) = kinds.get(*name) {
            pooled
                .entry(format!("corpus {kind}/{run}"))
                .or_default()
                .push((name, pair));
        }
    }
    for (label, cells) in &pooled {
        out.extend(group(label, cells, true, tol, &mut stream));
    }
    for (name, &pair) in &both {
        out.extend(group(name, &[(name, pair)], false, tol, &mut stream));
    }
    out
}

/// A results name and its (now, baseline).
type Cell<'a> = (&'a str, (&'a Results, &'a Results));

/// The metrics of one group of cells (now, baseline), each shot paired
/// with itself; `stream` seeds each metric's bootstrap apart.
fn group(label: &str, cells: &[Cell<'_>], pooled: bool, tol: f64, stream: &mut u64) -> Vec<Paired> {
    let mut out = Vec::new();
    for (w, which) in [(0, "first"), (1, "second")] {
        for s in 0..4 {
            *stream += 1;
            let mut pairs: Vec<(String, f64, f64)> = Vec::new();
            for (name, (n, o)) in cells {
                let (a, b) = (per_shot(o, w, s), per_shot(n, w, s));
                pairs.extend(a.iter().filter_map(|(id, &x)| {
                    let shot = if pooled {
                        format!("{name}#{id}")
                    } else {
                        id.to_string()
                    };
                    Some((shot, x, *b.get(id)?))
                }));
            }
            if pairs.len() < 2 {
                continue;
            }
            let d: Vec<f64> = pairs.iter().map(|p| p.2 - p.1).collect();
            let (mean, lo, hi) = bootstrap(&d, *stream);
            let baseline_mean = pairs.iter().map(|p| p.1).sum::<f64>() / pairs.len() as f64;
            let tolerance = tol * baseline_mean + 0.005;
            let verdict = if lo > tolerance {
                Verdict::Regression
            } else if hi < -tolerance {
                Verdict::Improvement
            } else {
                Verdict::NoChangeShown
            };
            let shots = pairs.len();
            let mut moved = pairs;
            moved.retain(|p| p.2 != p.1);
            moved.sort_by(|x, y| (y.2 - y.1).abs().total_cmp(&(x.2 - x.1).abs()));
            moved.truncate(3);
            out.push(Paired {
                run: label.to_string(),
                metric: format!("landing_{which}_stage{}_m", s + 1),
                shots,
                baseline_mean,
                mean,
                lo,
                hi,
                tolerance,
                verdict,
                moved,
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The interval by the definition, in a second way: the resampled
    /// means' percentiles bracket the mean, shrink as the spread does, and
    /// a shift of every shot by more than the spread is shown.
    #[test]
    fn the_interval_brackets_the_mean_and_a_real_shift_is_shown() {
        let noise: Vec<f64> = (0..20)
            .map(|k| 0.01 * ((k * 7 % 11) as f64 - 5.0))
            .collect();
        let (m, lo, hi) = bootstrap(&noise, 3);
        assert!(lo < m && m < hi, "{lo} {m} {hi}");
        // The standard error of 20 values with std ~0.032 is ~0.007: the
        // 95 % interval is about +-0.014 wide, well under 0.05.
        assert!(hi - lo < 0.05 && hi - lo > 0.01, "{lo} {hi}");
        let shifted: Vec<f64> = noise.iter().map(|x| x + 0.1).collect();
        let (m2, lo2, _) = bootstrap(&shifted, 3);
        assert!((m2 - m - 0.1).abs() < 1e-12 && lo2 > 0.07, "{lo2}");
        assert_eq!(bootstrap(&noise, 3), bootstrap(&noise, 3), "seeded");
    }
}
