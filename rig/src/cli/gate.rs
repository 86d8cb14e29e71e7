//! `ballrig gate`: replay what a budget file lists and check every limit.

use crate::gate::{evaluate, junit, BudgetFile, Check};
use crate::replay::realtime::RealtimeOptions;
use crate::replay::{run_fast, run_realtime, ReplayOptions, Transport};
use crate::results::{Mode, Results};
use ballrig_timing::time::secs;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The budget file (TOML); `fixtures/budgets.toml` is the template.
    #[arg(long)]
    pub budgets: PathBuf,
    /// Which profile's limits (default: the file's `default_profile`, else ci).
    #[arg(long)]
    pub profile: Option<String>,
    /// Write JUnit XML here (one testcase per check).
    #[arg(long)]
    pub junit: Option<PathBuf>,
    /// Write each run's results JSON into this folder (`<run>.json`).
    #[arg(long)]
    pub results: Option<PathBuf>,
    /// Run only shard i of n (1-based), e.g. 2/4, for CI matrices.
    #[arg(long, value_parser = parse_shard)]
    pub shard: Option<(usize, usize)>,
    /// Run only this run (repeatable); the others are listed as not run.
    #[arg(long = "run", value_name = "NAME")]
    pub only: Vec<String>,
    /// Your tracker in place of every tracker under test the file names
    /// (runs with `dut`): the address it listens on, held to those runs'
    /// limits.
    #[arg(long, requires = "dut_cmd")]
    pub dut: Option<std::net::SocketAddr>,
    /// The command that starts it (as `replay --dut-cmd`).
    #[arg(long, requires = "dut")]
    pub dut_cmd: Option<String>,
}

pub fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let (i, n) = s.split_once('/').ok_or("expected i/n, e.g. 1/4")?;
    let i: usize = i
        .trim()
        .parse()
        .map_err(|_| format!("`{i}` is not a number"))?;
    let n: usize = n
        .trim()
        .parse()
        .map_err(|_| format!("`{n}` is not a number"))?;
    if n == 0 || i == 0 || i > n {
        return Err(format!("{s}: need 1 <= i <= n"));
    }
    Ok((i, n))
}

fn replay(
    spec: &crate::gate::RunSpec,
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
fn instructions_per_detection(spec: &crate::gate::RunSpec, session: &Path) -> anyhow::Result<f64> {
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

pub fn run(args: Args) -> anyhow::Result<crate::cli::Exit> {
    // CI jobs name a report path under a folder of their own (e.g.
    // target/gate/junit.xml): the gate makes that folder.
    if let Some(dir) = args.junit.as_deref().and_then(Path::parent) {
        if !dir.as_os_str().is_empty() && !dir.exists() {
            std::fs::create_dir_all(dir)
                .map_err(|e| anyhow::anyhow!("--junit: cannot make {}: {e}", dir.display()))?;
        }
    }
    crate::cli::paths::Paths::new()
        .input("--budgets", &args.budgets)
        .output("--junit", args.junit.as_deref())
        .output_dir("--results", args.results.as_deref())
        .check()?;
    // A CI timeout's SIGTERM (or Ctrl-C) stops the gate between runs (a
    // real-time run at once): the JUnit and the summary are still written,
    // the runs not done listed as not run.
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone())?;
    }
    let file = match BudgetFile::load(&args.budgets) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("ballrig gate: {e}");
            return Ok(crate::cli::Exit::CouldNotRun);
        }
    };
    let profile = args
        .profile
        .clone()
        .or(file.default_profile.clone())
        .unwrap_or_else(|| "ci".into());
    if !file.runs.iter().any(|r| r.budgets.contains_key(&profile)) {
        eprintln!(
            "ballrig gate: {}: no run has limits for profile `{profile}`",
            args.budgets.display()
        );
        return Ok(crate::cli::Exit::CouldNotRun);
    }
    let base = args
        .budgets
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default();
    if let Some(dir) = &args.results {
        std::fs::create_dir_all(dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
    }
    let mut checks: Vec<Check> = Vec::new();
    let mut errors: Vec<(String, String)> = Vec::new();
    let clock = crate::replay::machine_clock();
    let mut seconds: std::collections::BTreeMap<String, f64> = Default::default();
    if let Some(name) = args
        .only
        .iter()
        .find(|n| !file.runs.iter().any(|r| &&r.name == n))
    {
        eprintln!(
            "ballrig gate: --run {name}: {} has no run of that name",
            args.budgets.display()
        );
        return Ok(crate::cli::Exit::CouldNotRun);
    }
    if args.dut.is_some() && !file.runs.iter().any(|r| r.dut.is_some()) {
        eprintln!(
            "ballrig gate: --dut: {} has no run with a tracker under test (dut) to replace",
            args.budgets.display()
        );
        return Ok(crate::cli::Exit::CouldNotRun);
    }
    for (i, spec) in file.runs.iter().enumerate() {
        if let Some((k, n)) = args.shard {
            if i % n != k - 1 {
                continue;
            }
        }
        if !args.only.is_empty() && !args.only.contains(&spec.name) {
            continue;
        }
        let mut spec = spec.clone();
        if spec.dut.is_some() && args.dut.is_some() {
            spec.dut = args.dut;
            spec.dut_cmd = args.dut_cmd.clone();
        }
        let spec = &spec;
        let Some(limits) = spec.budgets.get(&profile) else {
            continue;
        };
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            errors.push((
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
        let r = replay(spec, &base, &session, &stop, args.results.as_deref());
        seconds.insert(spec.name.clone(), secs(clock.now() - started));
        let r = match r {
            Ok(r) => r,
            Err(e) => {
                errors.push((spec.name.clone(), format!("{e:#}")));
                continue;
            }
        };
        if let Some(dir) = &args.results {
            r.write(&dir.join(format!("{}.json", spec.name)))?;
        }
        checks.extend(evaluate(&spec.name, limits, &r));
        if let Some(limit) = limits.instructions_per_detection_max {
            let started = clock.now();
            match instructions_per_detection(spec, &session) {
                Ok(m) => checks.push(crate::gate::checks::instructions(&spec.name, limit, m)),
                Err(e) => errors.push((spec.name.clone(), format!("instruction count: {e:#}"))),
            }
            *seconds.entry(spec.name.clone()).or_default() += secs(clock.now() - started);
        }
    }
    // The summary, printed and kept for the JUnit's <system-out>.
    use std::fmt::Write as _;
    let mut summary = String::new();
    let _ = writeln!(
        summary,
        "{:<22} {:<32} {:>14} {:>14}  verdict",
        "run", "check", "limit", "measured"
    );
    for c in &checks {
        let m = c
            .measured
            .map(|m| format!("{m:.4}"))
            .unwrap_or_else(|| "-".into());
        let _ = writeln!(
            summary,
            "{:<22} {:<32} {:>2} {:>11.4} {:>14}  {}",
            c.run,
            c.name,
            c.op,
            c.limit,
            m,
            if c.pass { "pass" } else { "FAIL" }
        );
    }
    for (run, e) in &errors {
        let _ = writeln!(summary, "{run:<22} could not run: {e}");
    }
    let failed = checks.iter().filter(|c| !c.pass).count();
    let _ = writeln!(
        summary,
        "profile {profile}: {} checks, {failed} failed, {} runs could not run",
        checks.len(),
        errors.len()
    );
    print!("{summary}");
    if let Some(p) = &args.junit {
        let report = junit::Report {
            profile: &profile,
            checks: &checks,
            errors: &errors,
            seconds: &seconds,
            summary: &summary,
        };
        std::fs::write(p, junit::render(&report))
            .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
    }
    // Exit codes: 0 every check held, 1 one failed, 2 a run could not run.
    Ok(if !errors.is_empty() {
        crate::cli::Exit::CouldNotRun
    } else {
        crate::cli::Exit::failure_if(failed > 0)
    })
}
