//! The `ballrig` binary: parses, runs a subcommand, maps errors to exit codes.
//!
//! Exit codes: 0 success; 1 the command ran and found a failure (a session
//! that cannot be replayed, a gate that failed); 2 it could not run (bad
//! arguments, unreadable input).

use clap::{Parser, Subcommand};
use rig::cli;

#[derive(Parser)]
#[command(
    name = "ballrig",
    version,
    about = "Hardware-in-the-loop test rig and replay harness for a multi-camera tennis-ball tracker"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Simulate a session: six cameras, shots, poses and truth.
    Simulate(cli::simulate::Args),
    /// Show what a session holds and every problem found in it.
    Info(cli::info::Args),
    /// Replay a session through a tracker; print latency and landing error.
    Replay(cli::replay::Args),
    /// Run the tracker as the field service on UDP datagrams.
    Serve(cli::serve::Args),
    /// Replay what a budget file lists and check every limit (CI gates).
    Gate(cli::gate::Args),
    /// Markdown and HTML reports from results; regressions against a baseline.
    Report(cli::report::Args),
    /// Turn other recordings into sessions.
    Import(cli::import::Args),
    /// Spin labels by iteration and the TCN's dataset (NPZ).
    Label(cli::label::Args),
    /// Refine camera poses from the ball's flights; level to the court.
    Calibrate(cli::calibrate::Args),
}

fn main() {
    // Like any Unix tool, end quietly when the reader of stdout goes away
    // (`ballrig calibrate ... | head`) instead of panicking in println!;
    // results files are written to survive a kill, so they survive this.
    // SAFETY: called before any thread exists; SIG_DFL is always valid.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate(a) => cli::simulate::run(a),
        Command::Info(a) => cli::info::run(a),
        Command::Replay(a) => cli::replay::run(a),
        Command::Serve(a) => cli::serve::run_cli(a),
        Command::Gate(a) => cli::gate::run(a),
        Command::Report(a) => cli::report::run(a),
        Command::Import(a) => cli::import::run(a),
        Command::Label(a) => cli::label::run(a),
        Command::Calibrate(a) => cli::calibrate::run(a),
    };
    match result {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!("ballrig: {e:#}");
            std::process::exit(2);
        }
    }
}
