//! `ballrig replay`: drive a tracker with a recorded session.

use crate::drive::{Consumer, SpinPriorMode};
use crate::replay::network::NetworkOptions;
use crate::replay::realtime::RealtimeOptions;
use crate::replay::{
    machine_clock, run_realtime_prepared, EstimatorKind, Prepared, ReplayOptions, Transport,
};
use crate::results::{Mode, Results};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Session (MCAP); the committed default fixture when omitted.
    pub session: Option<PathBuf>,
    #[command(flatten)]
    pub tracker: crate::cli::tracker::TrackerArgs,
    /// The truth scored against: `auto` is the session's own (its /truth,
    /// or the reference it carries), else bounces observed from the
    /// detections alone; `hindsight` is the factor graph's smoother.
    #[arg(long, value_enum, default_value_t = crate::results::TruthChoice::Auto)]
    pub truth: crate::results::TruthChoice,
    /// As fast as possible, deterministic.
    #[arg(long)]
    pub fast: bool,
    /// Real-time replay speed (2 = twice as fast as recorded).
    #[arg(long, default_value_t = 1.0, value_parser = crate::cli::values::speed)]
    pub rate: f64,
    /// Cores for the replayer and the tracker, as A,B.
    #[arg(long, default_value = "0,1", value_parser = parse_cores)]
    pub cores: (usize, usize),
    /// Deadline of a prediction after its detection was sent (a miss is
    /// counted beyond it).
    #[arg(long, default_value = "5ms", value_parser = parse_duration_ns)]
    pub budget: i64,
    /// What the EKF and AEKF are updated with: triangulated pairs of
    /// detections (as published) or each pixel.
    #[arg(long, default_value = "pairs", value_parser = measurement())]
    pub baseline_measurement: ballrig_estimator::baseline::filter::Measurement,
    /// Two detections of different cameras pair within this window.
    #[arg(long, default_value = "4ms", value_parser = parse_duration_ns)]
    pub pairing_window: i64,
    /// How detections reach the tracker in real time.
    #[arg(long, value_enum, default_value_t = Transport::Inproc)]
    pub transport: Transport,
    /// With `--transport udp`: send to this external `ballrig serve` (for
    /// instance in a network namespace behind `tc netem`, see
    /// scripts/netns-serve.sh) instead of the built-in service; the tracker's
    /// figures are then in that service's report.
    #[arg(long)]
    pub serve_addr: Option<std::net::SocketAddr>,
    /// A tracker under test outside the rig (docs/protocol.md): a real-time
    /// replay sends it the datagrams from one socket and scores the
    /// predictions it sends back there.
    #[arg(long, conflicts_with_all = ["fast", "serve_addr"])]
    pub dut: Option<std::net::SocketAddr>,
    /// A tracker under test that is a ROS 2 node: the session's topics
    /// published on DDS (ROS 2's names and types, each with the QoS the
    /// session records), its `LandingAnswer`s read from
    /// --prediction-topic and scored as --dut's predictions are
    /// (docs/protocol.md, "ROS 2"). No ROS install is needed.
    #[arg(long, conflicts_with_all = ["fast", "serve_addr", "dut"])]
    pub dut_ros2: bool,
    #[command(flatten)]
    pub ros2: crate::cli::ros2::Ros2Args,
    /// With --dut: start the tracker with this shell command first, wait
    /// for a line on its standard output, stop it (SIGTERM, then SIGKILL
    /// after 2 s) after the run; its standard error is kept beside the
    /// results JSON (FILE.dut-stderr.log).
    #[arg(long)]
    pub dut_cmd: Option<String>,
    /// Fault injection: stall the tracker, e.g. `5s:50ms` stops it for 50 ms
    /// at 5 s of session time (inproc).
    #[arg(long, value_parser = parse_stall)]
    pub inject_stall: Option<(i64, i64)>,
    /// Leave a camera's detections out (repeatable), e.g. one whose
    /// calibration the summary names as suspect.
    #[arg(long)]
    pub exclude_camera: Vec<u8>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Write the results JSON to this file (results-format.md; `-`: to
    /// standard output, instead of the summary).
    #[arg(long, value_name = "FILE|-")]
    pub json: Option<PathBuf>,
    /// Injected one-way network latency (e.g. 1ms, 500us).
    #[arg(long, default_value = "1ms", value_parser = parse_duration_ns)]
    pub latency: i64,
    /// Injected jitter (std of a normal), e.g. 100us.
    #[arg(long, default_value = "0", value_parser = parse_duration_ns)]
    pub jitter: i64,
    /// Fraction of datagrams lost.
    #[arg(long, default_value_t = 0.0, value_parser = crate::cli::values::fraction)]
    pub loss: f64,
    /// Fraction of datagrams held back by `--reorder-delay` (reordered).
    #[arg(long, default_value_t = 0.0, value_parser = crate::cli::values::fraction)]
    pub reorder: f64,
    /// How long a reordered datagram is held back.
    #[arg(long, default_value = "5ms", value_parser = parse_duration_ns)]
    pub reorder_delay: i64,
    /// Fraction of datagrams duplicated.
    #[arg(long, default_value_t = 0.0, value_parser = crate::cli::values::fraction)]
    pub duplicate: f64,
    /// Seed of the injected network.
    #[arg(long, default_value_t = 1)]
    pub net_seed: u64,
    /// Write the estimates (state, landing statement, Foxglove markers) to
    /// this MCAP file.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write one JSON line per detection: outcome, compute time, estimate.
    #[arg(long)]
    pub trace: Option<PathBuf>,
    /// Write every track's states and their batch smoothing (JSON), with the
    /// model and cameras, for cross-checks.
    #[arg(long)]
    pub export_tracks: Option<PathBuf>,
    /// With --export-tracks, also solve each track in batch with the camera
    /// poses as variables, priors ROTATION_RAD,CENTER_M on the calibration
    /// (e.g. 0.001,0.005).
    #[arg(long, value_name = "ROTATION_RAD,CENTER_M", value_parser = parse_pose_priors)]
    pub batch_poses: Option<ballrig_estimator::fg::poses::PosePriors>,
}

fn parse_pose_priors(s: &str) -> Result<ballrig_estimator::fg::poses::PosePriors, String> {
    let (r, c) = s
        .split_once(',')
        .ok_or_else(|| format!("{s:?}: expected ROTATION_RAD,CENTER_M"))?;
    let num = |x: &str| {
        x.trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite() && *v > 0.0)
            .ok_or_else(|| format!("{x:?}: expected a positive number"))
    };
    Ok(ballrig_estimator::fg::poses::PosePriors {
        rotation_rad: num(r)?,
        center_m: num(c)?,
    })
}

pub use crate::cli::values::duration_ns as parse_duration_ns;

/// The estimator's own `Measurement`, by its names (clap lists them).
fn measurement(
) -> impl clap::builder::TypedValueParser<Value = ballrig_estimator::baseline::filter::Measurement>
{
    use ballrig_estimator::baseline::filter::Measurement;
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(Measurement::ALL.map(|(n, _)| n)).map(|s| {
        s.parse::<Measurement>()
            .expect("one of the possible values")
    })
}

fn parse_stall(s: &str) -> Result<(i64, i64), String> {
    let (a, b) = s
        .split_once(':')
        .ok_or("expected AT:DURATION, e.g. 5s:50ms")?;
    Ok((parse_duration_ns(a)?, parse_duration_ns(b)?))
}

fn parse_cores(s: &str) -> Result<(usize, usize), String> {
    let (a, b) = s.split_once(',').ok_or("expected two cores, e.g. 0,1")?;
    let a: usize = a
        .trim()
        .parse()
        .map_err(|_| format!("`{a}` is not a core number"))?;
    let b: usize = b
        .trim()
        .parse()
        .map_err(|_| format!("`{b}` is not a core number"))?;
    Ok((a, b))
}

/// The committed default fixture, looked for when the replay runs (not
/// where the binary was built): in the current directory, then in the
/// repository the binary sits in (`target/release/ballrig`); an error
/// saying where it looked when neither has it.
pub fn default_session() -> anyhow::Result<PathBuf> {
    let rel = std::path::Path::new("fixtures/default.mcap");
    let mut tried = vec![std::env::current_dir()?.join(rel)];
    if let Ok(exe) = std::env::current_exe() {
        if let Some(repo) = exe
            .parent()
            .and_then(|p| p.parent())
            .and_then(|p| p.parent())
        {
            tried.push(repo.join(rel));
        }
    }
    match tried.iter().find(|p| p.is_file()) {
        Some(p) => Ok(p.clone()),
        None => anyhow::bail!(
            "no SESSION given and no fixtures/default.mcap at {}",
            tried
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(" or ")
        ),
    }
}

/// How often the provisional results are rewritten, ns.
const CHECKPOINT_NS: i64 = ballrig_timing::time::NS_PER_S;

pub fn run(args: Args) -> anyhow::Result<crate::cli::Exit> {
    let session = match &args.session {
        Some(s) => s.clone(),
        None => default_session()?,
    };
    crate::cli::paths::regular_input("SESSION", &session)?;
    let mut paths = crate::cli::paths::Paths::new()
        .input("SESSION", &session)
        .output("--json", args.json.as_deref())
        .output("--out", args.out.as_deref())
        .output("--trace", args.trace.as_deref())
        .output("--export-tracks", args.export_tracks.as_deref());
    paths = args.tracker.inputs(paths);
    paths.check()?;
    // A tracker address that cannot be one, or a port this run's tracker
    // could not own, is refused before anything is started or claimed.
    if let Some(addr) = args.dut {
        crate::replay::dut::check_addr(addr, args.dut_cmd.is_some())?;
    }
    if args.dut_cmd.is_some() && args.dut.is_none() && !args.dut_ros2 {
        anyhow::bail!("--dut-cmd starts a tracker under test: it needs --dut or --dut-ros2");
    }
    if args.dut_ros2 {
        args.ros2.options()?;
    }
    // A real-time run stops cleanly on SIGINT/SIGTERM from its first
    // moment: registered before any output exists, so a signal during the
    // set-up still ends with outputs that are closed and marked.
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    if !args.fast {
        for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            signal_hook::flag::register(sig, stop.clone())?;
        }
    }
    // A bad --ball is refused before the session is read.
    args.tracker.ball.check()?;
    let mut opts = replay_options(&args, session);
    let clock = machine_clock();
    let prepared = Prepared::new(&opts, &clock)?;
    // The ball needs the session's metadata: set once the session is
    // open (what Prepared made does not depend on it).
    opts.fg.model = args
        .tracker
        .ball
        .model(&opts.session, &prepared.metadata, opts.fg.model)?;
    let json_stdout = crate::cli::json::is_stdout(args.json.as_deref());
    let mut outputs = Outputs::create(&args, &opts, &prepared, clock.clone(), json_stdout)?;
    let mut record = |e: &crate::replay::Event| outputs.on_event(e);
    let ran = if args.fast {
        prepared.run_fast(&opts, None, clock.clone(), &mut record)
    } else {
        realtime(&args, &prepared, &opts, stop, json_stdout, &mut record)
    };
    let results = match ran {
        Ok(r) => r,
        Err(e) => {
            // A run that ends in an error has measured nothing to keep.
            outputs.discard();
            return Err(e);
        }
    };
    if let Some(p) = &args.export_tracks {
        crate::replay::export::export_tracks(&prepared, &opts, p, args.batch_poses)?;
    }
    let results = outputs.finish(&args, results)?;
    if json_stdout {
        crate::cli::json::write(std::path::Path::new("-"), &results)?;
    } else {
        print_summary(&results);
    }
    Ok(exit_code(&results, args.serve_addr.is_none()))
}

/// The replay the arguments ask for.
fn replay_options(args: &Args, session: PathBuf) -> ReplayOptions {
    use ballrig_estimator::baseline::filter::FilterConfig;
    ReplayOptions {
        session,
        estimator: args.tracker.estimator,
        spin_prior: args.tracker.spin_prior,
        network: NetworkOptions {
            latency_ns: args.latency,
            jitter_ns: args.jitter,
            loss: args.loss,
            reorder: args.reorder,
            reorder_delay_ns: args.reorder_delay,
            duplicate: args.duplicate,
            seed: args.net_seed,
        },
        fg: Default::default(),
        baseline: FilterConfig {
            measurement: args.baseline_measurement,
            pairing_window: ballrig_timing::time::secs(args.pairing_window),
            ..Default::default()
        },
        exclude_cameras: args.exclude_camera.clone(),
        tcn_model: args.tracker.tcn_model.clone(),
        truth: args.truth,
        recalibration: None,
    }
}

/// The replay's outputs, each a consumer of the event stream: the trace,
/// the estimates MCAP and the provisional results (rewritten once a
/// second with how far the run got).
struct Outputs {
    trace: Option<Vec<serde_json::Value>>,
    /// After a failed write (a full disk) it writes no more: the run goes
    /// on, the results say so.
    estimates: Option<crate::replay::estimates::EstimatesWriter>,
    reserved: Option<crate::results::ReservedResults>,
    session: String,
    opts: (EstimatorKind, SpinPriorMode, Mode),
    received: u64,
    used: u64,
    clock: std::sync::Arc<dyn ballrig_timing::clock::Clock>,
    last_checkpoint: ballrig_timing::time::MonoTime,
}

impl Outputs {
    fn create(
        args: &Args,
        opts: &ReplayOptions,
        prepared: &Prepared,
        clock: std::sync::Arc<dyn ballrig_timing::clock::Clock>,
        json_stdout: bool,
    ) -> anyhow::Result<Self> {
        let estimates = match &args.out {
            Some(p) => {
                let mut meta = std::collections::BTreeMap::new();
                meta.insert("session".into(), opts.session.display().to_string());
                meta.insert("estimator".into(), opts.estimator.name().into());
                meta.insert("spin_prior".into(), opts.spin_prior.name().into());
                meta.insert("bounce".into(), args.tracker.ball.bounce.name().into());
                meta.insert("court".into(), args.tracker.ball.court.name().into());
                Some(crate::replay::estimates::EstimatesWriter::create(
                    p,
                    &prepared.cameras,
                    &prepared.session_truth,
                    opts.fg.model.params,
                    meta,
                )?)
            }
            None => None,
        };
        let mode = if args.fast {
            Mode::Fast
        } else {
            Mode::Realtime
        };
        let session = opts.session.display().to_string();
        let kinds = (opts.estimator, opts.spin_prior, mode);
        // The provisional results are a file's; standard output gets the
        // final JSON only.
        let reserved = match args.json.as_ref().filter(|_| !json_stdout) {
            Some(p) => Some(crate::results::ReservedResults::create(
                p,
                &crate::results::provisional(&session, kinds.0, kinds.1, kinds.2, 0, 0, 0.0),
            )?),
            None => None,
        };
        Ok(Self {
            trace: args.trace.as_ref().map(|_| Vec::new()),
            estimates,
            reserved,
            session,
            opts: kinds,
            received: 0,
            used: 0,
            last_checkpoint: clock.now(),
            clock,
        })
    }

    fn on_event(&mut self, e: &crate::replay::Event) {
        if let Some(o) = e.fed().and_then(|p| p.outcome()) {
            self.received += 1;
            if o == ballrig_estimator::tracker::Outcome::Used {
                self.used += 1;
            }
        }
        if let Some(r) = self.reserved.as_mut() {
            let now = self.clock.now();
            if now - self.last_checkpoint >= CHECKPOINT_NS {
                self.last_checkpoint = now;
                let at = e.delivery().map_or(0.0, |d| d.arrival.secs());
                let (est, spin, mode) = self.opts;
                let v = crate::results::provisional(
                    &self.session,
                    est,
                    spin,
                    mode,
                    self.received,
                    self.used,
                    at,
                );
                // A failed checkpoint costs only that checkpoint: the final
                // write reports its own error.
                r.update(&v).ok();
            }
        }
        if let Some(t) = self.trace.as_mut() {
            if let Some(l) = crate::replay::export::trace_line(e) {
                t.push(l);
            }
        }
        if let Some(w) = self.estimates.as_mut() {
            w.on_event(e);
        }
    }

    /// Removes the claimed results file of a run that failed.
    fn discard(mut self) {
        if let Some(r) = self.reserved.take() {
            r.discard();
        }
    }

    /// Writes the trace, closes the estimates MCAP (after a failed write
    /// it stays in FILE.partial, which reads up to the failure) and the
    /// results file; the results say whether every output is complete.
    fn finish(mut self, args: &Args, mut results: Results) -> anyhow::Result<Results> {
        if let (Some(p), Some(t)) = (&args.trace, &self.trace) {
            crate::replay::export::write_trace(p, t)?;
        }
        let write_error = self
            .estimates
            .take()
            .and_then(|w| w.finish(results.complete).err());
        if let Some(e) = &write_error {
            results.complete = false;
            results.incomplete = Some(format!("estimates MCAP: {e:#}"));
        }
        if let Some(r) = self.reserved.take() {
            r.finish(&results)?;
        }
        if let Some(e) = write_error {
            if crate::cli::json::is_stdout(args.json.as_deref()) {
                crate::cli::json::write(std::path::Path::new("-"), &results)?;
            }
            return Err(e.context("writing the estimates"));
        }
        Ok(results)
    }
}

/// The real-time replay with its progress bar; prints the cores it ran on.
fn realtime(
    args: &Args,
    prepared: &Prepared,
    opts: &ReplayOptions,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    json_stdout: bool,
    record: &mut impl FnMut(&crate::replay::Event),
) -> anyhow::Result<Results> {
    let rt = RealtimeOptions {
        rate: args.rate,
        cores: Some(args.cores),
        budget: ballrig_timing::time::Budget::from_ns(args.budget),
        external: args.serve_addr,
        stall: args
            .inject_stall
            .map(|(at, d)| (ballrig_timing::time::SessionTime(at), d)),
        ..RealtimeOptions::new(stop)
    };
    if args.serve_addr.is_some() && args.transport != Transport::Udp {
        anyhow::bail!("--serve-addr needs --transport udp");
    }
    let span_ns = prepared
        .session_truth
        .shots
        .values()
        .filter_map(|s| s.end)
        .max()
        .map_or(0, |t| t.ns());
    let bar = if args.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        let b = indicatif::ProgressBar::new((span_ns.max(1) / 1_000_000) as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {pos}/{len} ms of session {msg}",
            )
            .expect("template")
            .progress_chars("=> "),
        );
        b
    };
    let ros2 = args.dut_ros2.then(|| args.ros2.options()).transpose()?;
    let under_test = match (args.dut, &ros2) {
        (Some(addr), _) => Some(addr),
        // Over ROS 2 the address is not used.
        (None, Some(_)) => Some(std::net::SocketAddr::from(([127, 0, 0, 1], 0))),
        (None, None) => None,
    };
    let (r, m) = match under_test {
        Some(addr) => {
            let dut = crate::replay::dut::DutOptions {
                ros2: ros2.clone(),
                cmd: args.dut_cmd.clone(),
                stderr: args
                    .json
                    .as_ref()
                    .filter(|_| !json_stdout)
                    .map(|j| j.with_extension("dut-stderr.log")),
                ..crate::replay::dut::DutOptions::new(addr)
            };
            crate::replay::dut::run(prepared, opts, &rt, &dut)?
        }
        None => run_realtime_prepared(prepared, opts, &rt, args.transport, record, |t| {
            bar.set_position((t / 1_000_000).max(0) as u64)
        })?,
    };
    bar.finish_and_clear();
    let core = |c: Option<usize>| {
        c.map(|c| c.to_string())
            .unwrap_or_else(|| "not pinned".into())
    };
    let line = format!(
        "cores: replayer on {} (asked {}{}), tracker on {} (asked {}); max queue depth {}; {} out of order{}",
        core(m.cores_given.0),
        args.cores.0,
        if m.fifo { ", SCHED_FIFO" } else { "" },
        core(m.cores_given.1),
        args.cores.1,
        m.queue_depth_max,
        m.out_of_order,
        if m.interrupted { "; INTERRUPTED" } else { "" }
    );
    // Standard output holds the JSON alone under `--json -`.
    if json_stdout {
        eprintln!("{line}");
    } else {
        println!("{line}");
    }
    Ok(r)
}

/// The README's exit codes for a replay that ran: 1 when it was stopped
/// before the end (a CI timeout's SIGTERM must not pass) or could score
/// nothing (no shot, or no landing statement at any stage: a session
/// without detections, `--loss 1`), 0 otherwise.
///
/// With an external service (`--serve-addr`) the rig scores nothing by
/// design (`scored` false): the service's report has the figures.
pub fn exit_code(r: &Results, scored: bool) -> crate::cli::Exit {
    if !r.complete {
        eprintln!(
            "ballrig replay: the run did not finish ({}); results marked incomplete",
            r.incomplete.as_deref().unwrap_or("interrupted")
        );
        return crate::cli::Exit::Failure;
    }
    let stated = |s: &crate::results::StageBlock| s.mean.iter().any(Option::is_some);
    if scored
        && (r.shots == 0 || !(stated(&r.landing_rmse_m.first) || stated(&r.landing_rmse_m.second)))
    {
        eprintln!(
            "ballrig replay: nothing was scored ({} shots, {} detections received): a failure",
            r.shots, r.detections.received
        );
        if r.truth == crate::results::TruthKind::Observed && !r.unscored.is_empty() {
            eprintln!(
                "  observed truth fixed no bounce ({} landings unscored, the first: {}); \
                 cameras that do not agree cannot triangulate the ball: refine them with \
                 `ballrig calibrate`, or score against the factor graph's own smoother with \
                 `--truth hindsight`",
                r.unscored.len(),
                r.unscored[0].why
            );
        }
        return crate::cli::Exit::Failure;
    }
    crate::cli::Exit::Success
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
        ("work", &r.work_us),
        ("end-to-end", &r.latency_us.end_to_end),
        ("pacing error", &r.latency_us.pacing_error),
    ] {
        match p {
            Some(p) => println!("  {name:<14} {:>9.1} {:>9.1} {:>9.1}", p.p50, p.p99, p.max),
            None => println!("  {name:<14} {:>9} {:>9} {:>9}", "-", "-", "-"),
        }
    }
    println!("deadline misses: {}", r.deadline_misses);
    if !r.camera_residuals_px.is_empty() {
        println!("calibration health   residual px median   p90   detections used");
        for (c, h) in &r.camera_residuals_px {
            let f = |x: Option<f64>| x.map(|x| format!("{x:.2}")).unwrap_or_else(|| "-".into());
            println!(
                "  camera_{c:<3} {:>22} {:>6} {:>11}/{}",
                f(h.median),
                f(h.p90),
                h.used,
                h.received
            );
        }
        if !r.suspect_cameras.is_empty() {
            println!("SUSPECT CALIBRATION: camera {:?} (residuals far above the others'; try --exclude-camera)", r.suspect_cameras);
        }
    }
    if r.excluded > 0 {
        println!("excluded: {} detections", r.excluded);
    }
    if let Some(s) = r.steal_ms {
        println!("hypervisor steal during the run: {s:.0} ms of CPU time");
    }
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
    if let Some(d) = &r.dut {
        println!(
            "tracker under test {} ({}): {} predictions for {} detections, {} never answered, {} stale, {} unknown, {} before the detection they name was sent, malformed {:?}{}{}",
            d.addr,
            match (&d.name, &d.version) {
                (Some(n), Some(v)) => format!("{n} {v}"),
                _ => "no hello".into(),
            },
            d.predictions,
            d.detections_sent,
            d.never_answered,
            d.stale,
            d.unknown_seq,
            d.acausal,
            d.malformed,
            d.ended.as_deref().map(|e| format!("; {e}")).unwrap_or_default(),
            if d.predictions == 0 {
                format!("\nNO VALID PREDICTION from {} in {:.1} s", d.addr, r.wall_s)
            } else {
                String::new()
            }
        );
    }
    for reset in &r.track_resets {
        println!("track reset: {reset}");
    }
}
