//! `ballrig serve`: the tracker as the field service.

use crate::replay::engine::SpinPriorMode;
use crate::replay::{make_tracker, read_cameras, EstimatorKind};
use crate::serve::{run, Service};
use crate::truth::SessionTruth;
use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// A session whose calibration (camera_info, /tf_static) the rig uses.
    #[arg(long)]
    pub calibration: PathBuf,
    /// Address to receive the camera hosts' datagrams on (port 0: any; the
    /// chosen address is printed first).
    #[arg(long, default_value = "127.0.0.1:9870")]
    pub listen: SocketAddr,
    /// Where to send landing predictions (one datagram per detection).
    #[arg(long)]
    pub predictions_to: Option<SocketAddr>,
    #[arg(long, value_enum, default_value_t = EstimatorKind::Fg)]
    pub estimator: EstimatorKind,
    #[arg(long, value_enum, default_value_t = SpinPriorMode::None)]
    pub spin_prior: SpinPriorMode,
    /// Stamps are already on the session's time axis (no epoch subtracted).
    #[arg(long)]
    pub session_time: bool,
    /// The TCN for `--spin-prior tcn` (default: the built-in model).
    #[arg(long)]
    pub tcn_model: Option<PathBuf>,
    /// Write the counters and latencies as JSON here on exit.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

pub fn run_cli(args: Args) -> anyhow::Result<i32> {
    let cams = read_cameras(&args.calibration)?;
    let opts = crate::replay::ReplayOptions {
        session: args.calibration.clone(),
        estimator: args.estimator,
        spin_prior: args.spin_prior,
        network: Default::default(),
        fg: Default::default(),
        baseline: Default::default(),
        exclude_cameras: Vec::new(),
        tcn_model: args.tcn_model.clone(),
    };
    let tracker = make_tracker(args.estimator, &cams, &opts)?;
    let engine = crate::replay::engine_for(&opts, tracker, SessionTruth::default())?;
    let socket =
        UdpSocket::bind(args.listen).map_err(|e| anyhow::anyhow!("{}: {e}", args.listen))?;
    let predictions = match args.predictions_to {
        Some(to) => Some((UdpSocket::bind("0.0.0.0:0")?, to)),
        None => None,
    };
    let ids: Vec<u8> = cams.iter().map(|c| c.id).collect();
    let mut service = Service::new(engine, &ids, predictions, args.session_time.then_some(0));
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone())?;
    }
    println!("listening on {}", socket.local_addr()?);
    use std::io::Write;
    std::io::stdout().flush()?;
    let never = AtomicBool::new(false);
    run(&socket, &mut service, &stop, &never, |_, _, _| {})?;
    let pct =
        |l: &ballrig_timing::histogram::Latency| l.percentiles().map(crate::results::Pct::from);
    let report = serde_json::json!({
        "counters": service.counters,
        "detections": service.engine.counts,
        "latency_us": { "compute": pct(&service.compute), "end_to_end": pct(&service.end_to_end) },
        "deadline_misses": service.deadline_misses,
    });
    println!("{}", serde_json::to_string_pretty(&report)?);
    if let Some(p) = &args.json {
        std::fs::write(p, serde_json::to_string_pretty(&report)?)
            .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
    }
    Ok(0)
}
