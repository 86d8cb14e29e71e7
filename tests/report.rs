//! `ballrig report`: Markdown and HTML with inline SVG; a baseline from a
//! better configuration makes the current (deliberately worse) results
//! regressions, with exit 1; `report merge` of gate shards equals the
//! unsharded gate's results.

use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_ballrig")
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ballrig-report-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn replay(json: &Path, extra: &[&str]) {
    let s = Command::new(bin())
        .args(["replay", "--fast", "--quiet", "--json"])
        .arg(json)
        .args(extra)
        .arg(root().join("fixtures/default.mcap"))
        .output()
        .unwrap();
    assert!(s.status.success(), "{}", String::from_utf8_lossy(&s.stderr));
}

/// `ballrig report --results RESULTS [--baseline BASE] --out OUT ARGS`.
fn report(
    results: &Path,
    baseline: Option<&Path>,
    out: &Path,
    args: &[&str],
) -> std::process::Output {
    let mut c = Command::new(bin());
    c.args(["report", "--results"]).arg(results);
    if let Some(b) = baseline {
        c.arg("--baseline").arg(b);
    }
    c.arg("--out").arg(out).args(args).output().unwrap()
}

#[test]
fn report_flags_regressions_against_a_better_baseline() {
    let (base, now, out) = (tmp("base"), tmp("now"), tmp("out"));
    std::fs::create_dir_all(&base).unwrap();
    std::fs::create_dir_all(&now).unwrap();
    replay(&base.join("fg-fast.json"), &[]);
    replay(&base.join("ekf-fast.json"), &["--estimator", "ekf"]);
    // The same runs, the fg one deliberately worse: half the datagrams lost.
    replay(
        &now.join("fg-fast.json"),
        &["--loss", "0.6", "--net-seed", "7"],
    );
    replay(&now.join("ekf-fast.json"), &["--estimator", "ekf"]);

    let r = report(&now, None, &out, &[]);
    assert_eq!(r.status.code(), Some(0), "no baseline, no regressions");
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(
        html.starts_with("<!DOCTYPE html>")
            && !html.contains("<script")
            && !html.contains("src=\"http"),
        "self-contained"
    );
    assert!(
        html.matches("<svg").count() >= 5,
        "bars (2), CDF, error curve, top view"
    );
    assert!(html.contains("Top view") && html.contains("CDF"));
    // The plot read first: the error against time to the bounce, a line
    // per run, before the bars.
    let first_plot = html.find("<svg").unwrap();
    assert!(
        html[first_plot..first_plot + 2000].contains("error against time to the bounce"),
        "{}",
        &html[first_plot..first_plot + 400]
    );
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains("## Coverage by stage") && md.contains("## Before the bounce"),
        "{md}"
    );
    // Each run says what it was scored against.
    assert!(md.contains("| run | shots | truth | first 1 |"), "{md}");
    assert!(md.contains(" | session | "), "{md}");

    let r = report(&now, Some(&base), &out, &[]);
    let stdout = String::from_utf8_lossy(&r.stdout);
    assert_eq!(r.status.code(), Some(1), "{stdout}");
    assert!(stdout.contains("REGRESSION fg-fast"), "{stdout}");
    assert!(
        !stdout.contains("REGRESSION ekf-fast"),
        "an unchanged run is not flagged: {stdout}"
    );
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("**REGRESSION**"));

    // `--tolerance`: a landing RMSE x against the baseline's y regresses
    // when x > y (1 + tolerance) + 5 mm. The smallest tolerance the lossy
    // run passes, from that definition and the two results files; just
    // above it the report passes, just below it fails.
    let read = |d: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(d.join("fg-fast.json")).unwrap()).unwrap()
    };
    let (x, y) = (read(&now), read(&base));
    // The same for the timeliness figures: a first statement later by
    // more than the tolerance plus 5 ms, a coverage lower by more than the
    // tolerance plus one point; more shots missing at a horizon regress at
    // any tolerance, so the lossy run must not have more.
    let mut needed = 0.0f64;
    let mut worse = |x: Option<f64>, y: Option<f64>| {
        if let (Some(x), Some(y)) = (x, y) {
            needed = needed.max((x - 0.005) / y - 1.0);
        }
    };
    for which in ["first", "second"] {
        for s in 0..4 {
            let v = |r: &serde_json::Value| r["landing_rmse_m"][which]["mean"][s].as_f64();
            worse(v(&x), v(&y));
        }
        for k in ["mean", "max"] {
            let v = |r: &serde_json::Value| r["first_statement_s"][which][k].as_f64();
            worse(v(&x), v(&y));
        }
        for (h, at) in y["landing_at_horizon_m"][which].as_object().unwrap() {
            let now = &x["landing_at_horizon_m"][which][h];
            worse(now["rmse"].as_f64(), at["rmse"].as_f64());
            assert!(now["missing"].as_u64() <= at["missing"].as_u64(), "{h}");
        }
    }
    for which in ["first", "second"] {
        for s in 0..4 {
            let v = |r: &serde_json::Value| r["landing_coverage"][which][s].as_f64();
            if let (Some(x), Some(y)) = (v(&x), v(&y)) {
                needed = needed.max((y - 0.01 - x) / y);
            }
        }
    }
    println!("the lossy run passes at a tolerance of {needed:.4}");
    assert!(needed > 0.1, "the default tolerance flags it: {needed}");
    let with = |tol: f64| report(&now, Some(&base), &out, &["--tolerance", &format!("{tol}")]);
    let pass = with(needed * 1.01 + 1e-6);
    let stdout = String::from_utf8_lossy(&pass.stdout);
    assert_eq!(pass.status.code(), Some(0), "{stdout}");
    assert!(!stdout.contains("REGRESSION"), "{stdout}");
    let fail = with(needed * 0.99);
    assert_eq!(fail.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&fail.stdout).contains("REGRESSION fg-fast"));
}

#[test]
fn sharded_and_merged_gate_results_equal_the_unsharded_ones() {
    let b = tmp("budgets.toml");
    let fx = root().join("fixtures");
    std::fs::write(
        &b,
        format!(
            "[[run]]\nname='a'\nsession='{0}/default.mcap'\n[run.budgets.ci]\nrejected_max=0\n\
             [[run]]\nname='b'\nsession='{0}/heavy-spin.mcap'\nestimator='ekf'\n[run.budgets.ci]\nrejected_max=0\n\
             [[run]]\nname='c'\nsession='{0}/heavy-spin.mcap'\nestimator='aekf'\n[run.budgets.ci]\nrejected_max=0\n",
            fx.display()
        ),
    )
    .unwrap();
    let gate = |dir: &Path, shard: Option<&str>| {
        let mut c = Command::new(bin());
        c.args(["gate", "--budgets"])
            .arg(&b)
            .arg("--results")
            .arg(dir);
        if let Some(s) = shard {
            c.args(["--shard", s]);
        }
        assert!(c.output().unwrap().status.success());
    };
    let (all, s1, s2, merged) = (tmp("all"), tmp("s1"), tmp("s2"), tmp("merged"));
    gate(&all, None);
    gate(&s1, Some("1/2"));
    gate(&s2, Some("2/2"));
    let m = Command::new(bin())
        .args(["report", "merge"])
        .arg(&s1)
        .arg(&s2)
        .arg("--out")
        .arg(&merged)
        .output()
        .unwrap();
    assert!(m.status.success(), "{}", String::from_utf8_lossy(&m.stderr));
    let names = |d: &Path| {
        let mut v: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
            .collect();
        v.sort();
        v
    };
    assert_eq!(names(&all), names(&merged));
    assert_eq!(names(&s1).len() + names(&s2).len(), 3);
    for n in names(&all) {
        let load = |d: &Path| {
            serde_json::from_str::<serde_json::Value>(&std::fs::read_to_string(d.join(&n)).unwrap())
                .unwrap()
        };
        let (a, m) = (load(&all), load(&merged));
        // Fast replays are deterministic: everything but the wall-clock parts.
        for key in [
            "landing_rmse_m",
            "detections",
            "shots",
            "shots_detail",
            "spin_prior_rmse_hz",
        ] {
            assert_eq!(a[key], m[key], "{n}: {key}");
        }
    }
}

/// A results file of a later format version (or none) is refused naming
/// the file and both versions; an incomplete run is marked in every table.
#[test]
fn a_results_file_of_a_later_version_is_refused_and_an_incomplete_one_marked() {
    let (dir, out) = (tmp("versions"), tmp("versions-out"));
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("fg-fast.json");
    replay(&json, &[]);
    let good: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let report_of = |d: &Path| report(d, None, &out, &[]);
    for (version, says) in [
        (
            serde_json::json!(99),
            "results format version 99; this ballrig reads version 1",
        ),
        (serde_json::Value::Null, "no `ballrig_results` version"),
    ] {
        let mut v = good.clone();
        v["ballrig_results"] = version;
        std::fs::write(&json, v.to_string()).unwrap();
        let r = report_of(&dir);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{err}");
        assert!(err.contains("fg-fast.json") && err.contains(says), "{err}");
    }
    let mut v = good.clone();
    v["complete"] = serde_json::json!(false);
    std::fs::write(&json, v.to_string()).unwrap();
    let r = report_of(&dir);
    assert_eq!(r.status.code(), Some(0));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let rows: Vec<&str> = md.lines().filter(|l| l.starts_with("| fg-fast")).collect();
    assert!(
        !rows.is_empty() && rows.iter().all(|l| l.contains("**INCOMPLETE**")),
        "{md}"
    );
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("<b class=reg>INCOMPLETE</b>"));
}

/// Chromium, as this machine's kind installs it (Debian's `chromium`).
const CHROMIUM: &str = "/usr/bin/chromium";

/// Runs headless Chromium on `page` with `args` (a fresh profile, no
/// background connections: the machine's network is closed).
fn chromium(page: &Path, args: &[&str]) -> std::process::Output {
    let profile = tmp("chromium-profile");
    let out = Command::new(CHROMIUM)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--hide-scrollbars",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(args)
        .arg(format!("file://{}", page.display()))
        .output()
        .expect("chromium runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// What the checker script finds in the rendered page: every chart drawn
/// (data, ticks, a legend), no legend entry over the plot area, another
/// entry or the chart's edge, and names shown as text, not markup.
const CHECKER: &str = r#"<pre id="check"></pre><script>
(function () {
  const r = { charts: [], problems: [] };
  const over = (a, b) => a.left < b.right - 0.5 && b.left < a.right - 0.5 && a.top < b.bottom - 0.5 && b.top < a.bottom - 0.5;
  for (const svg of document.querySelectorAll('svg.chart')) {
    const title = svg.querySelector('text.title').textContent;
    const area = svg.querySelector('rect.plot-area').getBoundingClientRect();
    const chart = svg.getBoundingClientRect();
    const drawn = [...svg.querySelectorAll('g.data *')].filter(e => {
      const b = e.getBoundingClientRect();
      return b.width > 0 || b.height > 0;
    }).length;
    const entries = [...svg.querySelectorAll('g.legend g.entry')].map(e => e.getBoundingClientRect());
    r.charts.push({ title, drawn, legend: entries.length, ticks: svg.querySelectorAll('g.ticks text').length });
    entries.forEach((e, i) => {
      if (over(e, area)) r.problems.push(title + ': legend entry ' + i + ' is over the plot area');
      if (e.right > chart.right + 0.5 || e.bottom > chart.bottom + 0.5) r.problems.push(title + ': legend entry ' + i + ' leaves the chart');
      entries.forEach((f, j) => { if (j > i && over(e, f)) r.problems.push(title + ': legend entries ' + i + ' and ' + j + ' overlap'); });
    });
  }
  r.tables = document.querySelectorAll('table').length;
  r.markup_in_cells = document.querySelectorAll('td *:not(b.reg)').length;
  r.text = document.body.innerText.includes('fg|<b>&');
  document.getElementById('check').textContent = JSON.stringify(r);
})();
</script>"#;

#[test]
#[ignore = "needs Chromium at /usr/bin/chromium (Debian's chromium; .ci/run installs it)"]
fn the_report_renders_in_headless_chromium_every_plot_drawn_no_legend_over_anything() {
    let (now, base, out) = (tmp("browser-now"), tmp("browser-base"), tmp("browser-out"));
    std::fs::create_dir_all(&now).unwrap();
    std::fs::create_dir_all(&base).unwrap();
    // A run name with the characters that broke the tables: | < > &.
    replay(&now.join("fg|<b>&.json"), &[]);
    replay(&now.join("ekf.json"), &["--estimator", "ekf"]);
    // A real-time run (end-to-end CDF), 8x on the smaller fixture.
    let rt = Command::new(bin())
        .args(["replay", "--quiet", "--rate", "8", "--json"])
        .arg(now.join("fg-realtime.json"))
        .arg(root().join("fixtures/heavy-spin.mcap"))
        .output()
        .unwrap();
    assert!(
        rt.status.success(),
        "{}",
        String::from_utf8_lossy(&rt.stderr)
    );
    for e in std::fs::read_dir(&now).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, base.join(p.file_name().unwrap())).unwrap();
    }
    let r = report(&now, Some(&base), &out, &[]);
    assert_eq!(
        r.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&r.stderr)
    );
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();

    // The DOM as Chromium laid it out.
    let page = out.join("check.html");
    std::fs::write(&page, html.replace("</body>", &format!("{CHECKER}</body>"))).unwrap();
    let dom = String::from_utf8(chromium(&page, &["--dump-dom"]).stdout).unwrap();
    let found = dom
        .split("<pre id=\"check\">")
        .nth(1)
        .and_then(|s| s.split("</pre>").next())
        .expect("the checker ran");
    let found = found
        .replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&quot;", "\"")
        .replace("&amp;", "&");
    let v: serde_json::Value = serde_json::from_str(&found).expect("the checker's JSON");
    println!("{v:#}");
    let charts = v["charts"].as_array().unwrap();
    // Error before the bounce (2), bars (2), compute CDF, end-to-end CDF,
    // error curve, top view, side view.
    assert_eq!(charts.len(), 9, "{charts:#?}");
    for c in charts {
        assert!(
            c["drawn"].as_u64().unwrap() >= 1 && c["ticks"].as_u64().unwrap() >= 3,
            "a plot not drawn: {c}"
        );
        assert!(c["legend"].as_u64().unwrap() >= 1, "no legend: {c}");
    }
    assert_eq!(v["problems"], serde_json::json!([]), "legend boxes");
    assert_eq!(
        v["tables"], 7,
        "landing, latency, coverage, before the bounce, calibration, baseline, paired"
    );
    assert_eq!(v["markup_in_cells"], 0, "a run name became markup");
    assert_eq!(v["text"], true, "the run name shown as it is");

    // The screenshot: the page is drawn, in the runs' colours.
    let shot = out.join("report.png");
    chromium(
        &out.join("report.html"),
        &[
            &format!("--screenshot={}", shot.display()),
            "--window-size=1280,4000",
        ],
    );
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&shot).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!((info.width, info.height), (1280, 4000));
    let px = info.color_type.samples();
    let pixels: Vec<&[u8]> = buf[..info.buffer_size()].chunks(px).collect();
    let inked = pixels
        .iter()
        .filter(|p| p[..3].iter().any(|&c| c < 200))
        .count();
    let share = inked as f64 / pixels.len() as f64;
    println!("inked {:.1} % of the screenshot", 100.0 * share);
    assert!(share > 0.02, "a blank page: {:.2} % inked", 100.0 * share);
    for colour in &rig::report::svg::PALETTE[..3] {
        let rgb: Vec<u8> = (0..3)
            .map(|k| u8::from_str_radix(&colour[1 + 2 * k..3 + 2 * k], 16).unwrap())
            .collect();
        let n = pixels.iter().filter(|p| p[..3] == rgb[..]).count();
        assert!(n >= 100, "{colour}: {n} pixels: a series not drawn");
    }
}

/// `--regression paired`: one unlucky shot moves a 20-shot mean past the
/// tolerance (the mean rule flags it), but its paired per-shot interval
/// reaches zero ("no change shown"); every shot worse (60 % of the
/// datagrams lost) is a regression under both rules, named with its
/// interval.
#[test]
fn paired_deltas_tell_one_unlucky_shot_from_a_regression() {
    let (base, one, lossy) = (tmp("paired-base"), tmp("paired-one"), tmp("paired-lossy"));
    for d in [&base, &one, &lossy] {
        std::fs::create_dir_all(d).unwrap();
    }
    replay(&base.join("fg-fast.json"), &[]);
    replay(
        &lossy.join("fg-fast.json"),
        &["--loss", "0.6", "--net-seed", "7"],
    );
    // One shot's first-landing stage-2 error 0.5 m worse, the mean with it.
    let mut r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(base.join("fg-fast.json")).unwrap()).unwrap();
    let n = r["shots_detail"].as_array().unwrap().len() as f64;
    let e = &mut r["shots_detail"][0]["rmse_by_stage"][0][1];
    *e = serde_json::json!(e.as_f64().unwrap() + 0.5);
    let m = &mut r["landing_rmse_m"]["first"]["mean"][1];
    *m = serde_json::json!(m.as_f64().unwrap() + 0.5 / n);
    std::fs::write(one.join("fg-fast.json"), r.to_string()).unwrap();

    let out = tmp("paired-out");
    let mean = report(&one, Some(&base), &out, &[]);
    let text = String::from_utf8_lossy(&mean.stdout);
    assert_eq!(mean.status.code(), Some(1), "{text}");
    assert!(
        text.contains("REGRESSION fg-fast landing_first_stage2_m"),
        "{text}"
    );
    let paired = report(&one, Some(&base), &out, &["--regression", "paired"]);
    let text = String::from_utf8_lossy(&paired.stdout);
    assert_eq!(
        paired.status.code(),
        Some(0),
        "one shot is no change shown: {text}"
    );
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let row = md
        .lines()
        .find(|l| l.contains("landing_first_stage2_m") && l.contains("no change shown"))
        .unwrap_or_else(|| panic!("{md}"));
    assert!(row.contains("0: "), "the shot that moved is named: {row}");

    let lossy = report(&lossy, Some(&base), &out, &["--regression", "paired"]);
    let text = String::from_utf8_lossy(&lossy.stdout);
    assert_eq!(lossy.status.code(), Some(1), "{text}");
    assert!(
        text.lines()
            .any(|l| l.starts_with("REGRESSION fg-fast landing_") && l.contains("95 % interval")),
        "{text}"
    );
}
