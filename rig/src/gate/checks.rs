//! Checking a run's results against its limits: one [`Check`] per limit.

use super::budgets::Limits;
use crate::results::{Pct, Results};

/// One check: what, its limit, what was measured, and whether it held.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Check {
    pub run: String,
    pub name: String,
    /// `<=` or `>=`.
    pub op: &'static str,
    pub limit: f64,
    /// None when the results do not have the value.
    pub measured: Option<f64>,
    pub pass: bool,
}

fn upper(run: &str, name: &str, limit: f64, measured: Option<f64>) -> Check {
    Check {
        run: run.into(),
        name: name.into(),
        op: "<=",
        limit,
        measured,
        pass: measured.is_some_and(|m| m <= limit),
    }
}

/// A figure of a run's results the gate can check, under its check's name
/// (the JUnit test's, and the report's baseline delta's).
#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    pub name: String,
    /// `None` when the results do not have it (a fast replay's end to end).
    pub value: Option<f64>,
    /// The speed: every other figure is better lower.
    pub higher_is_better: bool,
}

/// Every figure the gate can check, in its checks' order.
pub fn figures(r: &Results) -> Vec<Figure> {
    let lower = |name: &str, value: Option<f64>| Figure {
        name: name.into(),
        value,
        higher_is_better: false,
    };
    let l = &r.latency_us;
    let pct = |p: &Option<Pct>, f: fn(&Pct) -> f64| p.as_ref().map(f);
    let mut out = vec![
        lower("compute_p50_us", pct(&l.compute, |p| p.p50)),
        lower("compute_p99_us", pct(&l.compute, |p| p.p99)),
        lower("compute_max_us", pct(&l.compute, |p| p.max)),
        lower("work_p99_us", pct(&r.work_us, |p| p.p99)),
        lower("end_to_end_p50_us", pct(&l.end_to_end, |p| p.p50)),
        lower("end_to_end_p99_us", pct(&l.end_to_end, |p| p.p99)),
        lower("end_to_end_max_us", pct(&l.end_to_end, |p| p.max)),
        lower("pacing_p99_us", pct(&l.pacing_error, |p| p.p99)),
        lower("pacing_max_us", pct(&l.pacing_error, |p| p.max)),
        lower("deadline_misses", Some(r.deadline_misses as f64)),
        lower("late", Some(r.detections.late as f64)),
        lower("rejected", Some(r.detections.rejected as f64)),
        lower(
            "never_answered",
            r.dut.as_ref().map(|d| d.never_answered as f64),
        ),
    ];
    for (which, stages) in [
        ("first", &r.landing_rmse_m.first.mean),
        ("second", &r.landing_rmse_m.second.mean),
    ] {
        for (s, v) in stages.iter().enumerate() {
            out.push(lower(&format!("landing_{which}_stage{}_m", s + 1), *v));
        }
    }
    timeliness_figures(r, &mut out);
    out.push(lower("spin_prior_rmse_hz", r.spin_prior_rmse_hz));
    out.push(Figure {
        name: "speed_x".into(),
        value: Some(r.speed_x),
        higher_is_better: true,
    });
    out
}

/// Coverage by stage, first statements and the error at each horizon
/// (results-format.md); absent in results written before them.
fn timeliness_figures(r: &Results, out: &mut Vec<Figure>) {
    use crate::scoring::timeliness::{horizon_key, FIRST_HORIZONS_MS, SECOND_HORIZONS_MS};
    let lower = |name: String, value: Option<f64>| Figure {
        name,
        value,
        higher_is_better: false,
    };
    let cov = r.landing_coverage.as_ref();
    let first = r.first_statement_s.as_ref();
    let at = r.landing_at_horizon_m.as_ref();
    for (w, which, horizons) in [
        (0, "first", FIRST_HORIZONS_MS),
        (1, "second", SECOND_HORIZONS_MS),
    ] {
        let stages = cov.and_then(|c| c.landing(w));
        for s in 0..4 {
            out.push(Figure {
                name: format!("coverage_{which}_stage{}", s + 1),
                value: stages.and_then(|v| v[s]),
                higher_is_better: true,
            });
        }
        let st = first.and_then(|f| f.landing(w));
        out.push(lower(
            format!("first_statement_{which}_mean_s"),
            st.and_then(|x| x.mean),
        ));
        out.push(lower(
            format!("first_statement_{which}_max_s"),
            st.and_then(|x| x.max),
        ));
        out.push(lower(
            format!("never_stated_{which}"),
            st.map(|x| x.never_stated as f64),
        ));
        let map = at.and_then(|a| a.landing(w));
        for ms in horizons {
            let key = horizon_key(ms);
            let h = map.and_then(|m| m.get(&key));
            out.push(lower(
                format!("horizon_{which}_{key}s_m"),
                h.and_then(|h| h.rmse),
            ));
            out.push(lower(
                format!("horizon_{which}_{key}s_missing"),
                h.map(|h| h.missing as f64),
            ));
        }
    }
}

/// The limit `limits` sets on a timeliness figure, if any.
fn timeliness_limit(limits: &Limits, name: &str) -> Option<f64> {
    use crate::scoring::timeliness::{horizon_key, FIRST_HORIZONS_MS, SECOND_HORIZONS_MS};
    let landing = |rest: &str| -> Option<(usize, String)> {
        let (which, tail) = rest.split_once('_')?;
        let w = ["first", "second"].iter().position(|x| *x == which)?;
        Some((w, tail.to_string()))
    };
    if let Some(rest) = name.strip_prefix("coverage_") {
        let (w, tail) = landing(rest)?;
        let stage: usize = tail.strip_prefix("stage")?.parse().ok()?;
        let l = [limits.coverage_first_min, limits.coverage_second_min][w]?;
        return l.get(stage.checked_sub(1)?).copied();
    }
    if let Some(rest) = name.strip_prefix("first_statement_") {
        let (w, tail) = landing(rest)?;
        return (tail == "max_s")
            .then_some(limits.first_statement_max_s)
            .flatten()
            .map(|l| l[w]);
    }
    if let Some(rest) = name.strip_prefix("never_stated_") {
        landing(&format!("{rest}_"))?;
        return limits.never_stated_max.map(|v| v as f64);
    }
    let rest = name.strip_prefix("horizon_")?;
    let (w, tail) = landing(rest)?;
    let horizons = [FIRST_HORIZONS_MS, SECOND_HORIZONS_MS][w];
    let (key, what) = tail.split_once("s_")?;
    let k = horizons.iter().position(|&ms| horizon_key(ms) == key)?;
    match what {
        "m" => [limits.horizon_first_m, limits.horizon_second_m][w].map(|l| l[k]),
        "missing" => limits.horizon_missing_max.map(|v| v as f64),
        _ => None,
    }
}

/// The limit `limits` sets on the figure named `name`, if any.
fn limit_of(limits: &Limits, name: &str) -> Option<f64> {
    let count = |v: Option<u64>| v.map(|v| v as f64);
    if let Some(l) = timeliness_limit(limits, name) {
        return Some(l);
    }
    if let Some(rest) = name.strip_prefix("landing_") {
        let (which, stage) = rest.strip_suffix("_m")?.split_once("_stage")?;
        let stage: usize = stage.parse().ok()?;
        let per_stage = match which {
            "first" => limits.landing_first_m,
            "second" => limits.landing_second_m,
            _ => None,
        };
        return per_stage.and_then(|l| l.get(stage.checked_sub(1)?).copied());
    }
    match name {
        "compute_p50_us" => limits.compute_p50_us,
        "compute_p99_us" => limits.compute_p99_us,
        "compute_max_us" => limits.compute_max_us,
        "work_p99_us" => limits.work_p99_us,
        "end_to_end_p50_us" => limits.end_to_end_p50_us,
        "end_to_end_p99_us" => limits.end_to_end_p99_us,
        "end_to_end_max_us" => limits.end_to_end_max_us,
        "pacing_p99_us" => limits.pacing_p99_us,
        "pacing_max_us" => limits.pacing_max_us,
        "deadline_misses" => count(limits.deadline_misses_max),
        "late" => count(limits.late_max),
        "rejected" => count(limits.rejected_max),
        "never_answered" => count(limits.never_answered_max),
        "spin_prior_rmse_hz" => limits.spin_prior_rmse_hz,
        "speed_x" => limits.speed_x_min,
        _ => None,
    }
}

/// Every check `limits` asks of `r` (instructions are checked apart).
pub fn evaluate(run: &str, limits: &Limits, r: &Results) -> Vec<Check> {
    figures(r)
        .into_iter()
        .filter_map(|f| {
            let limit = limit_of(limits, &f.name)?;
            Some(if f.higher_is_better {
                Check {
                    run: run.into(),
                    name: f.name,
                    op: ">=",
                    limit,
                    measured: f.value,
                    pass: f.value.is_some_and(|m| m >= limit),
                }
            } else {
                upper(run, &f.name, limit, f.value)
            })
        })
        .collect()
}

/// The instruction check's result.
pub fn instructions(run: &str, limit: f64, measured: f64) -> Check {
    upper(run, "instructions_per_detection", limit, Some(measured))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_hold_fail_and_missing_values_fail() {
        let json = r#"{"ballrig_results":1,"session":"s","estimator":"fg","spin_prior":"none","mode":"fast","shots":2,
          "detections":{"received":10,"used":9,"rejected":1,"late":0},
          "latency_us":{"compute":{"p50":10.0,"p99":50.0,"max":90.0},"end_to_end":null,"pacing_error":null},
          "deadline_misses":0,
          "landing_rmse_m":{"first":{"mean":[1.0,0.1,null,0.01],"std":[0,0,null,0]},"second":{"mean":[2.0,1.0,0.5,0.1],"std":[0,0,0,0]}},
          "spin_prior_rmse_hz":null,"truth":"session","complete":true}"#;
        let r: Results = serde_json::from_str(json).unwrap();
        let limits = Limits {
            compute_p99_us: Some(60.0),
            compute_max_us: Some(80.0),
            end_to_end_p99_us: Some(2000.0),
            rejected_max: Some(0),
            landing_first_m: Some([2.0, 0.2, 0.1, 0.1]),
            ..Default::default()
        };
        let c = evaluate("r", &limits, &r);
        let get = |n: &str| c.iter().find(|x| x.name == n).unwrap().clone();
        assert!(get("compute_p99_us").pass);
        assert!(!get("compute_max_us").pass);
        assert!(
            !get("end_to_end_p99_us").pass,
            "not measured in fast mode: fails"
        );
        assert!(!get("rejected").pass);
        assert!(get("landing_first_stage2_m").pass);
        assert!(!get("landing_first_stage3_m").pass, "a null stage fails");
    }
}
