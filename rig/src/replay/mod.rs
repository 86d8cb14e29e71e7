//! The replay rig: session -> schedule (send times, injected network) ->
//! engine (tracker, scoring) -> results. `--fast` runs it as fast as
//! possible, deterministically; real time paces it against the clock.

pub mod engine;
pub mod estimates;
pub mod export;
pub mod network;
pub mod realtime;
pub mod schedule;

use crate::results::{LandingBlock, LatencyBlock, Results};
use crate::scoring::landing_rmse;
use crate::session::SessionReader;
use crate::truth::SessionTruth;
use ballrig_estimator::camera::Camera;
use ballrig_estimator::fg::{FgConfig, FgTracker};
use ballrig_estimator::tcn::SpinTcn;
use ballrig_estimator::tracker::{Estimate, Tracker};
use ballrig_timing::histogram::Latency;
use engine::{Engine, SpinPriorMode};
use network::NetworkOptions;
use schedule::{Delivery, Schedule};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Which tracker.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EstimatorKind {
    Fg,
    Ekf,
    Aekf,
}

impl EstimatorKind {
    pub fn name(self) -> &'static str {
        match self {
            EstimatorKind::Fg => "fg",
            EstimatorKind::Ekf => "ekf",
            EstimatorKind::Aekf => "aekf",
        }
    }
}

#[derive(Clone, Debug)]
pub struct ReplayOptions {
    pub session: PathBuf,
    pub estimator: EstimatorKind,
    pub spin_prior: SpinPriorMode,
    pub network: NetworkOptions,
    pub fg: FgConfig,
    /// The EKF's and AEKF's configuration (measurement mode, pairing).
    pub baseline: ballrig_estimator::baseline::filter::FilterConfig,
    /// Cameras whose detections are dropped before the tracker.
    pub exclude_cameras: Vec<u8>,
    /// The TCN for `--spin-prior tcn`; `None` is the model built in.
    pub tcn_model: Option<PathBuf>,
}

impl ReplayOptions {
    /// The factor graph, no spin prior, the default network.
    pub fn new(session: &Path) -> Self {
        Self {
            session: session.to_owned(),
            estimator: EstimatorKind::Fg,
            spin_prior: SpinPriorMode::None,
            network: Default::default(),
            fg: Default::default(),
            baseline: Default::default(),
            exclude_cameras: Vec::new(),
            tcn_model: None,
        }
    }
}

/// Builds the tracker for a session's cameras.
pub fn make_tracker(
    kind: EstimatorKind,
    cams: &[Camera],
    opts: &ReplayOptions,
) -> anyhow::Result<Box<dyn Tracker + Send>> {
    use ballrig_estimator::baseline;
    Ok(match kind {
        EstimatorKind::Fg => Box::new(FgTracker::new(cams, opts.fg)),
        EstimatorKind::Ekf => Box::new(baseline::ekf(cams, opts.baseline)),
        EstimatorKind::Aekf => Box::new(baseline::aekf(cams, opts.baseline)),
    })
}

/// Reads the calibration at the head of a session (everything before the
/// first detection).
pub fn read_cameras(path: &Path) -> anyhow::Result<Vec<Camera>> {
    let mut r = SessionReader::open(path)?;
    while let Some(rec) = r.next() {
        if matches!(rec.payload, crate::session::Payload::Detection { .. }) {
            break;
        }
    }
    let cams: Vec<Camera> = r.cameras().into_values().collect();
    if cams.is_empty() {
        anyhow::bail!(
            "{}: no camera has a calibration (camera_info and /tf_static): nothing to replay",
            path.display()
        );
    }
    Ok(cams)
}

/// One processed detection, for consumers (estimates MCAP, plots).
pub struct Event {
    pub delivery: Delivery,
    pub outcome: Option<ballrig_estimator::tracker::Outcome>,
    pub estimate: Option<Estimate>,
    pub compute_ns: i64,
}

/// Replays as fast as possible. `on_event` sees every processed delivery.
pub fn run_fast(opts: &ReplayOptions, on_event: impl FnMut(&Event)) -> anyhow::Result<Results> {
    let cams = read_cameras(&opts.session)?;
    let tracker = make_tracker(opts.estimator, &cams, opts)?;
    run_fast_with(opts, tracker, on_event).map(|(r, _)| r)
}

/// The factor graph's tracks over a whole session (every state, as the
/// incremental smoother left it), from a fast replay.
pub fn collect_tracks(
    opts: &ReplayOptions,
) -> anyhow::Result<(
    Results,
    Vec<ballrig_estimator::fg::TrackRecord>,
    Vec<Camera>,
)> {
    let (truth, kind) = truth_for(opts)?;
    collect_tracks_with(opts, truth, kind)
}

/// The truth to score against: the session's, or, when it has no bounce
/// truth (a field recording), hindsight truth: each flight the factor
/// graph tracked, smoothed in batch, its bounces taken as the truth.
pub fn truth_for(opts: &ReplayOptions) -> anyhow::Result<(SessionTruth, &'static str)> {
    let truth = SessionTruth::read(&opts.session)?;
    if truth.has_bounces() {
        return Ok((truth, "session"));
    }
    let fg_opts = ReplayOptions {
        estimator: EstimatorKind::Fg,
        ..opts.clone()
    };
    let (_, tracks, cams) = collect_tracks_with(&fg_opts, truth.clone(), "session")?;
    Ok((hindsight(&truth, &tracks, &cams, &opts.fg), "hindsight"))
}

fn hindsight(
    base: &SessionTruth,
    tracks: &[ballrig_estimator::fg::TrackRecord],
    cams: &[Camera],
    fg: &FgConfig,
) -> SessionTruth {
    use ballrig_estimator::fg::batch::{self, BatchConfig};
    use ballrig_estimator::fg::factors::bounce::time_to_contact;
    let all = ballrig_estimator::camera::by_id(cams);
    let mut t = SessionTruth {
        epoch_ns: base.epoch_ns,
        ..Default::default()
    };
    let params = fg.model.params;
    for tr in tracks.iter().filter(|tr| tr.nodes.len() >= 200) {
        let Ok(b) = batch::solve(
            &tr.nodes,
            tr.spins,
            &all,
            &fg.model,
            tr.spin_mean,
            tr.spin_sigma,
            &BatchConfig::default(),
        ) else {
            continue;
        };
        let mut bounces = [None; 2];
        for w in b.nodes.windows(2) {
            if w[1].seg > w[0].seg && (w[0].seg as usize) < 2 {
                let tau = time_to_contact(&w[0].l(), &w[0].v(), w[1].t - w[0].t, &params);
                let mut p = w[0].l() + w[0].v() * tau;
                p.z = params.contact_z();
                bounces[w[0].seg as usize] = Some(p);
            }
        }
        if bounces[0].is_none() {
            continue;
        }
        let id = t.shots.len() as u32;
        let ns = |s: f64| base.epoch_ns + (s * 1e9).round() as i64;
        t.shots.insert(
            id,
            crate::truth::ShotTruth {
                id,
                contact_ns: ns(b.nodes[0].t),
                hitter: "hindsight".into(),
                spin: Some(b.spins[0]),
                bounces,
                end_ns: Some(ns(b.nodes[b.nodes.len() - 1].t)),
                path: Vec::new(),
            },
        );
        t.order.push(id);
    }
    t
}

/// [`collect_tracks`] scored against the given truth.
fn collect_tracks_with(
    opts: &ReplayOptions,
    truth: SessionTruth,
    truth_kind: &str,
) -> anyhow::Result<(
    Results,
    Vec<ballrig_estimator::fg::TrackRecord>,
    Vec<Camera>,
)> {
    let cams = read_cameras(&opts.session)?;
    let fg = FgConfig {
        record_history: true,
        ..opts.fg
    };
    let tracker: Box<dyn Tracker + Send> = Box::new(FgTracker::new(&cams, fg));
    let (r, mut t) = run_fast_inner(opts, tracker, truth, truth_kind, |_| {})?;
    t.reset();
    let fg = t
        .as_any_mut()
        .downcast_mut::<FgTracker>()
        .expect("an FgTracker");
    Ok((r, std::mem::take(&mut fg.finished), cams))
}

/// [`run_fast`] with a given tracker, which is handed back.
pub fn run_fast_with(
    opts: &ReplayOptions,
    tracker: Box<dyn Tracker + Send>,
    on_event: impl FnMut(&Event),
) -> anyhow::Result<(Results, Box<dyn Tracker + Send>)> {
    let (truth, kind) = truth_for(opts)?;
    run_fast_inner(opts, tracker, truth, kind, on_event)
}

fn run_fast_inner(
    opts: &ReplayOptions,
    tracker: Box<dyn Tracker + Send>,
    truth: SessionTruth,
    truth_kind: &str,
    mut on_event: impl FnMut(&Event),
) -> anyhow::Result<(Results, Box<dyn Tracker + Send>)> {
    let mut engine = engine_for(opts, tracker, truth.clone())?;
    let reader = SessionReader::open(&opts.session)?;
    let schedule = Schedule::new(reader, truth.epoch_ns, opts.network);
    let mut compute = Latency::new();
    let mut work = Latency::new();
    let started = Instant::now();
    let mut last_arrival = 0i64;
    let schedule = pipelined(schedule, |d| {
        let t0 = Instant::now();
        let p = engine.handle(d);
        let dt = t0.elapsed().as_nanos() as i64;
        // Deferred work runs after the statement, outside its compute time.
        engine.idle();
        last_arrival = d.arrival_ns;
        if p.outcome.is_some() {
            compute.record(dt);
            work.record(t0.elapsed().as_nanos() as i64);
        }
        on_event(&Event {
            delivery: *d,
            outcome: p.outcome,
            estimate: p.estimate,
            compute_ns: dt,
        });
    });
    engine.finish();
    let wall = started.elapsed().as_secs_f64();
    let mut r = results(opts, &engine, "fast", &schedule);
    r.latency_us = LatencyBlock {
        compute: compute.percentiles().map(Into::into),
        end_to_end: None,
        pacing_error: None,
    };
    r.work_us = work.percentiles().map(Into::into);
    if let Some(c) = crate::results::cdf(&compute) {
        r.latency_cdf_us.insert("compute".into(), c);
    }
    r.wall_s = wall;
    r.speed_x = (last_arrival as f64 * 1e-9) / wall.max(1e-9);
    r.truth = truth_kind.into();
    Ok((r, engine.tracker))
}

/// Deliveries handed over in batches of this many: one channel operation
/// per batch, not per delivery.
const BATCH: usize = 256;

/// Runs `each` on every delivery of `schedule`, in order, while a second
/// thread reads, decodes and schedules ahead (a fast replay is bound by the
/// tracker, and the session's decoding is a tenth of its work): the order
/// and the deliveries are those of `schedule.next()`, so the estimates are.
/// Batches go back to the reader to be refilled, so after the first few
/// nothing is allocated. Returns the schedule for its counts.
fn pipelined(mut schedule: Schedule, mut each: impl FnMut(&Delivery)) -> Schedule {
    use std::sync::mpsc::{channel, sync_channel};
    let (full_tx, full_rx) = sync_channel::<Vec<Delivery>>(4);
    let (empty_tx, empty_rx) = channel::<Vec<Delivery>>();
    std::thread::scope(|s| {
        let reader = s.spawn(move || {
            loop {
                let mut batch = empty_rx
                    .try_recv()
                    .unwrap_or_else(|_| Vec::with_capacity(BATCH));
                batch.clear();
                batch.extend(std::iter::from_fn(|| schedule.next()).take(BATCH));
                let last = batch.len() < BATCH;
                // The consumer only hangs up by panicking: stop reading.
                if full_tx.send(batch).is_err() || last {
                    break;
                }
            }
            schedule
        });
        for batch in full_rx.iter() {
            batch.iter().for_each(&mut each);
            // The reader has stopped when this fails: nothing to refill.
            let _ = empty_tx.send(batch);
        }
        reader.join().expect("the session reader thread panicked")
    })
}

/// How deliveries reach the tracker in a real-time replay.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Transport {
    /// A delay queue between the two cores.
    Inproc,
    /// Real datagrams over loopback to the field service.
    Udp,
}

/// Replays at true wall-clock timing (scaled by `rt.rate`).
pub fn run_realtime(
    opts: &ReplayOptions,
    rt: &realtime::RealtimeOptions,
    transport: Transport,
    on_event: impl FnMut(&Event),
    on_progress: impl FnMut(i64),
) -> anyhow::Result<(Results, realtime::Measured)> {
    let (truth, truth_kind) = truth_for(opts)?;
    let cams = read_cameras(&opts.session)?;
    let tracker = make_tracker(opts.estimator, &cams, opts)?;
    let engine = engine_for(opts, tracker, truth.clone())?;
    let schedule = Schedule::new(
        SessionReader::open(&opts.session)?,
        truth.epoch_ns,
        opts.network,
    );
    let n = &opts.network;
    let max_delay = n.latency_ns + n.reorder_delay_ns + 8 * n.jitter_ns + 1_000_000;
    let started = Instant::now();
    let steal0 = ballrig_timing::pinning::steal_ms();
    let (mut engine, schedule, m, serve) = match transport {
        Transport::Inproc => {
            let (e, s, m) = realtime::run(schedule, engine, max_delay, rt, on_event, on_progress);
            (e, s, m, None)
        }
        Transport::Udp => {
            let (e, s, m, c) = realtime::run_udp(
                schedule,
                engine,
                cams.iter().map(|c| c.id).collect(),
                rt,
                on_event,
                on_progress,
            )?;
            (e, s, m, Some(c))
        }
    };
    engine.finish();
    let mut r = results(opts, &engine, "realtime", &schedule);
    r.serve = serve;
    r.steal_ms = steal0
        .zip(ballrig_timing::pinning::steal_ms())
        .map(|(a, b)| b - a);
    r.latency_us = LatencyBlock {
        compute: m.compute.percentiles().map(Into::into),
        end_to_end: m.end_to_end.percentiles().map(Into::into),
        pacing_error: m.pacing.percentiles().map(Into::into),
    };
    r.work_us = m.work.percentiles().map(Into::into);
    r.deadline_misses = m.deadline_misses;
    r.queue_depth_max = Some(m.queue_depth_max);
    r.out_of_order = Some(m.out_of_order);
    for (name, h) in [
        ("compute", &m.compute),
        ("end_to_end", &m.end_to_end),
        ("pacing_error", &m.pacing),
    ] {
        if let Some(c) = crate::results::cdf(h) {
            r.latency_cdf_us.insert(name.into(), c);
        }
    }
    r.complete = !m.interrupted;
    r.truth = truth_kind.into();
    r.wall_s = started.elapsed().as_secs_f64();
    r.speed_x = rt.rate;
    Ok((r, m))
}

fn results(opts: &ReplayOptions, engine: &Engine, mode: &str, schedule: &Schedule) -> Results {
    let mut counts = engine.counts;
    counts.lost_in_network = schedule.counts.lost;
    let landing = landing_rmse(&engine.scores);
    let (camera_residuals_px, suspect_cameras) =
        crate::results::camera_health(engine.tracker.camera_residuals(), &engine.per_camera, 5.0);
    Results {
        ballrig_results: 1,
        session: opts.session.display().to_string(),
        estimator: opts.estimator.name().into(),
        spin_prior: opts.spin_prior.name().into(),
        mode: mode.into(),
        shots: engine.scores.iter().filter(|s| s.has_truth).count() as u64,
        detections: counts,
        latency_us: LatencyBlock {
            compute: None,
            end_to_end: None,
            pacing_error: None,
        },
        work_us: None,
        deadline_misses: 0,
        landing_rmse_m: LandingBlock::from(&landing),
        spin_prior_rmse_hz: engine.spin_prior_rmse_hz(),
        truth: "session".into(),
        complete: true,
        track_resets: engine.resets.clone(),
        session_problems: schedule
            .reader()
            .problems
            .counts
            .iter()
            .map(|(k, v)| (format!("{k:?}"), *v))
            .collect(),
        wall_s: 0.0,
        speed_x: 0.0,
        serve: None,
        steal_ms: None,
        queue_depth_max: None,
        out_of_order: None,
        camera_residuals_px,
        suspect_cameras,
        excluded: engine.excluded,
        shots_detail: engine
            .scores
            .iter()
            .filter(|s| s.has_truth)
            .map(|s| s.detail.clone())
            .collect(),
        latency_cdf_us: Default::default(),
        incomplete: None,
        tcn: tcn_block(engine, opts),
    }
}

/// The committed TCN, built into the binary so `--spin-prior tcn` works
/// anywhere.
const BUILTIN_TCN: &[u8] = include_bytes!("../../../fixtures/models/spin_tcn.onnx");
const BUILTIN_TCN_META: &str = include_str!("../../../fixtures/models/spin_tcn.json");

/// The TCN at `path`, or the built-in one (loaded and optimised once per
/// process).
pub fn load_tcn(path: Option<&Path>) -> anyhow::Result<std::sync::Arc<SpinTcn>> {
    static BUILTIN: std::sync::OnceLock<std::sync::Arc<SpinTcn>> = std::sync::OnceLock::new();
    match path {
        Some(p) => Ok(std::sync::Arc::new(SpinTcn::load(p)?)),
        None => {
            if let Some(m) = BUILTIN.get() {
                return Ok(m.clone());
            }
            let m = std::sync::Arc::new(SpinTcn::from_bytes(
                BUILTIN_TCN,
                BUILTIN_TCN_META,
                Path::new("fixtures/models/spin_tcn.onnx"),
            )?);
            Ok(BUILTIN.get_or_init(|| m).clone())
        }
    }
}

/// The engine a replay drives: its tracker, truth, exclusions and, for
/// `--spin-prior tcn`, the network.
pub fn engine_for(
    opts: &ReplayOptions,
    tracker: Box<dyn Tracker + Send>,
    truth: SessionTruth,
) -> anyhow::Result<Engine> {
    let mut e = Engine::new(tracker, truth, opts.spin_prior);
    e.exclude(&opts.exclude_cameras);
    if opts.spin_prior == SpinPriorMode::Tcn {
        e = e.with_tcn(load_tcn(opts.tcn_model.as_deref())?);
    }
    Ok(e)
}

/// What the TCN did in a run with `--spin-prior tcn`: the model, the shots
/// it gave a prior to and those it could not, its time per shot.
pub fn tcn_block(engine: &Engine, opts: &ReplayOptions) -> Option<crate::results::TcnBlock> {
    (opts.spin_prior == SpinPriorMode::Tcn).then(|| {
        let mut ns = engine.tcn_ns.clone();
        ns.sort_unstable();
        crate::results::TcnBlock {
            model: opts
                .tcn_model
                .as_ref()
                .map(|p| p.display().to_string())
                .unwrap_or_else(|| "built-in fixtures/models/spin_tcn.onnx".into()),
            priors: (ns.len() - engine.tcn_failures.len()) as u64,
            failures: engine.tcn_failures.clone(),
            inference_us_p50: ns.get(ns.len() / 2).map(|v| *v as f64 / 1e3),
            inference_us_max: ns.last().map(|v| *v as f64 / 1e3),
            pose_frames: engine.pose_frames,
        }
    })
}
