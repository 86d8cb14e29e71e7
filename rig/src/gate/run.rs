//! One gate: each run a budget file lists (by shard, by name, a tracker
//! under test of the caller's in place of the file's), replayed and held
//! to its profile's limits; a run that could not run is named with why.

use super::budgets::{Limits, Regression, DEFAULT_REGRESSION_TOLERANCE};
use super::{evaluate, BudgetFile, Check, RunSpec};
use crate::replay::realtime::RealtimeOptions;
use crate::replay::{run_fast, run_realtime, ReplayOptions, Transport};
use crate::results::{Mode, Results};
use ballrig_timing::time::secs;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Which of the file's runs, and with what in place of its tracker under test.
#[derive(Clone, Debug, Default)]
pub struct Selection {
    /// Shard i of n (1-based).
    pub shard: Option<(usize, usize)>,
    /// Only these runs (empty: all).
    pub only: Vec<String>,
    /// A tracker under test (address and command) for every run with one.
    pub dut: Option<(std::net::SocketAddr, Option<String>)>,
    /// The previous release's results folder (`RUN.json` each), for runs
    /// with `regression = "paired"`.
    pub baseline: Option<std::path::PathBuf>,
}

/// Why a gate could not start.
#[derive(Debug, thiserror::Error)]
pub enum GateError {
    #[error("{file}: no run has limits for profile `{profile}`")]
    NoProfile { file: String, profile: String },
    #[error("--run {name}: {file} has no run of that name")]
    NoSuchRun { file: String, name: String },
    #[error("--dut: {file} has no run with a tracker under test (dut) to replace")]
    NoDutRun { file: String },
}

/// What a gate found: every check, the runs that could not run (name,
/// why), and each run's seconds.
#[derive(Debug, Default)]
pub struct Outcome {
    pub profile: String,
    pub checks: Vec<Check>,
    pub errors: Vec<(String, String)>,
    pub seconds: BTreeMap<String, f64>,
}

impl Outcome {
    pub fn failed(&self) -> usize {
        self.checks.iter().filter(|c| !c.pass).count()
    }

    /// The table a CI log shows (and the JUnit's <system-out> keeps).
    pub fn summary(&self) -> String {
        use std::fmt::Write as _;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{:<22} {:<32} {:>14} {:>14}  verdict",
            "run", "check", "limit", "measured"
        );
        for c in &self.checks {
            let m = c
                .measured
                .map(|m| format!("{m:.4}"))
                .unwrap_or_else(|| "-".into());
            let _ = writeln!(
                s,
                "{:<22} {:<32} {:>2} {:>11.4} {:>14}  {}",
                c.run,
                c.name,
                c.op,
                c.limit,
                m,
                if c.pass { "pass" } else { "FAIL" }
            );
        }
        for (run, e) in &self.errors {
            let _ = writeln!(s, "{run:<22} could not run: {e}");
        }
        let _ = writeln!(
            s,
            "profile {}: {} checks, {} failed, {} runs could not run",
            self.profile,
            self.checks.len(),
            self.failed(),
            self.errors.len()
        );
        s
    }
}

/// Runs `file` (found at `path`) under `profile`: each selected run
/// replayed and checked, its results written into `results` if given;
/// `stop` (SIGINT, SIGTERM) leaves the runs not yet done as not run.
pub fn run(
    file: &BudgetFile,
    path: &Path,
    profile: &str,
    sel: &Selection,
    stop: &Arc<AtomicBool>,
    results: Option<&Path>,
) -> anyhow::Result<Outcome> {
    let name = path.display().to_string();
    if !file.runs.iter().any(|r| r.budgets.contains_key(profile)) {
        return Err(GateError::NoProfile {
            file: name,
            profile: profile.into(),
        }
        .into());
    }
    if let Some(n) = sel
        .only
        .iter()
        .find(|n| !file.runs.iter().any(|r| &&r.name == n))
    {
        return Err(GateError::NoSuchRun {
            file: name,
            name: n.clone(),
        }
        .into());
    }
    if sel.dut.is_some() && !file.runs.iter().any(|r| r.dut.is_some()) {
        return Err(GateError::NoDutRun { file: name }.into());
    }
    if let Some(dir) = results {
        std::fs::create_dir_all(dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
    }
    let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let clock = crate::replay::machine_clock();
    let mut out = Outcome {
        profile: profile.into(),
        ..Outcome::default()
    };
    for (i, spec) in file.runs.iter().enumerate() {
        if sel.shard.is_some_and(|(k, n)| i % n != k - 1) {
            continue;
        }
        if !sel.only.is_empty() && !sel.only.contains(&spec.name) {
            continue;
        }
        let mut spec = spec.clone();
        if let (Some(_), Some((addr, cmd))) = (spec.dut, &sel.dut) {
            spec.dut = Some(*addr);
            spec.dut_cmd = cmd.clone();
        }
        let spec = &spec;
        let Some(limits) = spec.budgets.get(profile) else {
            continue;
        };
        if stop.load(Ordering::Relaxed) {
            out.errors.push((
                spec.name.clone(),
                "not run: the gate was stopped (SIGINT or SIGTERM)".into(),
            ));
            continue;
        }
        let session = base.join(&spec.session);
        eprintln!(
            "gate: run `{}` ({} {} {}, {})",
            spec.name,
            spec.estimator,
            spec.spin_prior,
            spec.mode,
            session.display()
        );
        let started = clock.now();
        let r = replay(spec, &base, &session, stop, results);
        out.seconds
            .insert(spec.name.clone(), secs(clock.now() - started));
        let r = match r {
            Ok(r) => r,
            Err(e) => {
                out.errors.push((spec.name.clone(), format!("{e:#}")));
                continue;
            }
        };
        if let Some(dir) = results {
            r.write(&dir.join(format!("{}.json", spec.name)))?;
        }
        out.checks.extend(evaluate(&spec.name, limits, &r));
        if limits.regression == Some(Regression::Paired) {
            match paired_checks(&spec.name, limits, &r, sel.baseline.as_deref()) {
                Ok(c) => out.checks.extend(c),
                Err(e) => out
                    .errors
                    .push((spec.name.clone(), format!("regression = \"paired\": {e:#}"))),
            }
        }
        if let Some(limit) = limits.instructions_per_detection_max {
            let started = clock.now();
            match instructions_per_detection(spec, &session) {
                Ok(m) => out
                    .checks
                    .push(super::checks::instructions(&spec.name, limit, m)),
                Err(e) => out
                    .errors
                    .push((spec.name.clone(), format!("instruction count: {e:#}"))),
            }
            *out.seconds.entry(spec.name.clone()).or_default() += secs(clock.now() - started);
        }
    }
    Ok(out)
}

/// One check per landing and stage against the baseline's results of the
/// same run, paired shot by shot: it holds unless the change's bootstrap
/// 95 % interval lies wholly above the tolerance (`paired_lo_*`: measured
/// is the interval's lower end). The two releases' results are paired by run name, on the
/// same session file wherever each checkout keeps it.
fn paired_checks(
    run: &str,
    limits: &Limits,
    now: &Results,
    baseline: Option<&Path>,
) -> anyhow::Result<Vec<Check>> {
    use crate::paired::{paired, Verdict};
    let dir = baseline.ok_or_else(|| {
        anyhow::anyhow!(
            "needs --baseline DIR, the previous release's results (its `gate --results DIR`)"
        )
    })?;
    let path = dir.join(format!("{run}.json"));
    let text = std::fs::read_to_string(&path)
        .map_err(|e| anyhow::anyhow!("--baseline: {}: {e}", path.display()))?;
    let mut old = crate::results::read_results(&path, &text)?;
    let file = |s: &str| Path::new(s).file_name().map(|f| f.to_os_string());
    anyhow::ensure!(
        file(&old.session) == file(&now.session),
        "--baseline: {} replayed {}, this run {}",
        path.display(),
        old.session,
        now.session
    );
    old.session.clone_from(&now.session);
    let tol = limits
        .regression_tolerance
        .unwrap_or(DEFAULT_REGRESSION_TOLERANCE);
    let one = |r: Results| BTreeMap::from([(run.to_string(), r)]);
    let checks: Vec<Check> = paired(&one(now.clone()), &one(old), &BTreeMap::new(), tol)
        .into_iter()
        .map(|p| Check {
            run: run.into(),
            name: format!("paired_lo_{}", p.metric),
            op: "<=",
            limit: p.tolerance,
            measured: Some(p.lo),
            pass: p.verdict != Verdict::Regression,
        })
        .collect();
    anyhow::ensure!(
        !checks.is_empty(),
        "--baseline: {}: no landing scored on two shots by both releases",
        path.display()
    );
    Ok(checks)
}

fn replay(
    spec: &RunSpec,
    base: &Path,
    session: &Path,
    stop: &Arc<AtomicBool>,
    results: Option<&Path>,
) -> anyhow::Result<Results> {
    let opts = ReplayOptions {
        estimator: spec.estimator,
        spin_prior: spec.spin_prior,
        ..ReplayOptions::with_ball(session, spec.bounce, spec.court)
    };
    if spec.mode == Mode::Fast {
        return run_fast(&opts, |_| {});
    }
    let rt = RealtimeOptions {
        rate: spec.rate.unwrap_or(1.0),
        cores: Some((0, 1)),
        ..RealtimeOptions::new(stop.clone())
    };
    if let Some(addr) = spec.dut {
        let dut = crate::replay::dut::DutOptions {
            cmd: spec.dut_cmd.clone(),
            // The command's paths are relative to the budget file, as the
            // sessions are.
            cwd: (!base.as_os_str().is_empty()).then(|| base.to_path_buf()),
            stderr: results.map(|d| d.join(format!("{}.dut-stderr.log", spec.name))),
            ..crate::replay::dut::DutOptions::new(addr)
        };
        let p = crate::replay::Prepared::new(&opts, &rt.clock)?;
        return Ok(crate::replay::dut::run(&p, &opts, &rt, &dut)?.0);
    }
    let transport = spec.transport.unwrap_or(Transport::Inproc);
    Ok(run_realtime(&opts, &rt, transport, |_| {}, |_| {})?.0)
}

/// Instructions per detection of a fast replay of `session`, by callgrind.
fn instructions_per_detection(spec: &RunSpec, session: &Path) -> anyhow::Result<f64> {
    let dir = std::env::temp_dir().join(format!("ballrig-gate-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let out = dir.join(format!("{}.callgrind", spec.name));
    let json = dir.join(format!("{}.json", spec.name));
    let exe = std::env::current_exe()?;
    let status = std::process::Command::new("valgrind")
        .arg("--tool=callgrind")
        .arg(format!("--callgrind-out-file={}", out.display()))
        .arg(&exe)
        .args([
            "replay",
            "--fast",
            "--quiet",
            "--estimator",
            spec.estimator.name(),
            "--spin-prior",
            spec.spin_prior.name(),
            "--bounce",
            spec.bounce.name(),
            "--court",
            spec.court.name(),
            "--json",
        ])
        .arg(&json)
        .arg(session)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .map_err(|e| {
            anyhow::anyhow!("valgrind: {e} (install valgrind for the instruction check)")
        })?;
    anyhow::ensure!(
        status.success(),
        "valgrind --tool=callgrind failed: {status}"
    );
    let text = std::fs::read_to_string(&out)?;
    let total: f64 = text
        .lines()
        .find_map(|l| {
            l.strip_prefix("summary:")
                .or_else(|| l.strip_prefix("totals:"))
        })
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .ok_or_else(|| anyhow::anyhow!("{}: no summary line", out.display()))?;
    let r: Results = serde_json::from_str(&std::fs::read_to_string(&json)?)?;
    let _ = std::fs::remove_dir_all(&dir);
    Ok(total / (r.detections.received.max(1) as f64))
}
