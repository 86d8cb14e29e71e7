//! `ballrig report`: Markdown and HTML from results, regressions against a
//! baseline; `ballrig report merge` combines shard folders.

use crate::report;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct Args {
    #[command(subcommand)]
    pub action: Option<Action>,
    /// Folder of results JSONs (e.g. `ballrig gate --results`).
    #[arg(long, required = true)]
    pub results: Option<PathBuf>,
    /// The previous release's results folder: deltas and regressions.
    #[arg(long)]
    pub baseline: Option<PathBuf>,
    /// Where report.md and report.html go.
    #[arg(long, required = true)]
    pub out: Option<PathBuf>,
    /// Relative worsening (plus 5 mm) that counts as a regression.
    #[arg(long, default_value_t = 0.10, value_parser = crate::cli::values::relative)]
    pub tolerance: f64,
    /// What fails the report: `mean`, a mean worse than the tolerance;
    /// `paired`, a landing error whose paired per-shot change has its whole
    /// bootstrap 95 % interval above the tolerance (the other figures by
    /// the mean rule). The report shows both.
    #[arg(long, value_enum, default_value_t = RegressionRule::Mean)]
    pub regression: RegressionRule,
}

/// `--regression`.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum RegressionRule {
    Mean,
    Paired,
}

#[derive(clap::Subcommand, Debug)]
pub enum Action {
    /// Combine shard result folders into one.
    Merge {
        /// Shard folders.
        #[arg(required = true)]
        inputs: Vec<PathBuf>,
        /// The combined folder (one results JSON per run).
        #[arg(long)]
        out: PathBuf,
    },
}

pub fn run(args: Args) -> anyhow::Result<crate::cli::Exit> {
    if let Some(Action::Merge { inputs, out }) = args.action {
        crate::cli::paths::Paths::new()
            .inputs("DIR", &inputs)
            .output_dir("--out", Some(&out))
            .check()?;
        let n = report::merge(&inputs, &out)?;
        println!("{}: {n} runs", out.display());
        return Ok(crate::cli::Exit::Success);
    }
    let (results, out) = (args.results.expect("required"), args.out.expect("required"));
    let mut paths = crate::cli::paths::Paths::new()
        .input("--results", &results)
        .output_dir("--out", Some(&out));
    if let Some(b) = &args.baseline {
        paths = paths.input("--baseline", b);
    }
    paths.check()?;
    let runs = report::load_dir(&results)?;
    let kinds = report::Kinds::load(&results)?;
    let base = match &args.baseline {
        Some(b) => report::Baseline::of(&runs, &report::load_dir(b)?, &kinds, args.tolerance),
        None => report::Baseline::default(),
    };
    std::fs::create_dir_all(&out).map_err(|e| anyhow::anyhow!("{}: {e}", out.display()))?;
    std::fs::write(
        out.join("report.md"),
        report::markdown(&runs, &base, &kinds),
    )?;
    std::fs::write(out.join("report.html"), report::html(&runs, &base, &kinds))?;
    // Under `paired`, a landing error by stage that has an interval is
    // judged by it; every other figure by the mean rule.
    let judged_paired = |d: &&report::Delta| {
        args.regression == RegressionRule::Paired
            && base
                .paired
                .iter()
                .any(|p| p.run == d.run && p.metric == d.metric)
    };
    let mut regressions: Vec<(String, String, String)> = base
        .deltas
        .iter()
        .filter(|d| d.regression && !judged_paired(d))
        .map(|d| {
            (
                d.run.clone(),
                d.metric.clone(),
                format!("{:.3} -> {:.3}", d.old, d.new),
            )
        })
        .collect();
    if args.regression == RegressionRule::Paired {
        regressions.extend(
            base.paired
                .iter()
                .filter(|p| p.verdict == report::paired::Verdict::Regression)
                .map(|p| {
                    (
                        p.run.clone(),
                        p.metric.clone(),
                        format!(
                            "paired change {:+.3} m over {} shots, 95 % interval {:+.3} .. {:+.3} above {:.3}",
                            p.mean, p.shots, p.lo, p.hi, p.tolerance
                        ),
                    )
                }),
        );
    }
    println!(
        "{}: {} runs{}",
        out.display(),
        runs.len(),
        if args.baseline.is_some() {
            format!(", {} regressions", regressions.len())
        } else {
            String::new()
        }
    );
    for (run, metric, what) in &regressions {
        println!("REGRESSION {run} {metric}: {what}");
    }
    Ok(crate::cli::Exit::failure_if(!regressions.is_empty()))
}
