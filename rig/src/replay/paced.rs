//! A real-time replay of the rig's own tracker: the prepared session paced
//! at true wall-clock timing, in process or over UDP to the field service,
//! and scored.

use super::consumers::{results, Consumers};
use super::realtime;
use super::schedule::Schedule;
use super::{Prepared, ReplayOptions};
use crate::drive::{Consumer, Event};
use crate::results::{LatencyBlock, Mode, Results};
use ballrig_timing::time::secs;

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
