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

    let r = Command::new(bin())
        .args(["report", "--results"])
        .arg(&now)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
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

    let r = Command::new(bin())
        .args(["report", "--results"])
        .arg(&now)
        .arg("--baseline")
        .arg(&base)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&r.stdout);
    assert_eq!(r.status.code(), Some(1), "{stdout}");
    assert!(stdout.contains("REGRESSION fg-fast"), "{stdout}");
    assert!(
        !stdout.contains("REGRESSION ekf-fast"),
        "an unchanged run is not flagged: {stdout}"
    );
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("**REGRESSION**"));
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
    let report = |d: &Path| {
        Command::new(bin())
            .args(["report", "--results"])
            .arg(d)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap()
    };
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
        let r = report(&dir);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{err}");
        assert!(err.contains("fg-fast.json") && err.contains(says), "{err}");
    }
    let mut v = good.clone();
    v["complete"] = serde_json::json!(false);
    std::fs::write(&json, v.to_string()).unwrap();
    let r = report(&dir);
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
