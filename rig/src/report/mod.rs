//! Reports: Markdown and one self-contained HTML file (inline SVG) from a
//! folder of results JSONs, with deltas against a baseline folder (the
//! previous release's) and regressions flagged; and merging of shard
//! folders.

pub use crate::paired;
pub mod svg;

use crate::gate::checks::figures;
use crate::results::Results;
use std::collections::BTreeMap;
use std::fmt::Write;
use std::path::Path;

pub use crate::results::{read_results, LANDING_MAX_M, RESULTS_MAX_ABS, RESULTS_VERSION};

/// Results by run name (file stem).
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

/// A change against the baseline in one figure the gate checks (named as
/// its check is).
#[derive(Clone, Debug, PartialEq)]
pub struct Delta {
    pub run: String,
    pub metric: String,
    pub old: f64,
    pub new: f64,
    pub regression: bool,
}

/// What a report says against a baseline: each figure's delta, and the
/// landing errors paired shot by shot with their intervals.
#[derive(Clone, Debug, Default)]
pub struct Baseline {
    pub deltas: Vec<Delta>,
    pub paired: Vec<paired::Paired>,
    /// The relative tolerance both rules used.
    pub tol: f64,
}

impl Baseline {
    /// `kinds`: the corpus cells of `new` (empty for other results), whose
    /// shots are also paired pooled by session kind and run.
    pub fn of(
        new: &BTreeMap<String, Results>,
        old: &BTreeMap<String, Results>,
        kinds: &Kinds,
        tol: f64,
    ) -> Self {
        Self {
            deltas: deltas(new, old, tol),
            paired: paired::paired(new, old, &kinds.0, tol),
            tol,
        }
    }
}

/// Deltas per run for every figure the gate checks that both results have.
/// A landing RMSE that is worse by more than `tol` (relative) plus 5 mm is
/// a regression; the other figures' deltas are shown, and judged by the
/// gate's budgets (two runs' wall-clock figures on a shared machine differ
/// by its load).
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
        let before: BTreeMap<String, Option<f64>> =
            figures(o).into_iter().map(|f| (f.name, f.value)).collect();
        for f in figures(n) {
            if let (Some(x), Some(Some(y))) = (f.value, before.get(&f.name)) {
                out.push(Delta {
                    run: name.clone(),
                    regression: regressed(&f.name, *y, x, tol),
                    metric: f.name,
                    old: *y,
                    new: x,
                });
            }
        }
    }
    out
}

/// Whether `metric` moved from `old` to `new` by more than the tolerance:
/// a landing error (by stage or at a horizon) worse by `tol` relative plus
/// 5 mm, a first statement later by `tol` plus 5 ms, a coverage lower by
/// `tol` relative plus one point, more shots never stated or missing.
fn regressed(metric: &str, old: f64, new: f64, tol: f64) -> bool {
    let error = metric.starts_with("landing_")
        || (metric.starts_with("horizon_") && metric.ends_with("_m"));
    if error || metric.starts_with("first_statement_") {
        new > old * (1.0 + tol) + 0.005
    } else if metric.starts_with("coverage_") {
        new < old * (1.0 - tol) - 0.01
    } else if metric.starts_with("never_stated_") || metric.ends_with("_missing") {
        new > old
    } else {
        false
    }
}

/// A table cell: its text and a mark after it (REGRESSION, SUSPECT,
/// INCOMPLETE), each escaped for where it is written.
struct Cell {
    text: String,
    mark: Option<&'static str>,
}

impl From<String> for Cell {
    fn from(text: String) -> Self {
        Self { text, mark: None }
    }
}

struct Table {
    heading: String,
    head: Vec<&'static str>,
    rows: Vec<Vec<Cell>>,
}

fn f(v: Option<f64>) -> Cell {
    v.map(|x| format!("{x:.3}"))
        .unwrap_or_else(|| "-".into())
        .into()
}

fn label(name: &str, r: &Results) -> Cell {
    // A run that did not finish is not an ordinary run: its figures cover
    // part of the session.
    Cell {
        // The bounce, where the results say: a change of model is not a
        // regression or a gain of the same tracker.
        text: match &r.ball {
            Some(b) => format!(
                "{name} ({} {} {} {}{})",
                r.estimator,
                r.spin_prior,
                r.mode,
                b.bounce.name(),
                if b.learned.is_some() {
                    ", court learned"
                } else {
                    ""
                }
            ),
            None => format!("{name} ({} {} {})", r.estimator, r.spin_prior, r.mode),
        },
        mark: (!r.complete).then_some("INCOMPLETE"),
    }
}

/// A run's name in a plot's legend.
fn series_name(name: &str, r: &Results) -> String {
    let c = label(name, r);
    match c.mark {
        Some(m) => format!("{} {m}", c.text),
        None => c.text,
    }
}

/// A figure's value with the digits its unit has.
fn value(metric: &str, v: f64) -> String {
    if metric.ends_with("_m") || metric.ends_with("_s") || metric.starts_with("coverage_") {
        format!("{v:.4}")
    } else if metric.ends_with("_us") || metric == "speed_x" {
        format!("{v:.1}")
    } else if metric.ends_with("_hz") {
        format!("{v:.2}")
    } else {
        format!("{v:.0}")
    }
}

fn tables(runs: &BTreeMap<String, Results>, base: &Baseline) -> Vec<Table> {
    let deltas = &base.deltas[..];
    let mut out = Vec::new();
    out.push(Table {
        heading: "Landing RMSE by stage (m, mean over shots)".into(),
        head: vec![
            "run", "shots", "truth", "first 1", "first 2", "first 3", "first 4", "second 1",
            "second 2", "second 3", "second 4",
        ],
        rows: runs
            .iter()
            .map(|(name, r)| {
                let (a, b) = (&r.landing_rmse_m.first.mean, &r.landing_rmse_m.second.mean);
                // What the figures are against, and what it could not fix:
                // a reader compares runs on one truth only.
                let truth = match r.unscored.len() {
                    0 => r.truth.to_string(),
                    n => format!("{} ({n} landings unscored)", r.truth),
                };
                let mut row = vec![label(name, r), r.shots.to_string().into(), truth.into()];
                row.extend(a.iter().chain(b).map(|v| f(*v)));
                row
            })
            .collect(),
    });
    let g = |p: &Option<crate::results::Pct>, k: fn(&crate::results::Pct) -> f64| -> Cell {
        p.as_ref()
            .map(|p| format!("{:.1}", k(p)))
            .unwrap_or_else(|| "-".into())
            .into()
    };
    out.push(Table {
        heading: "Latency (us)".into(),
        head: vec![
            "run",
            "compute p50",
            "compute p99",
            "compute max",
            "work p99",
            "end-to-end p99",
            "pacing p99",
            "deadline misses",
        ],
        rows: runs
            .iter()
            .map(|(name, r)| {
                let l = &r.latency_us;
                vec![
                    label(name, r),
                    g(&l.compute, |p| p.p50),
                    g(&l.compute, |p| p.p99),
                    g(&l.compute, |p| p.max),
                    g(&r.work_us, |p| p.p99),
                    g(&l.end_to_end, |p| p.p99),
                    g(&l.pacing_error, |p| p.p99),
                    r.deadline_misses.to_string().into(),
                ]
            })
            .collect(),
    });
    out.extend(timeliness_tables(runs));
    if runs.values().any(|r| !r.camera_residuals_px.is_empty()) {
        let mut rows = Vec::new();
        for (name, r) in runs {
            for (c, h) in &r.camera_residuals_px {
                let suspect = r.suspect_cameras.iter().any(|&x| x.to_string() == *c);
                rows.push(vec![
                    label(name, r),
                    c.clone().into(),
                    f(h.median),
                    f(h.p90),
                    format!("{} / {}", h.used, h.received).into(),
                    Cell {
                        text: String::new(),
                        mark: suspect.then_some("SUSPECT"),
                    },
                ]);
            }
        }
        out.push(Table {
            heading: "Calibration health (post-fit reprojection residual, px)".into(),
            head: vec!["run", "camera", "median", "p90", "used / received", ""],
            rows,
        });
    }
    if !deltas.is_empty() {
        let n = deltas.iter().filter(|d| d.regression).count();
        // The figures that moved (every regression among them); the rest
        // are counted, not listed.
        let moved: Vec<&Delta> = deltas
            .iter()
            .filter(|d| d.regression || d.new != d.old)
            .collect();
        out.push(Table {
            heading: format!(
                "Against the baseline: {n} regressions; {} of {} figures changed",
                moved.len(),
                deltas.len()
            ),
            head: vec!["run", "figure", "baseline", "now", "change", ""],
            rows: moved
                .into_iter()
                .map(|d| {
                    let change = if d.old != 0.0 {
                        format!("{:+.1} %", 100.0 * (d.new - d.old) / d.old.abs())
                    } else {
                        format!("{:+}", d.new - d.old)
                    };
                    vec![
                        d.run.clone().into(),
                        d.metric.clone().into(),
                        value(&d.metric, d.old).into(),
                        value(&d.metric, d.new).into(),
                        change.into(),
                        Cell {
                            text: String::new(),
                            mark: d.regression.then_some("REGRESSION"),
                        },
                    ]
                })
                .collect(),
        });
    }
    if !base.paired.is_empty() {
        let shown = |v: f64| format!("{:+.4}", v);
        out.push(Table {
            heading: format!(
                "Paired per shot against the baseline (the mean change and its bootstrap 95 % interval, {} resamples; tolerance {} x the baseline's mean + 5 mm)",
                paired::RESAMPLES,
                base.tol
            ),
            head: vec!["run", "figure", "shots", "baseline mean", "change", "95 % interval", "verdict", "moved most (shot: baseline -> now)"],
            rows: base
                .paired
                .iter()
                .map(|p| {
                    let moved: Vec<String> = p
                        .moved
                        .iter()
                        .map(|(id, a, b)| format!("{id}: {a:.3} -> {b:.3}"))
                        .collect();
                    vec![
                        p.run.clone().into(),
                        p.metric.clone().into(),
                        p.shots.to_string().into(),
                        format!("{:.4}", p.baseline_mean).into(),
                        shown(p.mean).into(),
                        format!("{} .. {}", shown(p.lo), shown(p.hi)).into(),
                        Cell {
                            text: if p.verdict == paired::Verdict::Regression {
                                String::new()
                            } else {
                                p.verdict.name().into()
                            },
                            mark: (p.verdict == paired::Verdict::Regression).then_some("REGRESSION"),
                        },
                        if moved.is_empty() { "none".to_string().into() } else { moved.join("; ").into() },
                    ]
                })
                .collect(),
        });
    }
    out
}

/// Coverage by stage, the first statement and the error before the bounce.
fn timeliness_tables(runs: &BTreeMap<String, Results>) -> Vec<Table> {
    use crate::scoring::timeliness::{horizon_key, FIRST_HORIZONS_MS, SECOND_HORIZONS_MS};
    let pct = |v: Option<f64>| -> Cell {
        v.map(|x| format!("{:.1} %", 100.0 * x))
            .unwrap_or_else(|| "-".into())
            .into()
    };
    let coverage = Table {
        heading: "Coverage by stage (detections with a landing in force, mean over shots)".into(),
        head: vec![
            "run", "first 1", "first 2", "first 3", "first 4", "second 1", "second 2", "second 3",
            "second 4",
        ],
        rows: runs
            .iter()
            .map(|(name, r)| {
                let c = r.landing_coverage.as_ref();
                let mut row = vec![label(name, r)];
                for w in [0, 1].map(|w| c.and_then(|c| c.landing(w))) {
                    row.extend((0..4).map(|s| pct(w.and_then(|v| v[s]))));
                }
                row
            })
            .collect(),
    };
    let mut head = vec!["run", "first stated (mean / max, ms)", "second stated"];
    head.extend(["first 0.6 s", "first 0.4 s", "first 0.2 s"]);
    head.extend(["second 1.0 s", "second 0.6 s", "second 0.3 s"]);
    let before = Table {
        heading: "Before the bounce: error of the landing in force (m; missing shots)".into(),
        head,
        rows: runs
            .iter()
            .map(|(name, r)| {
                let mut row = vec![label(name, r)];
                let st = r.first_statement_s.as_ref();
                for f in [0, 1].map(|w| st.and_then(|s| s.landing(w))) {
                    row.push(match f {
                        Some(f) => {
                            let ms = |v: Option<f64>| {
                                v.map(|x| format!("{:.1}", 1e3 * x))
                                    .unwrap_or_else(|| "-".into())
                            };
                            let never = match f.never_stated {
                                0 => String::new(),
                                n => format!(", {n} never"),
                            };
                            format!("{} / {}{never}", ms(f.mean), ms(f.max)).into()
                        }
                        None => "-".to_string().into(),
                    });
                }
                let at = r.landing_at_horizon_m.as_ref();
                for (map, horizons) in [
                    (at.and_then(|a| a.landing(0)), FIRST_HORIZONS_MS),
                    (at.and_then(|a| a.landing(1)), SECOND_HORIZONS_MS),
                ] {
                    for ms in horizons {
                        row.push(match map.and_then(|m| m.get(&horizon_key(ms))) {
                            Some(h) => {
                                let e = h
                                    .rmse
                                    .map(|x| format!("{x:.3}"))
                                    .unwrap_or_else(|| "-".into());
                                match h.missing {
                                    0 => e.into(),
                                    n => format!("{e} ({n} missing)").into(),
                                }
                            }
                            None => "-".to_string().into(),
                        });
                    }
                }
                row
            })
            .collect(),
    };
    vec![coverage, before]
}

/// Markdown cell text: HTML-escaped (a Markdown renderer passes tags
/// through), `|` escaped, on one line.
fn md(text: &str) -> String {
    svg::esc(text)
        .replace('|', "\\|")
        .replace(['\n', '\r'], " ")
}

/// A corpus's cells by results name: (session kind, run), from their key
/// files (`corpus run`); empty for results of anything else.
#[derive(Default)]
pub struct Kinds(pub BTreeMap<String, (String, String)>);

impl Kinds {
    pub fn load(dir: &Path) -> anyhow::Result<Self> {
        let mut k = BTreeMap::new();
        for e in std::fs::read_dir(dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))? {
            let p = e?.path();
            if p.extension().and_then(|x| x.to_str()) != Some("key") {
                continue;
            }
            let text = std::fs::read_to_string(&p)?;
            let key = crate::corpus::CellKey::parse(&p, &text)?;
            let name = p
                .file_stem()
                .unwrap_or_default()
                .to_string_lossy()
                .to_string();
            k.insert(name, (key.kind, key.run));
        }
        Ok(Self(k))
    }
}

/// A corpus by session kind and run: landing error, coverage at stage 1
/// and the error before the bounce, pooled over the sessions' shots.
fn kind_table(runs: &BTreeMap<String, Results>, kinds: &Kinds) -> Option<Table> {
    use crate::scoring::timeliness::horizon_key;
    #[derive(Default)]
    struct Pool {
        sessions: u64,
        shots: u64,
        // Sums of value x weight and the weights, per column.
        sums: [(f64, f64); 12],
    }
    let mut pools: BTreeMap<(String, String), Pool> = BTreeMap::new();
    for (name, r) in runs {
        let Some(k) = kinds.0.get(name) else { continue };
        let p = pools.entry(k.clone()).or_default();
        p.sessions += 1;
        p.shots += r.shots;
        let w = r.shots as f64;
        let means = r
            .landing_rmse_m
            .first
            .mean
            .iter()
            .chain(&r.landing_rmse_m.second.mean);
        for (i, v) in means.enumerate() {
            if let Some(v) = v {
                p.sums[i].0 += v * w;
                p.sums[i].1 += w;
            }
        }
        if let Some(c) = r
            .landing_coverage
            .as_ref()
            .and_then(|c| c.first)
            .and_then(|c| c[0])
        {
            p.sums[8].0 += c * w;
            p.sums[8].1 += w;
        }
        // RMSEs pool as squares over the shots that had a landing in force.
        let at = r.landing_at_horizon_m.as_ref();
        for (i, (land, ms)) in [(0, 400), (1, 600)].into_iter().enumerate() {
            if let Some(h) = at
                .and_then(|a| a.landing(land))
                .and_then(|m| m.get(&horizon_key(ms)))
            {
                if let Some(e) = h.rmse {
                    let n = r.shots.saturating_sub(h.missing) as f64;
                    p.sums[9 + i].0 += e * e * n;
                    p.sums[9 + i].1 += n;
                }
            }
        }
    }
    if pools.is_empty() {
        return None;
    }
    let rows = pools
        .into_iter()
        .map(|((kind, run), p)| {
            let avg = |i: usize| (p.sums[i].1 > 0.0).then(|| p.sums[i].0 / p.sums[i].1);
            let mut row: Vec<Cell> = vec![
                kind.into(),
                run.into(),
                p.sessions.to_string().into(),
                p.shots.to_string().into(),
            ];
            row.extend((0..8).map(|i| f(avg(i))));
            row.push(
                avg(8)
                    .map(|c| format!("{:.1} %", 100.0 * c))
                    .unwrap_or_else(|| "-".into())
                    .into(),
            );
            row.extend((9..11).map(|i| f(avg(i).map(f64::sqrt))));
            row
        })
        .collect();
    Some(Table {
        heading: "By session kind (a corpus's cells; means weighted by shots)".into(),
        head: vec![
            "kind",
            "run",
            "sessions",
            "shots",
            "first 1",
            "first 2",
            "first 3",
            "first 4",
            "second 1",
            "second 2",
            "second 3",
            "second 4",
            "coverage first 1",
            "first 0.4 s",
            "second 0.6 s",
        ],
        rows,
    })
}

pub fn markdown(runs: &BTreeMap<String, Results>, base: &Baseline, kinds: &Kinds) -> String {
    let mut s = String::from("# ballrig report\n");
    for t in kind_table(runs, kinds)
        .into_iter()
        .chain(tables(runs, base))
    {
        let _ = write!(s, "\n## {}\n\n|", md(&t.heading));
        for h in &t.head {
            let _ = write!(s, " {h} |");
        }
        s.push_str("\n|");
        s.push_str(&"---|".repeat(t.head.len()));
        s.push('\n');
        for row in &t.rows {
            s.push('|');
            for c in row {
                let mark = c.mark.map(|m| format!(" **{m}**")).unwrap_or_default();
                let _ = write!(s, " {}{mark} |", md(&c.text));
            }
            s.push('\n');
        }
    }
    s
}

pub fn html(runs: &BTreeMap<String, Results>, base: &Baseline, kinds: &Kinds) -> String {
    // The plot read first, above the tables: the robot's question.
    let mut body = String::from("<h1>ballrig report</h1><div class=grid>");
    before_bounce_plots(&mut body, runs);
    body.push_str("</div>");
    html_tables(&mut body, runs, base, kinds);
    body.push_str("<h2>Plots</h2><div class=grid>");
    landing_plots(&mut body, runs);
    latency_plots(&mut body, runs);
    shot_views(&mut body, runs);
    body.push_str("</div>");
    format!(
        "<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>ballrig report</title><style>\
body{{font-family:sans-serif;margin:24px;color:#222}}table{{border-collapse:collapse;margin:8px 0 18px}}\
td,th{{border:1px solid #ccc;padding:3px 8px;font-size:13px}}th{{background:#f3f3f3}}.reg{{color:#c00}}\
.grid{{display:flex;flex-wrap:wrap;gap:12px}}svg{{border:1px solid #eee;background:#fff}}</style></head><body>{body}</body></html>\n"
    )
}

/// The tables, as HTML.
fn html_tables(
    body: &mut String,
    runs: &BTreeMap<String, Results>,
    base: &Baseline,
    kinds: &Kinds,
) {
    for t in kind_table(runs, kinds)
        .into_iter()
        .chain(tables(runs, base))
    {
        let _ = write!(body, "<h2>{}</h2><table><tr>", svg::esc(&t.heading));
        for h in &t.head {
            let _ = write!(body, "<th>{}</th>", svg::esc(h));
        }
        body.push_str("</tr>");
        for row in &t.rows {
            body.push_str("<tr>");
            for c in row {
                let mark = c
                    .mark
                    .map(|m| format!(" <b class=reg>{m}</b>"))
                    .unwrap_or_default();
                let _ = write!(body, "<td>{}{mark}</td>", svg::esc(&c.text));
            }
            body.push_str("</tr>");
        }
        body.push_str("</table>");
    }
}

/// What the robot asks: the error of the landing in force against the
/// time left to the bounce, a line per run (the plot read first).
fn before_bounce_plots(body: &mut String, runs: &BTreeMap<String, Results>) {
    for (which, title) in [
        (0usize, "First landing: error against time to the bounce"),
        (1, "Second landing: error against time to its bounce"),
    ] {
        let series: Vec<(String, Vec<(f64, f64)>)> = runs
            .iter()
            .filter_map(|(n, r)| {
                let c = r.landing_before_bounce_m.as_ref()?;
                let pts = c.landing(which);
                let v: Vec<(f64, f64)> = pts
                    .iter()
                    .filter_map(|&(t, e, _)| Some((-t, e?)))
                    .rev()
                    .collect();
                (!v.is_empty()).then(|| (series_name(n, r), v))
            })
            .collect();
        if !series.is_empty() {
            body.push_str(&svg::lines(
                title,
                "s to the bounce",
                "RMSE of the landing in force (m, log)",
                &series,
                (false, true),
            ));
        }
    }
}

/// Landing RMSE by stage, second and first landing, every run.
fn landing_plots(body: &mut String, runs: &BTreeMap<String, Results>) {
    let stages = ["1", "2", "3", "4"];
    for (which, title) in [
        (1usize, "Second landing: RMSE by stage"),
        (0, "First landing: RMSE by stage"),
    ] {
        let series: Vec<(String, Vec<Option<f64>>)> = runs
            .iter()
            .map(|(n, r)| {
                (
                    series_name(n, r),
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
}

/// The compute and end-to-end CDFs of the runs that have them.
fn latency_plots(body: &mut String, runs: &BTreeMap<String, Results>) {
    let cdf: Vec<(String, Vec<(f64, f64)>)> = runs
        .iter()
        .filter_map(|(n, r)| {
            r.latency_cdf_us
                .get("compute")
                .map(|c| (series_name(n, r), c.iter().map(|&(q, v)| (v, q)).collect()))
        })
        .collect();
    if !cdf.is_empty() {
        body.push_str(&svg::lines(
            "Compute per detection: CDF",
            "us (log)",
            "fraction",
            &cdf,
            (true, false),
        ));
    }
    let e2e: Vec<(String, Vec<(f64, f64)>)> = runs
        .iter()
        .filter_map(|(n, r)| {
            r.latency_cdf_us
                .get("end_to_end")
                .map(|c| (series_name(n, r), c.iter().map(|&(q, v)| (v, q)).collect()))
        })
        .collect();
    if !e2e.is_empty() {
        body.push_str(&svg::lines(
            "End to end (send to prediction): CDF",
            "us (log)",
            "fraction",
            &e2e,
            (true, false),
        ));
    }
}

/// One run's shots (the factor graph's when there is one): error against
/// detections, a top view of the landings and a side view of the paths.
fn shot_views(body: &mut String, runs: &BTreeMap<String, Results>) {
    // The shot views show the factor graph's run when there is one.
    let with_detail = |r: &Results| r.shots_detail.iter().any(|s| !s.error_series.is_empty());
    let chosen = runs
        .iter()
        .find(|(_, r)| r.estimator == crate::drive::EstimatorKind::Fg && with_detail(r))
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
            (false, true),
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
                (false, false),
            ));
        }
    }
}

/// Merges shard folders into one; a run present twice must be identical.
pub fn merge(inputs: &[std::path::PathBuf], out: &Path) -> anyhow::Result<usize> {
    // Everything is read and checked before anything is written: a merge
    // that is refused leaves no half-merged folder.
    let mut seen: BTreeMap<String, (String, Option<String>)> = BTreeMap::new();
    // A corpus's cells carry keys (`CELL.key`): all must come from one
    // binary and one corpus file.
    let mut origin: Option<(std::path::PathBuf, crate::corpus::CellKey)> = None;
    for dir in inputs {
        let mut entries: Vec<_> = std::fs::read_dir(dir)
            .map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?
            .collect::<Result<_, _>>()?;
        entries.sort_by_key(|e| e.path());
        for e in entries {
            let p = e.path();
            if p.extension().and_then(|x| x.to_str()) != Some("json") {
                continue;
            }
            let text = std::fs::read_to_string(&p)?;
            read_results(&p, &text)?;
            let key_path = p.with_extension("key");
            let key = match std::fs::read_to_string(&key_path) {
                Ok(t) => {
                    let k = crate::corpus::CellKey::parse(&key_path, &t)?;
                    match &origin {
                        None => origin = Some((key_path.clone(), k)),
                        Some((first, o)) => {
                            for (name, got, had) in [
                                ("binary", &k.binary, &o.binary),
                                ("corpus", &k.corpus, &o.corpus),
                            ] {
                                anyhow::ensure!(
                                    got == had,
                                    "{}: key `{name}` is {got} where {} has {had}: results of another {}; nothing merged",
                                    key_path.display(),
                                    first.display(),
                                    if name == "binary" { "ballrig binary" } else { "corpus file" }
                                );
                            }
                        }
                    }
                    Some(t)
                }
                Err(_) => None,
            };
            let name = p
                .file_name()
                .unwrap_or_default()
                .to_string_lossy()
                .to_string();
            if let Some(prev) = seen.get(&name) {
                anyhow::ensure!(
                    prev.0 == text,
                    "{}: run `{name}` is in two shards with different results; nothing merged",
                    p.display()
                );
                continue;
            }
            seen.insert(name, (text, key));
        }
    }
    std::fs::create_dir_all(out).map_err(|e| anyhow::anyhow!("{}: {e}", out.display()))?;
    for (name, (text, key)) in &seen {
        std::fs::write(out.join(name), text)?;
        if let Some(k) = key {
            std::fs::write(out.join(name).with_extension("key"), k)?;
        }
    }
    Ok(seen.len())
}
