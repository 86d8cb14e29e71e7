//! Reports: Markdown and one self-contained HTML file (inline SVG) from a
//! folder of results JSONs, with deltas against a baseline folder (the
//! previous release's) and regressions flagged; and merging of shard
//! folders.

pub mod svg;

use crate::results::Results;
use std::collections::BTreeMap;
use std::fmt::Write;
use std::path::Path;

/// Results by run name (file stem).
/// The results-format version this reader reads.
pub const RESULTS_VERSION: u64 = 1;

/// One results file: refused, naming the file, when it is not one, or is
/// of a later format version than this reader's (results-format.md).
pub fn read_results(p: &Path, text: &str) -> anyhow::Result<Results> {
    let v: serde_json::Value = serde_json::from_str(text)
        .map_err(|e| anyhow::anyhow!("{}: not JSON: {e}", p.display()))?;
    match v.get("ballrig_results").and_then(serde_json::Value::as_u64) {
        None => anyhow::bail!(
            "{}: not a results file (no `ballrig_results` version)",
            p.display()
        ),
        Some(n) if n > RESULTS_VERSION || n == 0 => anyhow::bail!(
            "{}: results format version {n}; this ballrig reads version {RESULTS_VERSION}",
            p.display()
        ),
        Some(_) => {}
    }
    serde_json::from_value(v)
        .map_err(|e| anyhow::anyhow!("{}: not a results file: {e}", p.display()))
}

pub fn load_dir(dir: &Path) -> anyhow::Result<BTreeMap<String, Results>> {
    let mut out = BTreeMap::new();
    let entries = std::fs::read_dir(dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
    for e in entries {
        let p = e?.path();
        if p.extension().and_then(|x| x.to_str()) != Some("json") {
            continue;
        }
        let text =
            std::fs::read_to_string(&p).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
        let r = read_results(&p, &text)?;
        out.insert(
            p.file_stem()
                .unwrap_or_default()
                .to_string_lossy()
                .to_string(),
            r,
        );
    }
    anyhow::ensure!(!out.is_empty(), "{}: no results JSON files", dir.display());
    Ok(out)
}

/// A change against the baseline.
#[derive(Clone, Debug, PartialEq)]
pub struct Delta {
    pub run: String,
    pub metric: String,
    pub old: f64,
    pub new: f64,
    pub regression: bool,
}

/// Landing RMSE deltas per run, stage and bounce: a regression is worse by
/// more than `tol` (relative) plus 5 mm.
pub fn deltas(
    new: &BTreeMap<String, Results>,
    old: &BTreeMap<String, Results>,
    tol: f64,
) -> Vec<Delta> {
    let mut out = Vec::new();
    for (name, n) in new {
        let Some(o) = old.get(name) else {
            continue;
        };
        for (which, a, b) in [
            (
                "first",
                &n.landing_rmse_m.first.mean,
                &o.landing_rmse_m.first.mean,
            ),
            (
                "second",
                &n.landing_rmse_m.second.mean,
                &o.landing_rmse_m.second.mean,
            ),
        ] {
            for s in 0..4 {
                if let (Some(x), Some(y)) = (a[s], b[s]) {
                    out.push(Delta {
                        run: name.clone(),
                        metric: format!("landing {which} stage {}", s + 1),
                        old: y,
                        new: x,
                        regression: x > y * (1.0 + tol) + 0.005,
                    });
                }
            }
        }
    }
    out
}

fn f(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.3}")).unwrap_or_else(|| "-".into())
}

fn label(name: &str, r: &Results) -> String {
    // A run that did not finish is not an ordinary run: its figures cover
    // part of the session.
    let cut = if r.complete { "" } else { " **INCOMPLETE**" };
    format!("{name} ({} {} {}){cut}", r.estimator, r.spin_prior, r.mode)
}

pub fn markdown(runs: &BTreeMap<String, Results>, deltas: &[Delta]) -> String {
    let mut s =
        String::from("# ballrig report\n\n## Landing RMSE by stage (m, mean over shots)\n\n");
    s.push_str("| run | shots | first 1 | first 2 | first 3 | first 4 | second 1 | second 2 | second 3 | second 4 |\n|---|---|---|---|---|---|---|---|---|---|\n");
    for (name, r) in runs {
        let (a, b) = (&r.landing_rmse_m.first.mean, &r.landing_rmse_m.second.mean);
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            label(name, r),
            r.shots,
            f(a[0]),
            f(a[1]),
            f(a[2]),
            f(a[3]),
            f(b[0]),
            f(b[1]),
            f(b[2]),
            f(b[3])
        );
    }
    s.push_str("\n## Latency (us)\n\n| run | compute p50 | compute p99 | compute max | end-to-end p99 | pacing p99 | deadline misses |\n|---|---|---|---|---|---|---|\n");
    for (name, r) in runs {
        let l = &r.latency_us;
        let g = |p: &Option<crate::results::Pct>, k: fn(&crate::results::Pct) -> f64| {
            p.as_ref()
                .map(|p| format!("{:.1}", k(p)))
                .unwrap_or_else(|| "-".into())
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} |",
            label(name, r),
            g(&l.compute, |p| p.p50),
            g(&l.compute, |p| p.p99),
            g(&l.compute, |p| p.max),
            g(&l.end_to_end, |p| p.p99),
            g(&l.pacing_error, |p| p.p99),
            r.deadline_misses
        );
    }
    if runs.values().any(|r| !r.camera_residuals_px.is_empty()) {
        s.push_str("\n## Calibration health (post-fit reprojection residual, px)\n\n| run | camera | median | p90 | used / received | |\n|---|---|---|---|---|---|\n");
        for (name, r) in runs {
            for (c, h) in &r.camera_residuals_px {
                let flag = if r.suspect_cameras.iter().any(|&x| x.to_string() == *c) {
                    "**SUSPECT**"
                } else {
                    ""
                };
                let cut = if r.complete { "" } else { " **INCOMPLETE**" };
                let _ = writeln!(
                    s,
                    "| {name}{cut} | {c} | {} | {} | {} / {} | {flag} |",
                    f(h.median),
                    f(h.p90),
                    h.used,
                    h.received
                );
            }
        }
    }
    if !deltas.is_empty() {
        let n = deltas.iter().filter(|d| d.regression).count();
        let _ = writeln!(s, "\n## Against the baseline: {n} regressions\n\n| run | metric | baseline | now | change | |\n|---|---|---|---|---|---|");
        for d in deltas {
            let _ = writeln!(
                s,
                "| {} | {} | {:.3} | {:.3} | {:+.1} % | {} |",
                d.run,
                d.metric,
                d.old,
                d.new,
                100.0 * (d.new - d.old) / d.old.max(1e-9),
                if d.regression { "**REGRESSION**" } else { "" }
            );
        }
    }
    s
}

pub fn html(runs: &BTreeMap<String, Results>, deltas: &[Delta]) -> String {
    let md = markdown(runs, deltas);
    let mut body = String::new();
    // Tables: render the Markdown tables as HTML.
    for block in md.split("\n\n") {
        if let Some(t) = block.strip_prefix("# ") {
            let _ = write!(body, "<h1>{t}</h1>");
        } else if let Some(t) = block.strip_prefix("## ") {
            let _ = write!(body, "<h2>{t}</h2>");
        } else if block.starts_with('|') {
            body.push_str("<table>");
            for (i, line) in block.lines().enumerate() {
                if i == 1 {
                    continue;
                }
                let cells: Vec<&str> = line.trim_matches('|').split('|').map(str::trim).collect();
                let tag = if i == 0 { "th" } else { "td" };
                let row: String = cells
                    .iter()
                    .map(|c| {
                        let c = c
                            .replace("**REGRESSION**", "<b class=reg>REGRESSION</b>")
                            .replace("**SUSPECT**", "<b class=reg>SUSPECT</b>")
                            .replace("**INCOMPLETE**", "<b class=reg>INCOMPLETE</b>");
                        format!("<{tag}>{c}</{tag}>")
                    })
                    .collect();
                let _ = write!(body, "<tr>{row}</tr>");
            }
            body.push_str("</table>");
        }
    }
    body.push_str("<h2>Plots</h2><div class=grid>");
    let stages = ["1", "2", "3", "4"];
    for (which, title) in [
        (1usize, "Second landing: RMSE by stage"),
        (0, "First landing: RMSE by stage"),
    ] {
        let series: Vec<(String, Vec<Option<f64>>)> = runs
            .iter()
            .map(|(n, r)| {
                (
                    label(n, r),
                    if which == 0 {
                        r.landing_rmse_m.first.mean.to_vec()
                    } else {
                        r.landing_rmse_m.second.mean.to_vec()
                    },
                )
            })
            .collect();
        body.push_str(&svg::bars(title, "RMSE (m, log)", &stages, &series, true));
    }
    let cdf: Vec<(String, Vec<(f64, f64)>)> = runs
        .iter()
        .filter_map(|(n, r)| {
            r.latency_cdf_us
                .get("compute")
                .map(|c| (label(n, r), c.iter().map(|&(q, v)| (v, q)).collect()))
        })
        .collect();
    if !cdf.is_empty() {
        body.push_str(&svg::lines(
            "Compute per detection: CDF",
            "us",
            "fraction",
            &cdf,
            false,
        ));
    }
    let e2e: Vec<(String, Vec<(f64, f64)>)> = runs
        .iter()
        .filter_map(|(n, r)| {
            r.latency_cdf_us
                .get("end_to_end")
                .map(|c| (label(n, r), c.iter().map(|&(q, v)| (v, q)).collect()))
        })
        .collect();
    if !e2e.is_empty() {
        body.push_str(&svg::lines(
            "End to end (send to prediction): CDF",
            "us",
            "fraction",
            &e2e,
            false,
        ));
    }
    // The shot views show the factor graph's run when there is one.
    let with_detail = |r: &Results| r.shots_detail.iter().any(|s| !s.error_series.is_empty());
    let chosen = runs
        .iter()
        .find(|(_, r)| r.estimator == "fg" && with_detail(r))
        .or_else(|| runs.iter().find(|(_, r)| with_detail(r)));
    if let Some((name, r)) = chosen {
        let mut series = Vec::new();
        for s in r
            .shots_detail
            .iter()
            .filter(|s| !s.error_series.is_empty())
            .take(4)
        {
            let pts: Vec<(f64, f64)> = s
                .error_series
                .iter()
                .filter_map(|&(k, _, e)| e.map(|e| (k as f64, e as f64)))
                .collect();
            series.push((format!("shot {}", s.shot), pts));
        }
        body.push_str(&svg::lines(
            &format!("Second-landing error against detections: {name}"),
            "detections of the shot",
            "error (m, log)",
            &series,
            true,
        ));
        // Top view: true landings and what was stated at the end of stages 2 and 4.
        let mut sets: Vec<svg::PointSet> = Vec::new();
        for (w, wname) in [(0usize, "first"), (1, "second")] {
            sets.push((
                format!("true {wname} bounce"),
                2 * w,
                'o',
                r.shots_detail
                    .iter()
                    .filter_map(|s| s.truth[w].map(|t| (t[0], t[1])))
                    .collect(),
            ));
            sets.push((
                format!("stated {wname}, end of stage 2"),
                2 * w + 1,
                'x',
                r.shots_detail
                    .iter()
                    .filter_map(|s| s.stated_end_of_stage[w][1].map(|t| (t[0], t[1])))
                    .collect(),
            ));
        }
        body.push_str(&svg::court(
            &format!("Top view: landings, {name}"),
            (-13.0, 19.0),
            (-7.0, 7.0),
            &sets,
        ));
        let mut side = Vec::new();
        for s in r
            .shots_detail
            .iter()
            .filter(|s| !s.estimated_path.is_empty())
            .take(2)
        {
            let xz = |v: &[[f32; 3]]| {
                v.iter()
                    .map(|p| (p[0] as f64, p[2] as f64))
                    .collect::<Vec<_>>()
            };
            if !s.true_path.is_empty() {
                side.push((format!("shot {} true", s.shot), xz(&s.true_path)));
            }
            side.push((format!("shot {} estimated", s.shot), xz(&s.estimated_path)));
        }
        if !side.is_empty() {
            body.push_str(&svg::lines(
                &format!("Side view: paths, {name}"),
                "x along the court (m)",
                "height z (m)",
                &side,
                false,
            ));
        }
    }
    body.push_str("</div>");
    format!(
        "<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>ballrig report</title><style>\
body{{font-family:sans-serif;margin:24px;color:#222}}table{{border-collapse:collapse;margin:8px 0 18px}}\
td,th{{border:1px solid #ccc;padding:3px 8px;font-size:13px}}th{{background:#f3f3f3}}.reg{{color:#c00}}\
.grid{{display:flex;flex-wrap:wrap;gap:12px}}svg{{border:1px solid #eee;background:#fff}}</style></head><body>{body}</body></html>\n"
    )
}

/// Merges shard folders into one; a run present twice must be identical.
pub fn merge(inputs: &[std::path::PathBuf], out: &Path) -> anyhow::Result<usize> {
    std::fs::create_dir_all(out).map_err(|e| anyhow::anyhow!("{}: {e}", out.display()))?;
    let mut seen: BTreeMap<String, String> = BTreeMap::new();
    for dir in inputs {
        for e in std::fs::read_dir(dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))? {
            let p = e?.path();
            if p.extension().and_then(|x| x.to_str()) != Some("json") {
                continue;
            }
            let text = std::fs::read_to_string(&p)?;
            read_results(&p, &text)?;
            let name = p
                .file_name()
                .unwrap_or_default()
                .to_string_lossy()
                .to_string();
            if let Some(prev) = seen.get(&name) {
                anyhow::ensure!(
                    prev == &text,
                    "{}: run `{name}` is in two shards with different results",
                    p.display()
                );
                continue;
            }
            std::fs::write(out.join(&name), &text)?;
            seen.insert(name, text);
        }
    }
    Ok(seen.len())
}
