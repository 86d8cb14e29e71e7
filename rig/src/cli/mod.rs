//! The subcommands of the `ballrig` binary, one file each.

pub mod ball;
pub mod calibrate;
pub mod corpus;
pub mod fit_ball;
pub mod gate;
pub mod import;
pub mod info;
pub mod json;
pub mod label;
pub mod paths;
pub mod play;
pub mod replay;
pub mod report;
pub mod ros2;
pub mod serve;
pub mod simulate;
pub mod tracker;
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
    Replay(Box<replay::Args>),
    /// Publish a session on ROS 2 at the rig's timing, nothing scored.
    Play(play::Args),
    /// Run the tracker as the field service on UDP datagrams.
    Serve(serve::Args),
    /// A corpus's cells (sessions x runs): list them or replay them, by shard.
    Corpus(corpus::Args),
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
    /// Fit the ball's and court's constants (a ball file) from sessions.
    FitBall(fit_ball::Args),
}

/// Runs the parsed command: its exit code, or the error that kept it from
/// running (exit 2).
pub fn run(cli: Cli) -> anyhow::Result<Exit> {
    match cli.command {
        Command::Simulate(a) => simulate::run(a),
        Command::Info(a) => info::run(a),
        Command::Replay(a) => replay::run(*a),
        Command::Play(a) => play::run(a),
        Command::Serve(a) => serve::run_cli(a),
        Command::Corpus(a) => corpus::run(a),
        Command::Gate(a) => gate::run(a),
        Command::Report(a) => report::run(a),
        Command::Import(a) => import::run(a),
        Command::Label(a) => label::run(a),
        Command::Calibrate(a) => calibrate::run(a),
        Command::FitBall(a) => fit_ball::run(a),
    }
}

/// How a command ended: the process's exit code (README, docs/commands.md).
/// An error returned instead is [`Exit::CouldNotRun`], printed by `main`,
/// the one place errors become codes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Exit {
    /// It ran and found nothing wrong.
    Success,
    /// It ran and found a failure (a check, a regression, nothing scored).
    Failure,
    /// It could not run (bad arguments, unreadable input, a refused output).
    CouldNotRun,
}

impl Exit {
    pub fn code(self) -> i32 {
        match self {
            Exit::Success => 0,
            Exit::Failure => 1,
            Exit::CouldNotRun => 2,
        }
    }

    /// Success unless `failed`.
    pub fn failure_if(failed: bool) -> Self {
        if failed {
            Exit::Failure
        } else {
            Exit::Success
        }
    }
}

/// The line docs/commands.md's generated reference starts after.
pub const REFERENCE_MARKER: &str = "<!-- Generated from the command line's own definitions (clap) by `BALLRIG_BLESS=1 cargo test --release -p ballrig-rig --lib reference`; a test fails when it differs. -->";

/// Every subcommand's full help, as Markdown: what docs/commands.md ends
/// with, so the page cannot drift from the flags.
pub fn reference() -> String {
    use clap::CommandFactory;
    fn walk(cmd: &mut clap::Command, path: &str, out: &mut String) {
        let name = format!("{path} {}", cmd.get_name()).trim().to_string();
        let help = cmd.render_long_help().to_string();
        out.push_str(&format!(
            "\n### `{name}`\n\n```text\n{}\n```\n",
            help.trim_end()
        ));
        let subs: Vec<String> = cmd
            .get_subcommands()
            .map(|c| c.get_name().to_string())
            .filter(|n| n != "help")
            .collect();
        for n in subs {
            if let Some(sub) = cmd.find_subcommand_mut(&n) {
                walk(sub, &name, out);
            }
        }
    }
    let mut cmd = Cli::command().bin_name("ballrig");
    cmd.build();
    let mut out = String::new();
    walk(&mut cmd, "", &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::Cli;

    /// docs/commands.md ends with [`super::reference`]: the flags as the
    /// binary defines them.
    #[test]
    fn the_reference_in_docs_commands_md_is_the_command_line_s_own() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/commands.md");
        let text = std::fs::read_to_string(&path).unwrap();
        let at = text
            .find(super::REFERENCE_MARKER)
            .expect("docs/commands.md has the reference marker");
        let head = &text[..at + super::REFERENCE_MARKER.len()];
        let want = format!("{head}\n{}", super::reference());
        if std::env::var_os("BALLRIG_BLESS").is_some() {
            std::fs::write(&path, &want).unwrap();
            return;
        }
        assert!(
            text == want,
            "docs/commands.md's reference differs from the command line: regenerate it with \
             BALLRIG_BLESS=1 cargo test --release -p ballrig-rig --lib reference"
        );
    }
    use clap::CommandFactory;

    /// Every subcommand (at any depth), option and argument says what it is.
    #[test]
    fn every_command_option_and_argument_has_help() {
        fn walk(cmd: &clap::Command, path: &str, missing: &mut Vec<String>) {
            for a in cmd.get_arguments() {
                let builtin = matches!(a.get_id().as_str(), "help" | "version");
                if !builtin && a.get_help().is_none_or(|h| h.to_string().trim().is_empty()) {
                    missing.push(format!("{path} {}", a.get_id()));
                }
            }
            for sub in cmd.get_subcommands() {
                if sub.get_about().is_none() {
                    missing.push(format!("{path} {}", sub.get_name()));
                }
                walk(sub, &format!("{path} {}", sub.get_name()), missing);
            }
        }
        let mut missing = Vec::new();
        walk(&Cli::command(), "ballrig", &mut missing);
        assert!(missing.is_empty(), "no help text: {missing:#?}");
    }

    /// `--json` takes a path wherever it is offered.
    #[test]
    fn json_takes_a_value_on_every_subcommand() {
        let mut offered = 0;
        for sub in Cli::command().get_subcommands() {
            if let Some(a) = sub.get_arguments().find(|a| a.get_id() == "json") {
                offered += 1;
                assert!(
                    a.get_action().takes_values(),
                    "{}: --json is a flag",
                    sub.get_name()
                );
            }
        }
        assert!(offered >= 5, "--json on {offered} subcommands");
    }
}
