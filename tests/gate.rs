//! `ballrig gate` end to end: passes on the default fixture with the ci
//! limits, fails with exit 1 naming the check when a limit is tightened
//! below what was measured, exits 2 when it cannot run; JUnit has one
//! testcase per check.

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ballrig-gate-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// The gate's runs are timed (compute percentiles, a real-time run pinned
/// to both cores): one test at a time.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static M: std::sync::Mutex<()> = std::sync::Mutex::new(());
    M.lock().unwrap_or_else(|e| e.into_inner())
}

fn gate(budgets: &Path, junit: &Path, results: &Path) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_ballrig"))
        .args(["gate", "--profile", "ci", "--budgets"])
        .arg(budgets)
        .arg("--junit")
        .arg(junit)
        .arg("--results")
        .arg(results)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr),
    )
}

fn budgets(extra: &str) -> PathBuf {
    let fixtures = root().join("fixtures");
    let text = format!(
        r#"
[[run]]
name = "fg-fast"
session = "{0}/default.mcap"
estimator = "fg"
mode = "fast"
[run.budgets.ci]
# present for the count of checks, not tight: a loaded machine must not fail it
compute_p99_us = 5000
rejected_max = 0
landing_first_m = [1.6, 0.08, 0.03, 0.03]
landing_second_m = [1.5, 1.1, 0.45, {extra}]

[[run]]
name = "ekf-fast"
session = "{0}/default.mcap"
estimator = "ekf"
mode = "fast"
[run.budgets.ci]
landing_second_m = [5.0, 4.0, 2.0, 0.5]
"#,
        fixtures.display()
    );
    let p = tmp(&format!("budgets-{}.toml", extra.replace('.', "_")));
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn passes_fails_on_a_tightened_limit_and_cannot_run_on_a_bad_file() {
    let _one = serial();
    let (junit, results) = (tmp("pass.xml"), tmp("results"));
    let (code, out) = gate(&budgets("0.08"), &junit, &results);
    assert_eq!(code, 0, "{out}");
    let xml = std::fs::read_to_string(&junit).unwrap();
    assert_eq!(xml.matches("<testcase ").count(), 2 + 8 + 4, "{xml}");
    assert!(!xml.contains("<failure"));
    assert!(results.join("fg-fast.json").exists() && results.join("ekf-fast.json").exists());

    // Stage 4 of the second landing measured ~0.046 m: 0.01 must fail, and
    // only that check.
    let junit = tmp("fail.xml");
    let (code, out) = gate(&budgets("0.01"), &junit, &results);
    assert_eq!(code, 1, "{out}");
    assert!(
        out.lines()
            .any(|l| l.contains("landing_second_stage4_m") && l.contains("FAIL")),
        "{out}"
    );
    let xml = std::fs::read_to_string(&junit).unwrap();
    assert_eq!(xml.matches("<failure").count(), 1, "{xml}");
    // The name is the check's, whatever its limit: a CI server's history
    // of it survives a budget edit.
    assert!(
        xml.contains("name=\"fg-fast.landing_second_stage4_m\""),
        "{xml}"
    );
    assert!(xml.contains("limit &lt;= 0.01</failure>"), "{xml}");

    let bad = tmp("bad.toml");
    std::fs::write(
        &bad,
        "[[run]]\nname = 'x'\nsession = 'missing.mcap'\nestimator = 'kalman'\n",
    )
    .unwrap();
    let (code, out) = gate(&bad, &tmp("bad.xml"), &results);
    assert_eq!(code, 2, "{out}");
    assert!(out.contains("bad.toml") && out.contains("kalman"), "{out}");
    let missing = tmp("missing.toml");
    std::fs::write(
        &missing,
        "[[run]]\nname = 'x'\nsession = 'nope.mcap'\n[run.budgets.ci]\nrejected_max = 0\n",
    )
    .unwrap();
    let (code, out) = gate(&missing, &tmp("missing.xml"), &results);
    assert_eq!(code, 2, "{out}");
    assert!(out.contains("nope.mcap"), "{out}");
}

#[test]
#[ignore = "needs valgrind; .ci/run installs it and runs this"]
fn the_instruction_count_gate_is_deterministic() {
    let _one = serial();
    assert!(
        Command::new("valgrind").arg("--version").output().is_ok(),
        "valgrind is not installed: the instruction-count gate cannot be tested"
    );
    let session = tmp("tiny.mcap");
    assert!(Command::new(env!("CARGO_BIN_EXE_ballrig"))
        .args(["simulate", "--shots", "1", "--seed", "4", "--out"])
        .arg(&session)
        .status()
        .unwrap()
        .success());
    let b = tmp("instr.toml");
    std::fs::write(&b, format!("[[run]]\nname = 'i'\nsession = '{}'\n[run.budgets.ci]\ninstructions_per_detection_max = 1e7\n", session.display())).unwrap();
    let measure = || {
        let (code, out) = gate(&b, &tmp("i.xml"), &tmp("iresults"));
        assert_eq!(code, 0, "{out}");
        let line = out
            .lines()
            .find(|l| l.contains("instructions_per_detection"))
            .unwrap()
            .to_string();
        line.split_whitespace()
            .nth(4)
            .unwrap()
            .parse::<f64>()
            .unwrap()
    };
    let (a, b2) = (measure(), measure());
    println!("instructions per detection: {a}, again {b2}");
    assert!(a > 1e4);
    assert!((a - b2).abs() / a < 0.01, "{a} vs {b2}");
}

/// SIGTERM (a CI job's timeout) stops the gate between runs: the JUnit is
/// still written, with the run under way checked and the others listed as
/// not run, and the gate exits 2 (it could not run them all).
#[test]
fn a_stopped_gate_still_writes_its_junit() {
    let _one = serial();
    let runs: String = (0..40)
        .map(|i| {
            format!(
                "[[run]]\nname = \"r{i}\"\nsession = \"{}/default.mcap\"\nestimator = \"ekf\"\nmode = \"fast\"\n[run.budgets.ci]\nrejected_max = 0\n\n",
                root().join("fixtures").display()
            )
        })
        .collect();
    let budgets = tmp("many.toml");
    std::fs::write(&budgets, runs).unwrap();
    let junit = tmp("stopped.xml");
    let _ = std::fs::remove_file(&junit);
    let mut child = Command::new(env!("CARGO_BIN_EXE_ballrig"))
        .args(["gate", "--profile", "ci", "--budgets"])
        .arg(&budgets)
        .arg("--junit")
        .arg(&junit)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(2500));
    // SAFETY: a signal to our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(2), "{status:?}");
    let xml = std::fs::read_to_string(&junit).expect("JUnit written after SIGTERM");
    assert!(xml.contains("the gate was stopped"), "{xml}");
    assert!(xml.contains("r0"), "the runs done are there");
    assert!(xml.contains("r39"), "the runs not done are listed");
}

/// A `mode = "realtime"` run replays at its `rate` with real timing (its
/// results have end-to-end latency and pacing), and `--profile rig` holds
/// it to the rig's limits, not the ci ones: the same run passes one
/// profile and fails the other, naming the check.
#[test]
fn a_realtime_run_is_held_to_the_profile_asked_for() {
    let _one = serial();
    let p = tmp("realtime.toml");
    std::fs::write(
        &p,
        format!(
            r#"
[[run]]
name = "rt"
session = "{}/heavy-spin.mcap"
mode = "realtime"
rate = 8.0
[run.budgets.ci]
end_to_end_p99_us = 1000000
[run.budgets.rig]
end_to_end_p99_us = 1
"#,
            root().join("fixtures").display()
        ),
    )
    .unwrap();
    let run = |profile: &str, dir: &str| {
        let results = tmp(dir);
        let out = Command::new(env!("CARGO_BIN_EXE_ballrig"))
            .args(["gate", "--profile", profile, "--budgets"])
            .arg(&p)
            .arg("--results")
            .arg(&results)
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout).to_string();
        let r: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(results.join("rt.json")).unwrap())
                .unwrap();
        (out.status.code(), text, r)
    };
    let (code, text, r) = run("ci", "rt-ci");
    assert_eq!(code, Some(0), "{text}");
    assert_eq!(r["mode"], "realtime");
    let e2e = r["latency_us"]["end_to_end"]["p99"]
        .as_f64()
        .expect("end to end measured");
    assert!(
        r["latency_us"]["pacing_error"]["p99"].as_f64().is_some(),
        "pacing measured"
    );
    // At 8x the injected 1 ms network takes 125 us: end to end is more
    // (measured 236 us).
    assert!(e2e > 125.0, "{e2e} us");
    let (code, text, _) = run("rig", "rt-rig");
    assert_eq!(code, Some(1), "{text}");
    assert!(
        text.lines()
            .any(|l| l.contains("end_to_end_p99_us") && l.contains("FAIL")),
        "{text}"
    );
}

/// The committed budgets (fixtures/budgets.toml) in a folder of their own
/// beside the fixtures they name, with `edit` applied to the text.
fn committed_budgets(name: &str, edit: impl Fn(&str) -> String) -> PathBuf {
    let dir = tmp(name);
    std::fs::create_dir_all(&dir).unwrap();
    for f in ["default.mcap", "heavy-spin.mcap"] {
        let _ = std::fs::remove_file(dir.join(f));
        std::os::unix::fs::symlink(root().join("fixtures").join(f), dir.join(f)).unwrap();
    }
    let text = std::fs::read_to_string(root().join("fixtures/budgets.toml")).unwrap();
    let p = dir.join("budgets.toml");
    std::fs::write(&p, edit(&text)).unwrap();
    p
}

/// `ballrig gate` on `budgets` with `args`: its exit code, the summary
/// and the JUnit's failure texts.
fn gate_with(budgets: &Path, results: &Path, args: &[&str]) -> (i32, String, Vec<String>) {
    let junit = results.join("junit.xml");
    let out = Command::new(env!("CARGO_BIN_EXE_ballrig"))
        .args(["gate", "--profile", "ci", "--budgets"])
        .arg(budgets)
        .arg("--junit")
        .arg(&junit)
        .arg("--results")
        .arg(results)
        .args(args)
        .output()
        .unwrap();
    let xml = std::fs::read_to_string(&junit).unwrap_or_default();
    let failures = xml
        .lines()
        .filter_map(|l| l.trim().strip_prefix("<failure "))
        .filter_map(|l| Some(l.split_once('>')?.1.strip_suffix("</failure>")?.to_string()))
        .collect();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr),
        failures,
    )
}

fn assert_fails_on(what: &str, (code, text, failures): &(i32, String, Vec<String>), check: &str) {
    assert_eq!(*code, 1, "{what}: a failed check, not an error\n{text}");
    let failure = failures
        .iter()
        .find(|f| f.contains(&format!(".{check}: ")))
        .unwrap_or_else(|| panic!("{what}: no JUnit failure for {check}: {failures:#?}\n{text}"));
    eprintln!("{what}: {failure}");
}

/// The committed gate catches the published grip bounce, which the old
/// limits (second landing stage 2 at 1.1 m) let through.
#[test]
fn the_committed_gate_fails_the_grip_bounce_naming_the_check() {
    let _one = serial();
    let budgets = committed_budgets("grip", |t| {
        let run = "name = \"fg-fast\"";
        assert_eq!(t.matches(run).count(), 1);
        t.replacen(run, &format!("{run}\nbounce = \"grip\""), 1)
    });
    let results = tmp("grip-results");
    let r = gate_with(&budgets, &results, &["--run", "fg-fast"]);
    assert_fails_on("the grip bounce", &r, "landing_second_stage2_m");
    assert!(r.1.contains("1 runs") || r.1.contains("checks"), "{}", r.1);
}

/// A tracker under test can game the landing error by staying silent when
/// unsure, or by answering late (scored by what is in force at each
/// deadline, it still has a good landing in force): the committed gate's
/// tracker-under-test run fails both, naming the check. Both trackers are
/// `ballrig serve --reply` behind a small Python proxy
/// (tests/dut/proxy_tracker.py) that abstains for the first 60 detections
/// of each shot, or delays every answer by 8 ms; the two real-time replays
/// (95 s each) run side by side.
#[test]
fn the_committed_gate_fails_a_tracker_that_abstains_or_answers_late() {
    let _one = serial();
    let budgets = committed_budgets("gaming", |t| t.to_string());
    let proxy = root().join("tests/dut/proxy_tracker.py");
    let port = || {
        std::net::UdpSocket::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port()
    };
    let run = |mode: &str| {
        let (outer, inner) = (port(), port());
        let cmd = format!(
            "exec python3 {} {mode} {outer} {inner} -- \"$BALLRIG\" serve --reply --session-time \
             --shed-after 0 --listen 127.0.0.1:{inner} --calibration default.mcap",
            proxy.display()
        );
        let results = tmp(&format!("gaming-{}", mode.replace([':', '.'], "-")));
        let addr = format!("127.0.0.1:{outer}");
        let budgets = budgets.clone();
        std::thread::spawn(move || {
            gate_with(
                &budgets,
                &results,
                &["--run", "serve-dut", "--dut", &addr, "--dut-cmd", &cmd],
            )
        })
    };
    let (abstain, late) = (run("abstain:60"), run("late:0.008"));
    let (abstain, late) = (abstain.join().unwrap(), late.join().unwrap());
    assert_fails_on(
        "abstaining for 60 detections",
        &abstain,
        "coverage_first_stage1",
    );
    assert_fails_on("8 ms late", &late, "deadline_misses");
}

/// `--run` naming no run, and `--dut` with no tracker-under-test run to
/// put it in, are refused naming the file (exit 2), before anything runs.
#[test]
fn gate_run_and_dut_overrides_that_match_nothing_are_refused() {
    let b = budgets("0.5");
    let results = tmp("refused");
    let (code, text, _) = gate_with(&b, &results, &["--run", "nope"]);
    assert_eq!(code, 2, "{text}");
    assert!(
        text.contains("--run nope") && text.contains(&b.display().to_string()),
        "{text}"
    );
    let (code, text, _) = gate_with(&b, &results, &["--dut", "127.0.0.1:9", "--dut-cmd", "true"]);
    assert_eq!(code, 2, "{text}");
    assert!(text.contains("no run with a tracker under test"), "{text}");
}

/// `regression = "paired"`: a run held to the previous release's results
/// of the same run shot by shot. The grip bounce against the slip bounce's
/// results (a real regression of the second landing, 0.395 -> ~0.89 m at
/// stage 2 on the default fixture) fails naming the paired check; the same
/// release against itself passes with every interval at zero; the grip
/// results as the baseline of the slip bounce (an improvement) pass; no
/// baseline, or a baseline that is the results folder, cannot run (exit 2).
#[test]
fn a_paired_regression_budget_fails_a_real_regression_and_passes_no_change() {
    let _one = serial();
    let file = |name: &str, bounce: &str| {
        let p = tmp(&format!("paired-{name}.toml"));
        let text = format!(
            "[[run]]\nname = \"fg-fast\"\nsession = \"{}\"\nmode = \"fast\"\nbounce = \"{bounce}\"\n\
             [run.budgets.ci]\nregression = \"paired\"\n",
            root().join("fixtures/default.mcap").display()
        );
        std::fs::write(&p, text).unwrap();
        p
    };
    let (slip, grip) = (file("slip", "slip"), file("grip", "grip"));
    let dir = |n: &str| {
        let d = tmp(n);
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    };
    let (old_slip, old_grip) = (dir("paired-old-slip"), dir("paired-old-grip"));

    // No baseline: the run's paired checks cannot run, named.
    let (code, text, _) = gate_with(&slip, &old_slip, &[]);
    assert_eq!(code, 2, "{text}");
    assert!(
        text.contains("regression = \"paired\": needs --baseline"),
        "{text}"
    );
    let (code, text, _) = gate_with(&grip, &old_grip, &[]);
    assert_eq!(code, 2, "{text}");

    let base = |d: &Path| ["--baseline".to_string(), d.display().to_string()];
    let run = |budgets: &Path, out: &str, b: &Path| {
        let a = base(b);
        gate_with(budgets, &dir(out), &[a[0].as_str(), a[1].as_str()])
    };

    // The grip bounce against the slip bounce's results: a regression.
    let r = run(&grip, "paired-now-grip", &old_slip);
    eprintln!("{}", r.1);
    assert_fails_on("grip against slip", &r, "paired_lo_landing_second_stage2_m");
    // The same release against itself: every interval exactly zero.
    let (code, text, failures) = run(&slip, "paired-now-slip", &old_slip);
    assert_eq!(code, 0, "{text}\n{failures:#?}");
    let paired: Vec<&str> = text
        .lines()
        .filter(|l| l.contains("paired_lo_landing_"))
        .collect();
    assert!(paired.len() >= 6, "{text}");
    for l in &paired {
        let measured: f64 = l.split_whitespace().nth(4).unwrap().parse().unwrap();
        assert_eq!(measured, 0.0, "{l}");
    }
    // The slip bounce against the grip bounce's results: an improvement.
    let (code, text, _) = run(&slip, "paired-now-slip2", &old_grip);
    assert_eq!(code, 0, "{text}");

    // A baseline that is the results folder would be overwritten.
    let b = base(&old_slip);
    let (code, text, _) = gate_with(&slip, &old_slip, &[b[0].as_str(), b[1].as_str()]);
    assert_eq!(code, 2, "{text}");
    assert!(text.contains("is the input --baseline"), "{text}");
}

/// A fresh folder `name` with `s/simSEED.mcap`, a simulated session of
/// `shots` shots for each seed.
fn simulated(name: &str, seeds: &[&str], shots: u32) -> PathBuf {
    let dir = tmp(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("s")).unwrap();
    for seed in seeds {
        simulate(&dir.join(format!("s/sim{seed}.mcap")), seed, shots);
    }
    dir
}

fn simulate(out: &Path, seed: &str, shots: u32) {
    let ok = Command::new(env!("CARGO_BIN_EXE_ballrig"))
        .args([
            "simulate",
            "--shots",
            &shots.to_string(),
            "--seed",
            seed,
            "--out",
        ])
        .arg(out)
        .output()
        .unwrap();
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
}

fn corpus(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_ballrig"))
        .arg("corpus")
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).to_string(),
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

/// A corpus's cells replay into one results file each; a session that is
/// not one is named, its cells counted failed (exit 1), the others done; a
/// rerun skips what is done, a changed session is replayed again; shards
/// split the cells with none left out or given twice; a bad corpus file is
/// refused naming it (exit 2).
#[test]
fn a_corpus_runs_its_cells_skips_the_done_and_names_what_it_could_not() {
    let dir = simulated("corpus", &["1", "2"], 2);
    std::fs::write(dir.join("s/sim3.mcap"), b"not an mcap").unwrap();
    let file = dir.join("corpus.toml");
    std::fs::write(
        &file,
        "[[sessions]]\npath = \"s/sim*.mcap\"\n\n[[run]]\nname = \"fg\"\n\n[[run]]\nname = \"ekf\"\nestimator = \"ekf\"\n",
    )
    .unwrap();
    let f = file.to_str().unwrap();
    let results = dir.join("r");
    let r = results.to_str().unwrap();
    let (code, out, err) = corpus(&["run", f, "--results", r]);
    assert_eq!(code, 1, "{out}{err}");
    assert!(
        out.contains("6 cells: 4 replayed, 0 already done, 2 failed"),
        "{out}"
    );
    assert!(
        err.contains("corpus: sim3.fg failed: ") && err.contains("sim3.mcap"),
        "{err}"
    );
    for cell in ["sim1.fg", "sim1.ekf", "sim2.fg", "sim2.ekf"] {
        let text = std::fs::read_to_string(results.join(format!("{cell}.json"))).unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert!(v["landing_rmse_m"]["first"]["mean"].is_array(), "{cell}");
    }
    // Again, the broken session left out: nothing to replay.
    std::fs::remove_file(dir.join("s/sim3.mcap")).unwrap();
    let (code, out, _) = corpus(&["run", f, "--results", r]);
    assert_eq!(code, 0);
    assert!(out.contains("4 cells: 0 replayed, 4 already done"), "{out}");
    // A session that changed is replayed again, the other is not.
    simulate(&dir.join("s/sim2.mcap"), "7", 2);
    let (_, out, _) = corpus(&["run", f, "--results", r]);
    assert!(out.contains("4 cells: 2 replayed, 2 already done"), "{out}");
    // Shards: every cell in exactly one.
    let mut all = Vec::new();
    for s in ["1/3", "2/3", "3/3"] {
        let (code, out, _) = corpus(&["plan", f, "--shard", s]);
        assert_eq!(code, 0);
        all.extend(
            out.lines()
                .map(|l| l.split('\t').next().unwrap().to_string()),
        );
    }
    all.sort();
    assert_eq!(all, ["sim1.ekf", "sim1.fg", "sim2.ekf", "sim2.fg"]);
    // A merge of results from another binary or corpus file is refused
    // naming the file and the key, and writes nothing.
    let other = dir.join("other");
    let merge = |out: &Path| {
        let o = Command::new(env!("CARGO_BIN_EXE_ballrig"))
            .args(["report", "merge", r])
            .arg(&other)
            .arg("--out")
            .arg(out)
            .output()
            .unwrap();
        (
            o.status.code().unwrap_or(-1),
            String::from_utf8_lossy(&o.stderr).to_string(),
        )
    };
    std::fs::create_dir_all(&other).unwrap();
    for ext in ["json", "key"] {
        std::fs::copy(
            results.join(format!("sim1.fg.{ext}")),
            other.join(format!("zz.fg.{ext}")),
        )
        .unwrap();
    }
    let key = std::fs::read_to_string(other.join("zz.fg.key")).unwrap();
    let (code, err) = merge(&dir.join("merged-ok"));
    assert_eq!(code, 0, "{err}");
    for name in ["binary", "corpus"] {
        let tampered: String = key
            .lines()
            .map(|l| match l.strip_prefix(name) {
                Some(_) => format!("{name} 0000000000000000\n"),
                None => format!("{l}\n"),
            })
            .collect();
        std::fs::write(other.join("zz.fg.key"), tampered).unwrap();
        let out = dir.join(format!("merged-{name}"));
        let (code, err) = merge(&out);
        assert_eq!(code, 2, "{err}");
        assert!(
            err.contains("zz.fg.key")
                && err.contains(&format!("key `{name}`"))
                && err.contains("nothing merged"),
            "{err}"
        );
        assert!(!out.exists(), "a refused merge wrote {}", out.display());
    }
    // The report groups a corpus's cells by session kind and run.
    let rep = dir.join("rep");
    let o = Command::new(env!("CARGO_BIN_EXE_ballrig"))
        .args(["report", "--results", r, "--out"])
        .arg(&rep)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(rep.join("report.md")).unwrap();
    assert!(md.contains("## By session kind"), "{md}");
    for run in ["ekf", "fg"] {
        assert!(md.contains(&format!("| session | {run} | 2 | 4 |")), "{md}");
    }
    // Bad corpus files.
    for (text, says) in [
        (
            "[[sessions]]\npath = \"x\"\nsurprise = 1\n[[run]]\nname = \"a\"\n",
            "unknown field",
        ),
        (
            "[[sessions]]\npath = \"s/*.mcap\"\n[[run]]\nname = \"a\"\n[[run]]\nname = \"a\"\n",
            "given twice",
        ),
        (
            "[[sessions]]\npath = \"s/none*.mcap\"\n[[run]]\nname = \"a\"\n",
            "no session matches",
        ),
        (
            "[[sessions]]\npath = \"s/*.mcap\"\n[[run]]\nname = \"a b\"\n",
            "letters, digits",
        ),
        (
            "[[sessions]]\npath = \"s/gone.mcap\"\n[[run]]\nname = \"a\"\n",
            "no such session",
        ),
    ] {
        let bad = dir.join("bad.toml");
        std::fs::write(&bad, text).unwrap();
        let (code, _, err) = corpus(&["plan", bad.to_str().unwrap()]);
        assert_eq!(code, 2, "{text}: {err}");
        assert!(
            err.contains("bad.toml") && err.contains(says),
            "{text}: {err}"
        );
    }
}

/// A corpus run with a tracker under test: each of its cells a real-time
/// replay to the command it names (`ballrig serve --reply` here, started
/// per cell on a port the cell picks, with the cell's session), scored from
/// outside; two shards side by side on one machine each start their own
/// tracker and neither scores the other's; a rerun skips the done cells;
/// `dut` without a command, or a command with no port to listen on, is
/// refused naming the file.
#[test]
fn a_corpus_run_with_a_tracker_under_test_replays_each_cell_to_its_own_tracker() {
    let dir = simulated("corpus-dut", &["4", "5"], 2);
    let file = dir.join("corpus.toml");
    std::fs::write(
        &file,
        "[[sessions]]\npath = \"s/sim*.mcap\"\n\n[[run]]\nname = \"served\"\n\
         dut_cmd = \"\\\"$BALLRIG\\\" serve --reply --session-time --shed-after 0 \
         --listen 127.0.0.1:{port} --calibration {session}\"\n",
    )
    .unwrap();
    let (f, results) = (file.to_str().unwrap(), dir.join("r"));
    let r = results.to_str().unwrap();
    // Both shards at once: two trackers, two ports.
    let shard = |s: &str| {
        Command::new(env!("CARGO_BIN_EXE_ballrig"))
            .args(["corpus", "run", f, "--results", r, "--shard", s])
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (a, b) = (shard("1/2"), shard("2/2"));
    let mut ports = Vec::new();
    for (child, cell) in [(a, "sim4.served"), (b, "sim5.served")] {
        let out = child.wait_with_output().unwrap();
        let text = String::from_utf8_lossy(&out.stdout).to_string()
            + &String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(0), "{text}");
        assert!(text.contains("1 cells: 1 replayed"), "{text}");
        let v: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(results.join(format!("{cell}.json"))).unwrap(),
        )
        .unwrap();
        assert_eq!(v["mode"], "realtime", "{cell}");
        let dut = &v["dut"];
        assert_eq!(dut["ready"], true, "{cell}: {dut}");
        let command = dut["command"].as_str().unwrap();
        let session = dir.join(format!("s/{}.mcap", cell.split('.').next().unwrap()));
        assert!(
            command.contains(&format!("--calibration '{}'", session.display())),
            "{command}"
        );
        let addr = dut["addr"].as_str().unwrap();
        assert!(command.contains(&format!("--listen {addr} ")), "{command}");
        ports.push(addr.to_string());
        // Its own tracker answered every detection it was sent.
        assert_eq!(dut["never_answered"], 0, "{cell}: {dut}");
        assert!(dut["detections_sent"].as_u64().unwrap() > 100, "{dut}");
        assert!(v["landing_rmse_m"]["first"]["mean"][3].is_number(), "{v}");
    }
    assert_ne!(ports[0], ports[1], "two shards, two trackers");
    let (code, out, _) = corpus(&["run", f, "--results", r]);
    assert_eq!(code, 0);
    assert!(out.contains("2 cells: 0 replayed, 2 already done"), "{out}");

    for (bad, why) in [
        (
            "[[run]]\nname = \"x\"\ndut = \"127.0.0.1:9000\"\n",
            "dut needs dut_cmd",
        ),
        (
            "[[run]]\nname = \"x\"\ndut_cmd = \"my_tracker\"\n",
            "names no `{port}`",
        ),
    ] {
        let p = dir.join("bad.toml");
        std::fs::write(&p, format!("[[sessions]]\npath = \"s/sim*.mcap\"\n\n{bad}")).unwrap();
        let (code, _, err) = corpus(&["plan", p.to_str().unwrap()]);
        assert_eq!(code, 2, "{err}");
        assert!(err.contains("bad.toml") && err.contains(why), "{err}");
    }
}

/// A corpus against its baseline: each session kind and run pooled over
/// its cells, every session's shots paired with themselves (the shots of
/// all its cells counted, each named by cell and id). The same corpus
/// twice: no change at every figure, nothing moved; one shot of one cell
/// worse by 0.5 m: that shot named first where its figure is pooled.
#[test]
fn a_corpus_against_its_baseline_is_paired_over_every_session_of_a_run() {
    let dir = simulated("corpus-paired", &["1", "2"], 3);
    let file = dir.join("corpus.toml");
    std::fs::write(
        &file,
        "[[sessions]]\npath = \"s/sim*.mcap\"\nkind = \"simulated\"\n\n[[run]]\nname = \"ekf\"\nestimator = \"ekf\"\n",
    )
    .unwrap();
    let (new, old) = (dir.join("new"), dir.join("old"));
    for r in [&new, &old] {
        let (code, out, err) = corpus(&[
            "run",
            file.to_str().unwrap(),
            "--results",
            r.to_str().unwrap(),
        ]);
        assert_eq!(code, 0, "{out}{err}");
    }
    let report = |tag: &str| {
        let rep = dir.join(tag);
        let o = Command::new(env!("CARGO_BIN_EXE_ballrig"))
            .args(["report", "--regression", "paired", "--results"])
            .arg(&new)
            .arg("--baseline")
            .arg(&old)
            .arg("--out")
            .arg(&rep)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stdout));
        std::fs::read_to_string(rep.join("report.md")).unwrap()
    };
    let row = |md: &str, run: &str, metric: &str| -> Vec<String> {
        let line = md
            .lines()
            .find(|l| l.starts_with(&format!("| {run} | {metric} |")))
            .unwrap_or_else(|| panic!("no {run} {metric} row: {md}"));
        line.split('|').map(|c| c.trim().to_string()).collect()
    };
    let md = report("same");
    let m = "landing_first_stage2_m";
    let pooled = row(&md, "corpus simulated/ekf", m);
    let shots = |r: &[String]| r[3].parse::<usize>().unwrap();
    assert_eq!(
        shots(&pooled),
        shots(&row(&md, "sim1.ekf", m)) + shots(&row(&md, "sim2.ekf", m)),
        "{pooled:?}"
    );
    assert_eq!(pooled[5], "+0.0000", "{pooled:?}");
    assert_eq!(pooled[7], "no change shown", "{pooled:?}");
    assert_eq!(pooled[8], "none", "{pooled:?}");

    let p = new.join("sim2.ekf.json");
    let mut r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    let id = r["shots_detail"][1]["shot"].as_u64().unwrap();
    let e = &mut r["shots_detail"][1]["rmse_by_stage"][0][1];
    *e = serde_json::json!(e.as_f64().unwrap() + 0.5);
    std::fs::write(&p, r.to_string()).unwrap();
    let md = report("one-worse");
    let pooled = row(&md, "corpus simulated/ekf", m);
    assert!(
        pooled[8].starts_with(&format!("sim2.ekf#{id}: ")),
        "{pooled:?}"
    );
    assert!(
        pooled[5].starts_with('+') && pooled[5] != "+0.0000",
        "{pooled:?}"
    );
}
