//! The command line's parsing: any argument vector (split at NUL bytes)
//! after `ballrig SUBCOMMAND` parses or is refused by clap with an error;
//! the value parsers (durations, fractions, cores, stalls, shards, priors,
//! ranges) never panic, and a parsed number is within its option's range.
#![no_main]
use clap::Parser;
use libfuzzer_sys::fuzz_target;
use rig::cli::{Cli, Command};

const SUBCOMMANDS: [&str; 9] = [
    "replay", "simulate", "info", "serve", "gate", "report", "import", "label", "calibrate",
];

fuzz_target!(|data: &[u8]| {
    let Some((&first, rest)) = data.split_first() else {
        return;
    };
    let Ok(text) = std::str::from_utf8(rest) else {
        return;
    };
    let mut argv = vec!["ballrig", SUBCOMMANDS[first as usize % SUBCOMMANDS.len()]];
    argv.extend(text.split('\0'));
    if let Ok(cli) = Cli::try_parse_from(&argv) {
        if let Command::Replay(a) = cli.command {
            let max = rig::cli::values::MAX_DURATION_NS;
            for d in [a.latency, a.jitter, a.budget, a.reorder_delay, a.pairing_window] {
                assert!((0..=max).contains(&d), "{d}");
            }
            for f in [a.loss, a.reorder, a.duplicate] {
                assert!((0.0..=1.0).contains(&f), "{f}");
            }
            assert!(a.rate > 0.0 && a.rate <= 1000.0);
        }
    }
});
