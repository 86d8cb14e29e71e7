//! `ballrig play`: the session on DDS at the replayer's timing, nothing
//! scored (`ros2 bag play` with the rig's pacing). The publishing is the
//! tracker under test's (`ros2.rs`), without the injected network.

use super::network::NetworkOptions;
use super::realtime::{RealtimeOptions, Setup};
use super::ros2::{send_dds, Publishing};
use super::schedule::Schedule;
use crate::ros2::node::Writer;
use crate::ros2::Ros2Options;
use crate::session::SessionFile;
use ballrig_timing::histogram::Latency;
use ballrig_timing::time::SessionTime;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

pub struct PlayOptions {
    /// The topics to publish; all but `/truth/*` when `None`.
    pub topics: Option<Vec<String>>,
    /// Session time the playing starts at (what is earlier is skipped, but
    /// the latched calibration is published all the same).
    pub start: SessionTime,
    /// Over again until stopped.
    pub repeat: bool,
    /// Before the clock starts, wait this long for a reader on every
    /// detection topic published (an error naming the topic if none comes).
    pub wait_for_readers: Option<Duration>,
}

/// What was played.
pub struct Played {
    /// "name (reliable, volatile, depth 10)" per topic published.
    pub topics: Vec<String>,
    /// Samples written, per topic, the latched ones included.
    pub written: Vec<(String, u64)>,
    pub write_errors: u64,
    pub loops: u32,
    /// How far each write was from its due time.
    pub pacing: Latency,
    /// The playing's wall time, every loop.
    pub wall_s: f64,
    /// What matching the readers took, when asked to wait.
    pub discovery_s: Option<f64>,
}

/// Plays `file` until its end (every loop's, with `repeat`) or `rt.stop`.
pub fn play(
    file: &SessionFile,
    r: &Ros2Options,
    rt: &RealtimeOptions,
    opts: &PlayOptions,
) -> anyhow::Result<Played> {
    let epoch_ns = crate::truth::SessionTruth::read(file.path())?.epoch_ns;
    let pubs = Publishing::new(file, epoch_ns, r, opts.topics.as_deref())?;
    let mut write_errors = pubs.publish_latched();
    let mut written = vec![0u64; pubs.writers.len()];
    for (t, _) in &pubs.plan.latched {
        written[*t] += pubs.writers[*t].is_some() as u64;
    }
    let discovery_s = match opts.wait_for_readers {
        Some(timeout) => {
            let detections: Vec<&Writer> = pubs
                .plan
                .detection_topics()
                .filter_map(|i| pubs.writers[i].as_ref())
                .collect();
            Some(
                pubs.node
                    .wait_matched(&detections, None, timeout)?
                    .as_secs_f64(),
            )
        }
        None => None,
    };
    // The readers' side of discovery (as before a tracker under test).
    std::thread::sleep(r.settle);
    let mut pacing = Latency::new();
    let mut loops = 0;
    let began = Instant::now();
    loop {
        let none = NetworkOptions {
            latency_ns: 0,
            ..NetworkOptions::default()
        };
        let setup = Setup::new(Schedule::new(file.reader()?, epoch_ns, none), rt);
        let timeline = setup.timeline.starting_at(opts.start);
        let (replayed, counts) = std::thread::scope(|s| {
            let ticking = s.spawn(|| pubs.run_clock(timeline, &setup.done_sending, &rt.stop));
            let out = send_dds(
                setup.reader,
                &pubs,
                timeline,
                opts.start,
                setup.cores.0,
                rt,
                &setup.done_sending,
                false,
            );
            ticking.join().expect("clock thread");
            out
        });
        pacing.merge(&replayed.pacing);
        for (w, n) in written.iter_mut().zip(&counts.written) {
            *w += n;
        }
        write_errors += counts.write_errors;
        loops += 1;
        if !opts.repeat || rt.stop.load(Ordering::Relaxed) {
            break;
        }
    }
    Ok(Played {
        topics: pubs.described(),
        written: pubs
            .plan
            .topics
            .iter()
            .zip(&written)
            .zip(&pubs.writers)
            .filter(|(_, w)| w.is_some())
            .map(|((t, n), _)| (t.name.clone(), *n))
            .collect(),
        write_errors,
        loops,
        pacing,
        wall_s: began.elapsed().as_secs_f64(),
        discovery_s,
    })
}
