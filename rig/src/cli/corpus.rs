//! `ballrig corpus`: a corpus file's cells listed (`plan`) or replayed
//! (`run`), all or one shard.

use crate::cli::Exit;
use crate::corpus::{self, CorpusFile, Outcome};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    pub action: Action,
}

#[derive(clap::Subcommand, Debug)]
pub enum Action {
    /// List the cells (session x run) and each one's results file.
    Plan {
        /// The corpus file (TOML: [[sessions]] and [[run]]).
        corpus: PathBuf,
        /// Only shard i of n (1-based), e.g. 2/4.
        #[arg(long, value_parser = crate::cli::gate::parse_shard)]
        shard: Option<(usize, usize)>,
        /// As JSON on standard output.
        #[arg(long)]
        json: bool,
    },
    /// Replay the cells into a results folder; done ones are skipped.
    Run {
        /// The corpus file (TOML: [[sessions]] and [[run]]).
        corpus: PathBuf,
        /// Only shard i of n (1-based), e.g. 2/4.
        #[arg(long, value_parser = crate::cli::gate::parse_shard)]
        shard: Option<(usize, usize)>,
        /// The folder each cell's `CELL.json` (and `CELL.key`) goes to.
        #[arg(long)]
        results: PathBuf,
    },
}

fn read(
    path: &std::path::Path,
    shard: Option<(usize, usize)>,
) -> anyhow::Result<Vec<corpus::Cell>> {
    let file = CorpusFile::read(path)?;
    let base = path.parent().unwrap_or(std::path::Path::new(""));
    Ok(corpus::shard(file.cells(base)?, shard))
}

pub fn run(a: Args) -> anyhow::Result<Exit> {
    match a.action {
        Action::Plan {
            corpus,
            shard,
            json,
        } => {
            let cells = read(&corpus, shard)?;
            if json {
                let v: Vec<_> = cells
                    .iter()
                    .map(|c| {
                        serde_json::json!({
                            "cell": c.name,
                            "session": c.session,
                            "kind": c.kind,
                            "truth": c.truth,
                            "run": c.run,
                        })
                    })
                    .collect();
                println!("{}", serde_json::to_string_pretty(&v)?);
            } else {
                for c in &cells {
                    println!("{}\t{}", c.name, c.session.display());
                }
                eprintln!("{} cells", cells.len());
            }
            Ok(Exit::Success)
        }
        Action::Run {
            corpus,
            shard,
            results,
        } => {
            let cells = read(&corpus, shard)?;
            let stop = Arc::new(AtomicBool::new(false));
            for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
                signal_hook::flag::register(sig, stop.clone())?;
            }
            let outcomes = corpus::run(&cells, &results, &stop, |c, o| match o {
                Outcome::Replayed => eprintln!("corpus: {} replayed", c.name),
                Outcome::AlreadyDone => eprintln!("corpus: {} already done", c.name),
                Outcome::Failed(e) => eprintln!("corpus: {} failed: {e}", c.name),
            })?;
            let count = |f: fn(&Outcome) -> bool| outcomes.iter().filter(|o| f(o)).count();
            let failed = count(|o| matches!(o, Outcome::Failed(_)));
            println!(
                "{} cells: {} replayed, {} already done, {failed} failed, {} not run (stopped)",
                cells.len(),
                count(|o| *o == Outcome::Replayed),
                count(|o| *o == Outcome::AlreadyDone),
                cells.len() - outcomes.len()
            );
            Ok(if failed > 0 || outcomes.len() < cells.len() {
                Exit::Failure
            } else {
                Exit::Success
            })
        }
    }
}
