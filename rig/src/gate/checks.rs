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

/// Every check `limits` asks of `r` (instructions are checked apart).
pub fn evaluate(run: &str, limits: &Limits, r: &Results) -> Vec<Check> {
    let mut out = Vec::new();
    let l = &r.latency_us;
    let pct = |p: &Option<Pct>, f: fn(&Pct) -> f64| p.as_ref().map(f);
    let lat: [(&str, Option<f64>, Option<f64>); 9] = [
        (
            "compute_p50_us",
            limits.compute_p50_us,
            pct(&l.compute, |p| p.p50),
        ),
        (
            "compute_p99_us",
            limits.compute_p99_us,
            pct(&l.compute, |p| p.p99),
        ),
        (
            "compute_max_us",
            limits.compute_max_us,
            pct(&l.compute, |p| p.max),
        ),
        (
            "work_p99_us",
            limits.work_p99_us,
            pct(&r.work_us, |p| p.p99),
        ),
        (
            "end_to_end_p50_us",
            limits.end_to_end_p50_us,
            pct(&l.end_to_end, |p| p.p50),
        ),
        (
            "end_to_end_p99_us",
            limits.end_to_end_p99_us,
            pct(&l.end_to_end, |p| p.p99),
        ),
        (
            "end_to_end_max_us",
            limits.end_to_end_max_us,
            pct(&l.end_to_end, |p| p.max),
        ),
        (
            "pacing_p99_us",
            limits.pacing_p99_us,
            pct(&l.pacing_error, |p| p.p99),
        ),
        (
            "pacing_max_us",
            limits.pacing_max_us,
            pct(&l.pacing_error, |p| p.max),
        ),
    ];
    for (name, limit, measured) in lat {
        if let Some(limit) = limit {
            out.push(upper(run, name, limit, measured));
        }
    }
    let counts: [(&str, Option<u64>, u64); 3] = [
        (
            "deadline_misses",
            limits.deadline_misses_max,
            r.deadline_misses,
        ),
        ("late", limits.late_max, r.detections.late),
        ("rejected", limits.rejected_max, r.detections.rejected),
    ];
    for (name, limit, measured) in counts {
        if let Some(limit) = limit {
            out.push(upper(run, name, limit as f64, Some(measured as f64)));
        }
    }
    for (which, limit, stages) in [
        (
            "first",
            limits.landing_first_m,
            &r.landing_rmse_m.first.mean,
        ),
        (
            "second",
            limits.landing_second_m,
            &r.landing_rmse_m.second.mean,
        ),
    ] {
        if let Some(limit) = limit {
            for s in 0..4 {
                out.push(upper(
                    run,
                    &format!("landing_{which}_stage{}_m", s + 1),
                    limit[s],
                    stages[s],
                ));
            }
        }
    }
    if let Some(limit) = limits.spin_prior_rmse_hz {
        out.push(upper(
            run,
            "spin_prior_rmse_hz",
            limit,
            r.spin_prior_rmse_hz,
        ));
    }
    if let Some(limit) = limits.speed_x_min {
        let m = Some(r.speed_x);
        out.push(Check {
            run: run.into(),
            name: "speed_x".into(),
            op: ">=",
            limit,
            measured: m,
            pass: r.speed_x >= limit,
        });
    }
    out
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
