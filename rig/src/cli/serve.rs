//! `ballrig serve`: the tracker as the field service.

use crate::drive::make_tracker;
use crate::drive::{Consumer, Driver, SpinPriorMode, SpinPriors};
use crate::serve::{run, Predictions, Service};
use crate::session::calibration::read_cameras;
use crate::tally::Tally;
use ballrig_timing::clock::{Clock, SystemMonotonic};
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
    #[arg(long, conflicts_with = "reply")]
    pub predictions_to: Option<SocketAddr>,
    /// Answer each detection's sender from the listening socket, as a
    /// device under test answers the rig (docs/protocol.md): a hello
    /// first, then one prediction (or no track) per detection.
    #[arg(long)]
    pub reply: bool,
    #[command(flatten)]
    pub tracker: crate::cli::tracker::TrackerArgs,
    /// Stamps are already on the session's time axis (no epoch subtracted).
    #[arg(long)]
    pub session_time: bool,
    /// Under overload, drop detections already older than this when read
    /// (counted `shed_stale`) so the tracker stays current; 0 never sheds.
    #[arg(long, default_value = "50ms", value_parser = crate::cli::replay::parse_duration_ns)]
    pub shed_after: i64,
    /// Receive buffer of the socket, bytes (the kernel's queue when the
    /// service is behind; what overflows it is counted `kernel_drops`).
    #[arg(long, default_value_t = 4 << 20, value_parser = clap::value_parser!(u32).range(4096..=1 << 30))]
    pub recv_buffer: u32,
    /// Serve as a ROS 2 node instead (no ROS install needed): subscribe to
    /// the cameras' `/camera_N/ball`, `/shots` and `/pose/keypoints`, and
    /// publish a `ballrig_msgs/LandingAnswer` after each detection on
    /// --prediction-topic (docs/protocol.md, "ROS 2").
    #[arg(long, conflicts_with_all = ["predictions_to", "reply", "session_time"])]
    pub ros2: bool,
    /// With --ros2: ROS_DOMAIN_ID (the environment's, else 0, by default).
    #[arg(long, requires = "ros2")]
    pub domain: Option<u16>,
    /// With --ros2: where the answers are published.
    #[arg(long, requires = "ros2", default_value = "/ballrig/prediction")]
    pub prediction_topic: String,
    /// With --ros2: hold each sample this long after it was written and
    /// feed them in the order written (six cameras are six DDS topics, read
    /// apart, where one UDP socket keeps the order); the writers' clock and
    /// this machine's must be one. 0 feeds each sample as it is read.
    #[arg(long, requires = "ros2", default_value = "0ms", value_parser = crate::cli::replay::parse_duration_ns)]
    pub reorder_window: i64,
    /// Measure time from the --calibration session's start (its first log
    /// time), as a replay of that session does: the node then states
    /// exactly what an in-process replay of it states. By default the
    /// first stamp's second is the origin.
    #[arg(long, conflicts_with = "session_time")]
    pub session_epoch: bool,
    /// Write the counters and latencies as JSON to this file on exit (`-`:
    /// standard output).
    #[arg(long, value_name = "FILE|-")]
    pub json: Option<PathBuf>,
}

pub fn run_cli(args: Args) -> anyhow::Result<crate::cli::Exit> {
    crate::cli::paths::regular_input("--calibration", &args.calibration)?;
    let mut paths = crate::cli::paths::Paths::new()
        .input("--calibration", &args.calibration)
        .output("--json", args.json.as_deref());
    paths = args.tracker.inputs(paths);
    paths.check()?;
    let tracker = Tracker::of(&args)?;
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone())?;
    }
    let report = if args.ros2 {
        serve_ros2(&args, tracker, &stop)?
    } else {
        serve_udp(&args, tracker, &stop)?
    };
    if let Some(p) = &args.json {
        crate::cli::json::write(p, &report)?;
    }
    if !crate::cli::json::is_stdout(args.json.as_deref()) {
        println!("{}", serde_json::to_string_pretty(&report)?);
    }
    Ok(crate::cli::Exit::Success)
}

/// The service's tracker, as the flags name it, for the --calibration
/// session's cameras.
struct Tracker {
    opts: crate::replay::ReplayOptions,
    driver: Driver<dyn ballrig_estimator::tracker::Tracker + Send>,
    clock: Arc<dyn Clock>,
    ids: Vec<u8>,
    /// Subtracted from each stamp (`None`: the first stamp's second).
    epoch: Option<i64>,
}

impl Tracker {
    fn of(args: &Args) -> anyhow::Result<Self> {
        let cams = read_cameras(&args.calibration)?;
        let opts = crate::replay::ReplayOptions {
            estimator: args.tracker.estimator,
            fg: {
                let meta = crate::session::SessionReader::open(&args.calibration)?
                    .metadata
                    .clone();
                let mut fg = ballrig_estimator::fg::FgConfig::default();
                fg.model = args
                    .tracker
                    .ball
                    .model(&args.calibration, &meta, fg.model)?;
                fg
            },
            spin_prior: args.tracker.spin_prior,
            tcn_model: args.tracker.tcn_model.clone(),
            ..crate::replay::ReplayOptions::new(&args.calibration)
        };
        let clock: Arc<dyn Clock> = Arc::new(SystemMonotonic);
        let mut driver = Driver::new(
            make_tracker(args.tracker.estimator, &cams, opts.fg, opts.baseline),
            SpinPriors::new(args.tracker.spin_prior, Default::default()),
            clock.clone(),
        );
        if args.tracker.spin_prior == SpinPriorMode::Tcn {
            driver = driver.with_tcn(crate::replay::load_tcn(args.tracker.tcn_model.as_deref())?);
        }
        let epoch = if args.session_time {
            Some(0)
        } else if args.session_epoch {
            Some(crate::truth::SessionTruth::read(&args.calibration)?.epoch_ns)
        } else {
            None
        };
        Ok(Self {
            opts,
            driver,
            clock,
            ids: cams.iter().map(|c| c.id).collect(),
            epoch,
        })
    }
}

fn pct(l: &ballrig_timing::histogram::Latency) -> Option<crate::results::Pct> {
    l.percentiles().map(crate::results::Pct::from)
}

/// As a ROS 2 node until stopped; its report.
fn serve_ros2(
    args: &Args,
    t: Tracker,
    stop: &Arc<AtomicBool>,
) -> anyhow::Result<serde_json::Value> {
    let domain = crate::cli::ros2::domain(args.domain)?;
    let node = crate::ros2::Node::new(domain)?;
    let mut service = Service::new(t.driver, t.clock, &t.ids, Predictions::None, t.epoch);
    service.shed_after_ns = (args.shed_after > 0).then_some(args.shed_after);
    let mut tally = Tally::default();
    // Its readers and writer exist before it says so.
    let window = std::time::Duration::from_nanos(args.reorder_window as u64);
    println!(
        "ros2 node on domain {domain}: cameras {:?}, answers on {}",
        t.ids, args.prediction_topic
    );
    use std::io::Write;
    std::io::stdout().flush()?;
    let counts = crate::ros2::serve::run(
        &node,
        &mut service,
        &t.ids,
        &args.prediction_topic,
        window,
        stop,
        |e| tally.on_event(e),
    )?;
    Ok(serde_json::json!({
        "estimator": args.tracker.estimator.name(),
        "spin_prior": args.tracker.spin_prior.name(),
        "ros2": { "domain": domain, "prediction_topic": args.prediction_topic, "node": counts },
        "counters": service.counters,
        "detections": tally.counts,
        "latency_us": { "compute": pct(&service.timing.compute) },
        "max_rss_kb": max_rss_kb(),
    }))
}

/// On the UDP contract until stopped; its report.
fn serve_udp(args: &Args, t: Tracker, stop: &Arc<AtomicBool>) -> anyhow::Result<serde_json::Value> {
    let socket =
        UdpSocket::bind(args.listen).map_err(|e| anyhow::anyhow!("{}: {e}", args.listen))?;
    let predictions = match (args.predictions_to, args.reply) {
        (Some(to), _) => Predictions::To(UdpSocket::bind("0.0.0.0:0")?, to),
        (None, true) => Predictions::ToSender(socket.try_clone()?),
        (None, false) => Predictions::None,
    };
    crate::udp::set_recv_buffer(&socket, args.recv_buffer as usize);
    let mut service = Service::new(t.driver, t.clock, &t.ids, predictions, t.epoch);
    service.shed_after_ns = (args.shed_after > 0).then_some(args.shed_after);
    println!("listening on {}", socket.local_addr()?);
    use std::io::Write;
    std::io::stdout().flush()?;
    let never = AtomicBool::new(false);
    let mut tally = Tally::default();
    run(&socket, &mut service, stop, &never, |e| tally.on_event(&e))?;
    service.counters.kernel_drops = crate::udp::kernel_drops(&socket);
    Ok(serde_json::json!({
        "estimator": args.tracker.estimator.name(),
        "spin_prior": args.tracker.spin_prior.name(),
        "tcn": crate::replay::tcn_block(&tally, &t.opts),
        "recv_buffer_bytes": crate::udp::recv_buffer(&socket),
        "counters": service.counters,
        "detections": tally.counts,
        "latency_us": { "compute": pct(&service.timing.compute), "end_to_end": pct(&service.timing.end_to_end) },
        "deadline_misses": service.timing.deadline_misses,
        "max_rss_kb": max_rss_kb(),
    }))
}

/// Peak resident memory of this process, kB (VmHWM).
fn max_rss_kb() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    s.lines()
        .find(|l| l.starts_with("VmHWM:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}
