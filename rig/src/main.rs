//! The `ballrig` binary: parses, runs a subcommand, maps errors to exit codes.
//!
//! Exit codes: 0 success; 1 the command ran and found a failure (a session
//! that cannot be replayed, a replay that scored nothing or was stopped, a
//! ROS 2 tracker under test that never matched its topics, a gate that
//! failed); 2 it could not run (bad arguments, unreadable input,
//! an output path that would overwrite an input).

use clap::Parser;
use rig::cli;

fn main() {
    // Like any Unix tool, end quietly when the reader of stdout goes away
    // (`ballrig calibrate ... | head`) instead of panicking in println!;
    // results files are written to survive a kill, so they survive this.
    // SAFETY: called before any thread exists; SIG_DFL is always valid.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = cli::Cli::parse();
    let result = cli::run(cli);
    match result {
        Ok(exit) => std::process::exit(exit.code()),
        Err(e) => {
            eprintln!("ballrig: {}", message(&e));
            // A tracker under test that never matched the rig's topics:
            // the run ran, and found that.
            if e.chain().any(|c| c.is::<rig::ros2::node::Unmatched>()) {
                std::process::exit(cli::Exit::Failure.code());
            }
            std::process::exit(cli::Exit::CouldNotRun.code());
        }
    }
}

/// The error and its causes, each cause once: typed errors name their
/// file and show their cause, which the chain holds again.
fn message(e: &anyhow::Error) -> String {
    let mut msg = String::new();
    for cause in e.chain() {
        let c = cause.to_string();
        if !msg.contains(&c) {
            if !msg.is_empty() {
                msg.push_str(": ");
            }
            msg.push_str(&c);
        }
    }
    msg
}
