//! The replay rig: a prepared session -> schedule (send times, injected
//! network) -> the driver (tracker) -> its event stream -> scoring, counts
//! and the caller's consumers -> results. `--fast` runs it as fast as
//! possible, deterministically; real time paces it against the clock.

pub mod dut;
pub mod estimates;
pub mod export;
pub mod network;
pub mod play;
pub mod prepared;
pub mod realtime;
pub mod ros2;
pub mod schedule;

pub use crate::drive::Event;
pub use prepared::{load_tcn, Prepared};

use crate::drive::timing::Timing;
pub use crate::drive::EstimatorKind;
use crate::drive::{Consumer, Delivery, Driver, SpinPriorMode};
use crate::results::{LandingBlock, LatencyBlock, Mode, Results, TruthKind};
use crate::scoring::{landing_rmse, Scorer};
use crate::tally::Tally;
use ballrig_estimator::camera::Camera;
use ballrig_estimator::fg::FgConfig;
use ballrig_estimator::tracker::Tracker;
use ballrig_timing::clock::{Clock, Monotonic};
use ballrig_timing::histogram::Latency;
use ballrig_timing::time::{secs, Budget, SessionTime};
use network::NetworkOptions;
use schedule::Schedule;
use std::path::{Path, PathBuf};
use std::sync::Arc;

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
    /// The truth scored against.
    pub truth: crate::results::TruthChoice,
    /// The session read as if recalibrated (calibrate's rounds), if set.
    pub recalibration: Option<Arc<crate::session::recalibration::Recalibration>>,
}

impl ReplayOptions {
    /// The factor graph, no spin prior, the default network, the built-in
    /// ball with the default bounce and court.
    pub fn new(session: &Path) -> Self {
        Self::with_ball(
            session,
            crate::ball::DEFAULT_BOUNCE,
            crate::ball::DEFAULT_COURT,
        )
    }

    /// [`Self::new`] with the built-in ball and `bounce`, the court's
    /// constants held (what calibration, labels and fit-ball use: their
    /// figures must not move with what earlier flights taught the graph).
    pub fn with_bounce(session: &Path, bounce: crate::ball::BounceKind) -> Self {
        Self::with_ball(session, bounce, crate::ball::CourtKind::Fixed)
    }

    /// [`Self::new`] with the built-in ball, `bounce` and `court`.
    pub fn with_ball(
        session: &Path,
        bounce: crate::ball::BounceKind,
        court: crate::ball::CourtKind,
    ) -> Self {
        let mut fg = ballrig_estimator::fg::FgConfig::default();
        fg.model = crate::ball::Ball::built_in().model(bounce, court, fg.model);
        Self {
            session: session.to_owned(),
            estimator: EstimatorKind::Fg,
            spin_prior: SpinPriorMode::None,
            network: Default::default(),
            fg,
            baseline: Default::default(),
            exclude_cameras: Vec::new(),
            tcn_model: None,
            truth: Default::default(),
            recalibration: None,
        }
    }
}

/// The machine's monotonic clock, for runs that are not given one.
pub fn machine_clock() -> Arc<dyn Clock> {
    Arc::new(Monotonic::new())
}

/// Replays as fast as possible. `on_event` sees the driver's event stream.
/// ([`Prepared::run_fast`] runs a session prepared once, on a given clock
/// or with a tracker of the caller's.)
pub fn run_fast(opts: &ReplayOptions, on_event: impl FnMut(&Event)) -> anyhow::Result<Results> {
    let clock = machine_clock();
    Prepared::new(opts, &clock)?.run_fast(opts, None, clock, on_event)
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
    let clock = machine_clock();
    let p = Prepared::new(opts, &clock)?;
    let (r, tracks) = p.tracks(opts, &p.truth, p.truth_kind, &clock)?;
    Ok((r, tracks, p.cameras))
}

/// The truth to score against: the session's, or, when it has no bounce
/// truth (a field recording), hindsight truth.
pub fn truth_for(opts: &ReplayOptions) -> anyhow::Result<(crate::truth::SessionTruth, TruthKind)> {
    let p = Prepared::new(opts, &machine_clock())?;
    Ok((p.truth, p.truth_kind))
}

/// Consumers every run has: scoring, counts and timing.
pub(crate) struct Consumers {
    scorer: Scorer,
    tally: Tally,
    timing: Timing,
}

impl Consumers {
    pub(crate) fn new(p: &Prepared, budget: Budget) -> Self {
        Self {
            scorer: Scorer::new(p.truth.clone()),
            tally: Tally::default(),
            timing: Timing::new(budget),
        }
    }
}

impl Consumer for Consumers {
    fn on_event(&mut self, e: &Event) {
        self.tally.on_event(e);
        self.scorer.on_event(e);
        self.timing.on_event(e);
    }
}

/// One fast replay with the given driver, which is handed back.
pub(crate) fn fast_pass<T: Tracker + Send + ?Sized>(
    p: &Prepared,
    opts: &ReplayOptions,
    mut driver: Driver<T>,
    clock: &Arc<dyn Clock>,
    mut on_event: impl FnMut(&Event),
) -> anyhow::Result<(Results, Driver<T>)> {
    let schedule = Schedule::new(p.file.reader()?, p.truth.epoch_ns, opts.network);
    // A fast replay has no deadlines: its statements are untimed.
    let mut run = Consumers::new(p, Budget::DEFAULT);
    let mut work = Latency::new();
    let started = clock.now();
    let mut last_arrival = SessionTime(0);
    let mut emit = |e: Event| {
        run.on_event(&e);
        on_event(&e);
    };
    let schedule = pipelined(schedule, |d| {
        let t0 = clock.now();
        let mut fed = false;
        driver.handle(d, &mut |e| {
            fed |= e.fed().is_some();
            emit(e)
        });
        // Deferred work runs after the statement, outside its compute time.
        driver.idle();
        last_arrival = d.arrival;
        if fed {
            work.record(clock.now() - t0);
        }
    });
    driver.finish(&mut emit);
    let wall = secs(clock.now() - started);
    let mut r = results(opts, &run, Mode::Fast, &schedule, p);
    let compute = &run.timing.compute;
    r.latency_us = LatencyBlock {
        compute: compute.percentiles().map(Into::into),
        end_to_end: None,
        pacing_error: None,
    };
    r.work_us = work.percentiles().map(Into::into);
    if let Some(c) = crate::results::cdf(compute) {
        r.latency_cdf_us.insert("compute".into(), c);
    }
    r.wall_s = wall;
    r.speed_x = last_arrival.secs() / wall.max(1e-9);
    Ok((r, driver))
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
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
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
    let p = Prepared::new(opts, &rt.clock)?;
    run_realtime_prepared(&p, opts, rt, transport, on_event, on_progress)
}

/// [`run_realtime`] of a prepared session.
pub fn run_realtime_prepared(
    p: &Prepared,
    opts: &ReplayOptions,
    rt: &realtime::RealtimeOptions,
    transport: Transport,
    mut on_event: impl FnMut(&Event),
    on_progress: impl FnMut(i64),
) -> anyhow::Result<(Results, realtime::Measured)> {
    let driver = p.driver(opts, p.tracker(opts), rt.clock.clone());
    let schedule = Schedule::new(p.file.reader()?, p.truth.epoch_ns, opts.network);
    let n = &opts.network;
    let max_delay = n.latency_ns + n.reorder_delay_ns + 8 * n.jitter_ns + 1_000_000;
    let started = rt.clock.now();
    let steal0 = ballrig_timing::pinning::steal_ms();
    let mut run = Consumers::new(p, rt.budget);
    let mut consume = |e: &Event| {
        run.on_event(e);
        on_event(e);
    };
    let (mut driver, schedule, m, serve) = match transport {
        Transport::Inproc => {
            let (d, s, m) =
                realtime::run(schedule, driver, max_delay, rt, &mut consume, on_progress);
            (d, s, m, None)
        }
        Transport::Udp => {
            let (d, s, m, c) = realtime::run_udp(
                schedule,
                driver,
                p.cameras.iter().map(|c| c.id).collect(),
                rt,
                &mut consume,
                on_progress,
            )?;
            (d, s, m, Some(c))
        }
    };
    driver.finish(&mut |e| consume(&e));
    let mut r = results(opts, &run, Mode::Realtime, &schedule, p);
    r.serve = serve;
    r.steal_ms = steal0
        .zip(ballrig_timing::pinning::steal_ms())
        .map(|(a, b)| b - a);
    let t = &run.timing;
    r.latency_us = LatencyBlock {
        compute: t.compute.percentiles().map(Into::into),
        end_to_end: t.end_to_end.percentiles().map(Into::into),
        pacing_error: m.pacing.percentiles().map(Into::into),
    };
    r.work_us = m.work.percentiles().map(Into::into);
    r.deadline_misses = t.deadline_misses;
    r.queue_depth_max = Some(m.queue_depth_max);
    r.out_of_order = Some(m.out_of_order);
    for (name, h) in [
        ("compute", &t.compute),
        ("end_to_end", &t.end_to_end),
        ("pacing_error", &m.pacing),
    ] {
        if let Some(c) = crate::results::cdf(h) {
            r.latency_cdf_us.insert(name.into(), c);
        }
    }
    r.complete = !m.interrupted;
    r.wall_s = secs(rt.clock.now() - started);
    r.speed_x = rt.rate;
    Ok((r, m))
}

pub(crate) fn results(
    opts: &ReplayOptions,
    run: &Consumers,
    mode: Mode,
    schedule: &Schedule,
    p: &Prepared,
) -> Results {
    let (tally, scorer) = (&run.tally, &run.scorer);
    let mut counts = tally.counts;
    counts.lost_in_network = schedule.counts.lost;
    let landing = landing_rmse(&scorer.scores);
    let timely = scorer.timeliness();
    let (camera_residuals_px, suspect_cameras) =
        crate::results::camera_health(&tally.camera_residuals, &tally.per_camera, 5.0);
    Results {
        ballrig_results: 1,
        session: opts.session.display().to_string(),
        estimator: opts.estimator,
        spin_prior: opts.spin_prior,
        mode,
        shots: scorer.scored().count() as u64,
        detections: counts,
        latency_us: LatencyBlock {
            compute: None,
            end_to_end: None,
            pacing_error: None,
        },
        work_us: None,
        deadline_misses: 0,
        landing_rmse_m: LandingBlock::from(&landing),
        landing_coverage: Some(timely.coverage),
        first_statement_s: Some(timely.first_statement),
        landing_at_horizon_m: Some(timely.horizons),
        landing_before_bounce_m: Some(timely.curve),
        spin_prior_rmse_hz: scorer.spin_prior_rmse_hz(),
        truth: p.truth_kind,
        unscored: p.unscored.clone(),
        complete: true,
        track_resets: tally.resets.clone(),
        session_problems: schedule.reader().problems.counts.clone(),
        wall_s: 0.0,
        speed_x: 0.0,
        serve: None,
        steal_ms: None,
        queue_depth_max: None,
        out_of_order: None,
        camera_residuals_px,
        suspect_cameras,
        excluded: tally.excluded,
        shots_detail: scorer.scored().map(|s| s.detail.clone()).collect(),
        latency_cdf_us: Default::default(),
        incomplete: None,
        tcn: tcn_block(tally, opts),
        dut: None,
        ball: Some(crate::results::BallBlock {
            learned: tally.court.as_ref().map(crate::results::LearnedBlock::of),
            ..crate::results::BallBlock::of(&opts.fg.model.params)
        }),
    }
}

/// What the TCN did in a run with `--spin-prior tcn`: the model, the shots
/// it gave a prior to and those it could not, its time per shot.
pub fn tcn_block(tally: &Tally, opts: &ReplayOptions) -> Option<crate::results::TcnBlock> {
    (opts.spin_prior == SpinPriorMode::Tcn).then(|| {
        let mut ns = tally.tcn_ns.clone();
        ns.sort_unstable();
        crate::results::TcnBlock {
            model: opts
                .tcn_model
                .as_ref()
                .map(|p| p.display().to_string())
                .unwrap_or_else(|| "built-in fixtures/models/spin_tcn.onnx".into()),
            priors: (ns.len() - tally.tcn_failures.len()) as u64,
            failures: tally.tcn_failures.clone(),
            inference_us_p50: ns.get(ns.len() / 2).map(|v| *v as f64 / 1e3),
            inference_us_max: ns.last().map(|v| *v as f64 / 1e3),
            pose_frames: tally.pose_frames,
        }
    })
}
