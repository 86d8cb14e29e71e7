//! The subcommands of the `ballrig` binary, one file each.

pub mod calibrate;
pub mod gate;
pub mod import;
pub mod info;
pub mod label;
pub mod paths;
pub mod replay;
pub mod report;
pub mod serve;
pub mod simulate;
pub mod values;

/// The command line (the binary parses it; the fuzzers too).
#[derive(clap::Parser)]
#[command(
    name = "ballrig",
    version,
    about = "Hardware-in-the-loop test rig and replay harness for a multi-camera tennis-ball tracker"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(clap::Subcommand)]
pub enum Command {
    /// Simulate a session: six cameras, shots, poses and truth.
    Simulate(simulate::Args),
    /// Show what a session holds and every problem found in it.
    Info(info::Args),
    /// Replay a session through a tracker; print latency and landing error.
    Replay(replay::Args),
    /// Run the tracker as the field service on UDP datagrams.
    Serve(serve::Args),
    /// Replay what a budget file lists and check every limit (CI gates).
    Gate(gate::Args),
    /// Markdown and HTML reports from results; regressions against a baseline.
    Report(report::Args),
    /// Turn other recordings into sessions.
    Import(import::Args),
    /// Spin labels by iteration and the TCN's dataset (NPZ).
    Label(label::Args),
    /// Refine camera poses from the ball's flights; level to the court.
    Calibrate(calibrate::Args),
}

/// Runs the parsed command: its exit code, or the error that kept it from
/// running (exit 2).
pub fn run(cli: Cli) -> anyhow::Result<i32> {
    match cli.command {
        Command::Simulate(a) => simulate::run(a),
        Command::Info(a) => info::run(a),
        Command::Replay(a) => replay::run(a),
        Command::Serve(a) => serve::run_cli(a),
        Command::Gate(a) => gate::run(a),
        Command::Report(a) => report::run(a),
        Command::Import(a) => import::run(a),
        Command::Label(a) => label::run(a),
        Command::Calibrate(a) => calibrate::run(a),
    }
}
