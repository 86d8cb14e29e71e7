//! `ballrig gate`: replay what a budget file lists and check every limit.

use crate::gate::{junit, BudgetFile};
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
    /// The previous release's results folder (its `gate --results DIR`):
    /// runs whose limits say `regression = "paired"` are held to it, shot
    /// by shot.
    #[arg(long)]
    pub baseline: Option<PathBuf>,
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
        .inputs("--baseline", args.baseline.as_slice())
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
    let sel = crate::gate::run::Selection {
        shard: args.shard,
        only: args.only.clone(),
        dut: args.dut.map(|a| (a, args.dut_cmd.clone())),
        baseline: args.baseline.clone(),
    };
    let out = match crate::gate::run::run(
        &file,
        &args.budgets,
        &profile,
        &sel,
        &stop,
        args.results.as_deref(),
    ) {
        Ok(o) => o,
        Err(e) if e.is::<crate::gate::run::GateError>() => {
            eprintln!("ballrig gate: {e}");
            return Ok(crate::cli::Exit::CouldNotRun);
        }
        Err(e) => return Err(e),
    };
    let summary = out.summary();
    print!("{summary}");
    if let Some(p) = &args.junit {
        let report = junit::Report {
            profile: &profile,
            checks: &out.checks,
            errors: &out.errors,
            seconds: &out.seconds,
            summary: &summary,
        };
        std::fs::write(p, junit::render(&report))
            .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
    }
    // Exit codes: 0 every check held, 1 one failed, 2 a run could not run.
    Ok(if !out.errors.is_empty() {
        crate::cli::Exit::CouldNotRun
    } else {
        crate::cli::Exit::failure_if(out.failed() > 0)
    })
}
