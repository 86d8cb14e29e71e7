//! A tracker under test that is a ROS 2 node (`replay --dut-ros2`), and
//! the publishing `ballrig play` shares with it: the session's topics on
//! DDS at their arrival times (the injected network applied at the sender,
//! as over UDP), the node's `LandingAnswer`s read back and matched to the
//! detection their header names, then scored as the UDP contract's
//! predictions are.

use super::dut::{DutOptions, Exchange, Heard, Hearing};
use super::realtime::{Reader, RealtimeOptions, Replayed, SentLog, Setup, Timeline};
use super::{Prepared, ReplayOptions};
use crate::drive::{Delivery, Kind};
use crate::results::Ros2Block;
use crate::ros2::node::Writer;
use crate::ros2::raw::Cdr;
use crate::ros2::{LandingAnswer, Node, Plan, Ros2Options};
use crate::session::cdr::CdrWriter;
use crate::session::msgs::{RosEncode, RosMessage};
use crate::session::qos::{self, Durability, History, Qos, Reliability};
use crate::session::SessionFile;
use ballrig_timing::histogram::Latency;
use ballrig_timing::pacing::{OsSleeper, Pacer};
use ballrig_timing::pinning::{pin_current, set_fifo_priority};
use ballrig_timing::time::{MonoTime, SessionTime};
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The rig's side of the session on DDS.
pub struct Publishing {
    pub node: Node,
    pub plan: Plan,
    /// One per plan topic; `None` where `--topics` left it out.
    pub writers: Vec<Option<Writer>>,
    clock: Option<Writer>,
}

/// The answers' reader: best effort (it matches a reliable or a best-effort
/// writer), deep enough that a burst is not lost while the listener sleeps.
const ANSWERS: Qos = Qos {
    history: History::KeepLast,
    depth: 4096,
    reliability: Reliability::BestEffort,
    durability: Durability::Volatile,
};

/// `/clock`'s period on the wall clock: rosbag2's default 40 Hz would let a
/// sim-time node see time in 25 ms steps.
const CLOCK_PERIOD: Duration = Duration::from_millis(10);

impl Publishing {
    /// The session's topics (those `topics` names, or all) as writers.
    pub fn new(
        file: &SessionFile,
        epoch_ns: i64,
        r: &Ros2Options,
        topics: Option<&[String]>,
    ) -> anyhow::Result<Self> {
        let plan = Plan::read(file, epoch_ns)?;
        if let Some(want) = topics {
            for t in want {
                if !plan.topics.iter().any(|p| &p.name == t) {
                    anyhow::bail!(
                        "--topics {t}: the session publishes no such topic (it has {})",
                        plan.topics
                            .iter()
                            .map(|p| p.name.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    );
                }
            }
        }
        let node = Node::new(r.domain)?;
        let writers = plan
            .topics
            .iter()
            .map(|t| {
                let wanted = topics.is_none_or(|w| w.contains(&t.name));
                wanted
                    .then(|| node.writer(&t.name, &t.ros_type, t.qos))
                    .transpose()
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        let clock = r
            .clock
            .then(|| {
                node.writer(
                    "/clock",
                    "rosgraph_msgs/msg/Clock",
                    Qos {
                        depth: 1,
                        ..qos::DEFAULT
                    },
                )
            })
            .transpose()?;
        Ok(Self {
            node,
            plan,
            writers,
            clock,
        })
    }

    /// The calibration, latched: a node that joins later still gets it.
    pub fn publish_latched(&self) -> u64 {
        let mut errors = 0;
        for (t, m) in &self.plan.latched {
            if let Some(w) = &self.writers[*t] {
                errors += w.dds.write(m.clone(), None).is_err() as u64;
            }
        }
        errors
    }

    /// "name (reliable, volatile, depth 10)" for each topic published.
    pub fn described(&self) -> Vec<String> {
        self.writers
            .iter()
            .flatten()
            .chain(self.clock.as_ref())
            .map(|w| format!("{} ({}, depth {})", w.topic, w.qos.describe(), w.qos.depth))
            .collect()
    }

    /// Publishes `/clock` every [`CLOCK_PERIOD`] until `done`.
    pub(crate) fn run_clock(&self, timeline: Timeline, done: &AtomicBool, stop: &AtomicBool) {
        let Some(w) = &self.clock else { return };
        let clock = ballrig_timing::clock::SystemMonotonic;
        use ballrig_timing::clock::Clock;
        while !done.load(Ordering::Acquire) && !stop.load(Ordering::Relaxed) {
            let ns = timeline.session(clock.now()).stamp(self.plan.epoch_ns);
            let mut c = CdrWriter::new();
            c.i32(ns.div_euclid(ballrig_timing::time::NS_PER_S) as i32);
            c.u32(ns.rem_euclid(ballrig_timing::time::NS_PER_S) as u32);
            let _ = w.dds.write(Cdr::from_payload(&c.finish()), None);
            std::thread::sleep(CLOCK_PERIOD);
        }
    }
}

/// What publishing counted beside the replayer's own figures.
#[derive(Default, Clone)]
pub struct Published {
    /// Samples written, by plan topic.
    pub written: Vec<u64>,
    pub unpublished: u64,
    pub write_errors: u64,
}

/// The replayer on DDS: each delivery's message at its arrival time (the
/// injected delay applied at the sender), from session time `from` on,
/// detections kept with when they entered the network where `keep` (a
/// tracker under test is scored on them).
#[allow(clippy::too_many_arguments)]
pub(crate) fn send_dds(
    mut reader: Reader,
    pubs: &Publishing,
    timeline: Timeline,
    from: SessionTime,
    core: Option<usize>,
    rt: &RealtimeOptions,
    done: &AtomicBool,
    keep: bool,
) -> (Replayed, Published) {
    let given = core.and_then(pin_current);
    let fifo = set_fifo_priority(10);
    let mut sent = SentLog::new(keep);
    let mut pacing = Latency::new();
    let mut counts = Published {
        written: vec![0; pubs.writers.len()],
        ..Published::default()
    };
    let pacer = Pacer::new(&*rt.clock, OsSleeper);
    let stopped = || rt.stop.load(Ordering::Relaxed);
    while let Some(d) = reader.next(&rt.stop) {
        if d.arrival < from {
            continue;
        }
        let due = timeline.at(d.arrival);
        let Some(at) = pacer.wait_until(due, &stopped) else {
            break;
        };
        pacing.record((at - due).abs());
        if matches!(d.kind, Kind::Detection { .. }) {
            sent.push((d, timeline.at(d.send) + (at - due)));
        }
        match pubs.plan.message(&d) {
            Some((t, m)) => {
                if let Some(w) = &pubs.writers[t] {
                    // Stamped as rmw stamps every sample: a node reading
                    // several topics puts them back in the order written.
                    let now = Some(rustdds::Timestamp::now());
                    match w.dds.write(m.clone(), now) {
                        Ok(()) => counts.written[t] += 1,
                        Err(_) => counts.write_errors += 1,
                    }
                }
            }
            None => counts.unpublished += 1,
        }
    }
    done.store(true, Ordering::Release);
    (
        Replayed {
            schedule: reader.finish(),
            pacing,
            core: given,
            backpressure: 0,
            fifo,
            sent: sent.joined(),
        },
        counts,
    )
}

/// What names a detection over ROS 2: its header's frame_id and stamp.
type HeaderKey = (String, i64);

fn key_of(pubs: &Publishing, d: &Delivery) -> Option<HeaderKey> {
    pubs.plan
        .header(d)
        .map(|h| (h.frame_id.clone(), h.stamp_ns))
}

/// The ROS 2 exchange of a tracker under test.
pub(super) fn exchange(
    p: &Prepared,
    opts: &ReplayOptions,
    rt: &RealtimeOptions,
    dut: &DutOptions,
    r: &Ros2Options,
) -> anyhow::Result<Exchange> {
    let t0 = Instant::now();
    let pubs = Publishing::new(&p.file, p.truth.epoch_ns, r, None)?;
    let mut answers = pubs.node.reader(
        &r.prediction_topic,
        <LandingAnswer as RosEncode>::TYPE,
        ANSWERS,
    )?;
    let mut write_errors = pubs.publish_latched();
    let detections: Vec<&Writer> = pubs
        .plan
        .detection_topics()
        .filter_map(|i| pubs.writers[i].as_ref())
        .collect();
    pubs.node.wait_matched(
        &detections,
        Some((&r.prediction_topic, &ANSWERS)),
        r.match_timeout,
    )?;
    let discovery_s = t0.elapsed().as_secs_f64();
    std::thread::sleep(r.settle);
    let schedule = super::schedule::Schedule::new(p.file.reader()?, p.truth.epoch_ns, opts.network);
    let setup = Setup::new(schedule, rt);
    let (timeline, cores) = (setup.timeline, setup.cores);
    let due: OnceLock<(HashMap<HeaderKey, MonoTime>, MonoTime)> = OnceLock::new();
    let poll = rustdds::mio::Poll::new()?;
    poll.register(
        &answers,
        rustdds::mio::Token(0),
        rustdds::mio::Ready::readable(),
        rustdds::mio::PollOpt::edge(),
    )?;
    let (sent, counts, raw) = std::thread::scope(|s| {
        let listener = s.spawn(|| {
            let mut raw: Vec<(MonoTime, Result<LandingAnswer, String>)> =
                Vec::with_capacity(1 << 16);
            let mut hearing = Hearing::new(rt.clock.now());
            let mut events = rustdds::mio::Events::with_capacity(64);
            loop {
                let stopped = rt.stop.load(Ordering::Relaxed);
                if hearing.done(due.get(), rt.clock.now(), dut, stopped) {
                    break;
                }
                let _ = poll.poll(&mut events, Some(Duration::from_millis(2)));
                loop {
                    let sample = match answers.take_next_sample() {
                        Ok(Some(s)) => s,
                        Ok(None) => break,
                        Err(e) => {
                            let at = rt.clock.now();
                            hearing.heard(None, at);
                            raw.push((
                                at,
                                Err(format!("dds_read: {e:?}").chars().take(40).collect()),
                            ));
                            continue;
                        }
                    };
                    let at = rt.clock.now();
                    let a = LandingAnswer::from_cdr(&sample.into_value().payload())
                        .map_err(|e| crate::ros2::serve::kind(&e).to_string());
                    hearing.heard(
                        a.as_ref()
                            .ok()
                            .map(|a| (a.header.frame_id.clone(), a.header.stamp_ns)),
                        at,
                    );
                    raw.push((at, a));
                }
            }
            raw
        });
        let ticking = s.spawn(|| pubs.run_clock(timeline, &setup.done_sending, &rt.stop));
        let (sent, counts) = send_dds(
            setup.reader,
            &pubs,
            timeline,
            SessionTime(i64::MIN),
            cores.0,
            rt,
            &setup.done_sending,
            true,
        );
        let mut keys = HashMap::new();
        for (d, wire) in &sent.sent {
            if let Some(k) = key_of(&pubs, d) {
                keys.entry(k).or_insert(*wire);
            }
        }
        due.set((keys, rt.clock.now())).ok();
        let raw = listener.join().expect("listener thread");
        ticking.join().expect("clock thread");
        (sent, counts, raw)
    });
    write_errors += counts.write_errors;
    // A header can name more than one detection (two candidates in one
    // camera frame share its stamp): answers to it are given to those
    // detections in the order they were sent, the last keeping the rest.
    let mut seqs_of: HashMap<HeaderKey, std::collections::VecDeque<u64>> =
        HashMap::with_capacity(sent.sent.len());
    for (d, _) in &sent.sent {
        if let Some(k) = key_of(&pubs, d) {
            let q = seqs_of.entry(k).or_default();
            if !q.contains(&d.seq) {
                q.push_back(d.seq);
            }
        }
    }
    let heard = raw
        .into_iter()
        .map(|(at, a)| {
            let h = match a {
                Err(kind) => Heard::Malformed(kind),
                Ok(a) => match seqs_of.get_mut(&(a.header.frame_id.clone(), a.header.stamp_ns)) {
                    Some(q) => {
                        let seq = if q.len() > 1 {
                            q.pop_front()
                        } else {
                            q.front().copied()
                        };
                        Heard::Prediction(a.prediction(seq.expect("never empty"), p.truth.epoch_ns))
                    }
                    None => Heard::Unknown,
                },
            };
            (at, h)
        })
        .collect();
    Ok(Exchange {
        sent,
        heard,
        kernel_drops: None,
        ended_sending: due.get().map_or(rt.clock.now(), |d| d.1),
        ros2: Some(Ros2Block {
            domain: r.domain,
            prediction_topic: r.prediction_topic.clone(),
            topics: pubs.described(),
            discovery_s,
            unpublished: counts.unpublished,
            write_errors,
        }),
    })
}
