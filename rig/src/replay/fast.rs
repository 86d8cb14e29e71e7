//! A fast replay: the session read, decoded and scheduled on one thread
//! while the tracker runs on another, as fast as it goes, deterministically.

use super::consumers::{results, Consumers};
use super::schedule::Schedule;
use super::{machine_clock, Prepared, ReplayOptions};
use crate::drive::{Consumer, Delivery, Driver, Event};
use crate::results::{LatencyBlock, Mode, Results, TruthKind};
use crate::truth::SessionTruth;
use ballrig_estimator::camera::Camera;
use ballrig_estimator::fg::{FgConfig, FgTracker, TrackRecord};
use ballrig_estimator::tracker::Tracker;
use ballrig_timing::clock::Clock;
use ballrig_timing::histogram::Latency;
use ballrig_timing::time::{secs, Budget, SessionTime};
use std::sync::Arc;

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

impl Prepared {
    /// Replays the session as fast as possible into `tracker` (by default
    /// the one `opts` names); `clock` times the compute and the run;
    /// `on_event` sees the driver's event stream.
    pub fn run_fast(
        &self,
        opts: &ReplayOptions,
        tracker: Option<Box<dyn Tracker + Send>>,
        clock: Arc<dyn Clock>,
        on_event: impl FnMut(&super::Event),
    ) -> anyhow::Result<crate::results::Results> {
        let tracker = tracker.unwrap_or_else(|| self.tracker(opts));
        let driver = self.driver(opts, tracker, clock.clone());
        fast_pass(self, opts, driver, &clock, on_event).map(|(r, _)| r)
    }

    /// The factor graph's tracks over the whole session (every state, as
    /// the incremental smoother left it), from a fast replay scored against
    /// (and with spin labels from) `truth`.
    pub fn tracks(
        &self,
        opts: &ReplayOptions,
        truth: &SessionTruth,
        truth_kind: TruthKind,
        clock: &Arc<dyn Clock>,
    ) -> anyhow::Result<(crate::results::Results, Vec<TrackRecord>)> {
        let fg = FgConfig {
            record_history: true,
            ..opts.fg
        };
        let against = Prepared {
            file: self.file.clone(),
            cameras: self.cameras.clone(),
            session_truth: self.session_truth.clone(),
            truth: truth.clone(),
            truth_kind,
            unscored: self.unscored.clone(),
            tcn: self.tcn.clone(),
            metadata: self.metadata.clone(),
        };
        let driver = against.driver(
            opts,
            Box::new(FgTracker::new(&self.cameras, fg)),
            clock.clone(),
        );
        let (r, driver) = fast_pass(&against, opts, driver, clock, |_| {})?;
        let mut fg = driver.into_tracker();
        fg.reset();
        Ok((r, std::mem::take(&mut fg.finished)))
    }
}
