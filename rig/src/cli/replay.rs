//! `ballrig replay`: drive a tracker with a recorded session.

use crate::replay::engine::SpinPriorMode;
use crate::replay::network::NetworkOptions;
use crate::replay::{run_fast, EstimatorKind, ReplayOptions};
use crate::results::Results;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Session (MCAP); the committed default fixture when omitted.
    pub session: Option<PathBuf>,
    /// Which tracker.
    #[arg(long, value_enum, default_value_t = EstimatorKind::Fg)]
    pub estimator: EstimatorKind,
    /// Where the spin prior on W_0 comes from.
    #[arg(long, value_enum, default_value_t = SpinPriorMode::None)]
    pub spin_prior: SpinPriorMode,
    /// As fast as possible, deterministic.
    #[arg(long)]
    pub fast: bool,
    /// Write the results JSON here (results-format.md).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Injected one-way network latency (e.g. 1ms, 500us).
    #[arg(long, default_value = "1ms", value_parser = parse_duration_ns)]
    pub latency: i64,
    /// Injected jitter (std of a normal), e.g. 100us.
    #[arg(long, default_value = "0", value_parser = parse_duration_ns)]
    pub jitter: i64,
    /// Fraction of datagrams lost.
    #[arg(long, default_value_t = 0.0)]
    pub loss: f64,
    /// Fraction of datagrams held back by 5 ms (reordered).
    #[arg(long, default_value_t = 0.0)]
    pub reorder: f64,
    /// Fraction of datagrams duplicated.
    #[arg(long, default_value_t = 0.0)]
    pub duplicate: f64,
    /// Seed of the injected network.
    #[arg(long, default_value_t = 1)]
    pub net_seed: u64,
    /// Write one JSON line per detection: outcome, compute time, estimate.
    #[arg(long)]
    pub trace: Option<PathBuf>,
    /// Write every track's states and their batch smoothing (JSON), with the
    /// model and cameras, for cross-checks.
    #[arg(long)]
    pub export_tracks: Option<PathBuf>,
}

/// "1ms", "250us", "2.5ms", "1s", "300ns" or plain ns.
pub fn parse_duration_ns(s: &str) -> Result<i64, String> {
    let s = s.trim();
    let (num, mult) = if let Some(n) = s.strip_suffix("ms") {
        (n, 1e6)
    } else if let Some(n) = s.strip_suffix("us") {
        (n, 1e3)
    } else if let Some(n) = s.strip_suffix("ns") {
        (n, 1.0)
    } else if let Some(n) = s.strip_suffix('s') {
        (n, 1e9)
    } else {
        (s, 1.0)
    };
    let v: f64 = num
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a duration (e.g. 1ms, 250us)"))?;
    if v.is_nan() || v < 0.0 || !v.is_finite() {
        return Err(format!("`{s}`: a duration is finite and not negative"));
    }
    Ok((v * mult).round() as i64)
}

pub fn default_session() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/default.mcap")
}

pub fn run(args: Args) -> anyhow::Result<i32> {
    let session = args.session.clone().unwrap_or_else(default_session);
    for (name, p) in [
        ("--loss", args.loss),
        ("--reorder", args.reorder),
        ("--duplicate", args.duplicate),
    ] {
        if !(0.0..=1.0).contains(&p) {
            anyhow::bail!("{name} {p}: a fraction between 0 and 1");
        }
    }
    let opts = ReplayOptions {
        session,
        estimator: args.estimator,
        spin_prior: args.spin_prior,
        network: NetworkOptions {
            latency_ns: args.latency,
            jitter_ns: args.jitter,
            loss: args.loss,
            reorder: args.reorder,
            duplicate: args.duplicate,
            seed: args.net_seed,
            ..NetworkOptions::default()
        },
        fg: Default::default(),
    };
    let mut trace = Vec::new();
    let want_trace = args.trace.is_some();
    let results = run_fast(&opts, |e| {
        if want_trace {
            if let Some(l) = crate::replay::export::trace_line(e) {
                trace.push(l);
            }
        }
    })?;
    if let Some(p) = &args.trace {
        crate::replay::export::write_trace(p, &trace)?;
    }
    if let Some(p) = &args.export_tracks {
        crate::replay::export::export_tracks(&opts, p)?;
    }
    if let Some(p) = &args.json {
        results.write(p)?;
    }
    print_summary(&results);
    Ok(0)
}

fn fmt(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.3}")).unwrap_or_else(|| "-".into())
}

pub fn print_summary(r: &Results) {
    println!(
        "{}  estimator {}  spin prior {}  mode {}  ({} shots, {:.1}x real time)",
        r.session, r.estimator, r.spin_prior, r.mode, r.shots, r.speed_x
    );
    let d = &r.detections;
    println!(
        "detections: {} received, {} used, {} rejected, {} late, {} gated, {} buffered, {} duplicates, {} lost in network",
        d.received, d.used, d.rejected, d.late, d.gated, d.buffered, d.duplicates, d.lost_in_network
    );
    println!("latency (us)        p50       p99       max");
    for (name, p) in [
        ("compute", &r.latency_us.compute),
        ("end-to-end", &r.latency_us.end_to_end),
        ("pacing error", &r.latency_us.pacing_error),
    ] {
        match p {
            Some(p) => println!("  {name:<14} {:>9.1} {:>9.1} {:>9.1}", p.p50, p.p99, p.max),
            None => println!("  {name:<14} {:>9} {:>9} {:>9}", "-", "-", "-"),
        }
    }
    println!("deadline misses: {}", r.deadline_misses);
    println!("landing RMSE (m), mean over shots    stage 1   stage 2   stage 3   stage 4");
    for (name, s) in [
        ("first bounce", &r.landing_rmse_m.first),
        ("second bounce", &r.landing_rmse_m.second),
    ] {
        println!(
            "  {name:<33} {:>9} {:>9} {:>9} {:>9}",
            fmt(s.mean[0]),
            fmt(s.mean[1]),
            fmt(s.mean[2]),
            fmt(s.mean[3])
        );
    }
    if let Some(s) = r.spin_prior_rmse_hz {
        println!("spin prior RMSE: {s:.2} Hz");
    }
    for reset in &r.track_resets {
        println!("track reset: {reset}");
    }
}
