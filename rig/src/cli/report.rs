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
    let deltas = match &args.baseline {
        Some(b) => report::deltas(&runs, &report::load_dir(b)?, args.tolerance),
        None => Vec::new(),
    };
    std::fs::create_dir_all(&out).map_err(|e| anyhow::anyhow!("{}: {e}", out.display()))?;
    std::fs::write(out.join("report.md"), report::markdown(&runs, &deltas))?;
    std::fs::write(out.join("report.html"), report::html(&runs, &deltas))?;
    let regressions: Vec<_> = deltas.iter().filter(|d| d.regression).collect();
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
    for d in &regressions {
        println!(
            "REGRESSION {} {}: {:.3} -> {:.3}",
            d.run, d.metric, d.old, d.new
        );
    }
    Ok(crate::cli::Exit::failure_if(!regressions.is_empty()))
}
