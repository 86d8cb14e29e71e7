//! Real-time replay: the replayer on one core sends each delivery at its
//! recorded send time against absolute monotonic deadlines; the tracker on
//! the other takes them at their arrival time (send + injected network) and
//! processes them in arrival order.
//!
//! inproc: a lock-free ring carries deliveries between the cores and the
//! tracker side holds them until their arrival time (the delay queue). The
//! tracker never blocks on I/O: its events go back through a second ring to
//! the main thread, which writes outputs and draws the progress bar.

use super::schedule::Schedule;
use crate::drive::delivery::{ArrivalKey, ByKey};
use crate::drive::{Delivery, Driver, Event, Kind};
use ballrig_timing::clock::{Clock, SystemMonotonic};
use ballrig_timing::histogram::Latency;
use ballrig_timing::pacing::{OsSleeper, Pacer};
use ballrig_timing::pinning::{pin_current, set_fifo_priority};
use ballrig_timing::spsc;
use ballrig_timing::time::{MonoTime, SessionTime};
use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

#[derive(Clone)]
pub struct RealtimeOptions {
    /// Replay speed: 1 is real time, 2 twice as fast.
    pub rate: f64,
    /// Cores for the replayer and the tracker.
    pub cores: Option<(usize, usize)>,
    /// Deadline for a detection's prediction, from its send.
    pub budget: ballrig_timing::time::Budget,
    pub stop: Arc<AtomicBool>,
    /// With the udp transport: send to this external `ballrig serve` (e.g.
    /// in a network namespace behind netem) instead of the built-in one.
    pub external: Option<std::net::SocketAddr>,
    /// Fault injection: the tracker stalls for `.1` ns at the first delivery
    /// due after session time `.0` (inproc).
    pub stall: Option<(SessionTime, i64)>,
    /// The clock everything is paced and timed by; CLOCK_MONOTONIC by
    /// default (the udp transport's datagrams carry its readings).
    pub clock: Arc<dyn Clock>,
}

impl RealtimeOptions {
    /// Real time, no pinning, a 5 ms budget, on CLOCK_MONOTONIC.
    pub fn new(stop: Arc<AtomicBool>) -> Self {
        Self {
            rate: 1.0,
            cores: None,
            budget: ballrig_timing::time::Budget::DEFAULT,
            stop,
            external: None,
            stall: None,
            clock: Arc::new(SystemMonotonic),
        }
    }
}

/// What the real-time run measured.
#[derive(Default)]
pub struct Measured {
    /// The statement's compute plus the deferred step after it.
    pub work: Latency,
    pub pacing: Latency,
    pub queue_depth_max: usize,
    /// Deliveries processed after one that should have come later.
    pub out_of_order: u64,
    pub cores_given: (Option<usize>, Option<usize>),
    pub interrupted: bool,
    pub backpressure: u64,
    /// Whether the replayer got SCHED_FIFO priority.
    pub fifo: bool,
}

#[derive(Clone, Copy)]
struct Sent {
    d: Delivery,
    /// When the replayer put it on the wire.
    sent_at: MonoTime,
}

/// Where session time falls on the monotonic clock: `origin` is session
/// time 0, and session time runs `rate` times as fast.
#[derive(Clone, Copy)]
pub(crate) struct Timeline {
    origin: MonoTime,
    rate: f64,
}

impl Timeline {
    pub(crate) fn at(&self, t: SessionTime) -> MonoTime {
        self.origin + (t.ns() as f64 / self.rate) as i64
    }
    pub(crate) fn session(&self, m: MonoTime) -> SessionTime {
        SessionTime(((m - self.origin) as f64 * self.rate) as i64)
    }
    /// The same start on the wall clock, there at session time `t`.
    pub(crate) fn starting_at(self, t: SessionTime) -> Self {
        Self {
            origin: self.origin + -((t.ns() as f64 / self.rate) as i64),
            rate: self.rate,
        }
    }
}

/// What both transports set up: the session read ahead, the clock's
/// origin, the cores, and the ring of events to the main thread.
pub(crate) struct Setup {
    pub reader: Reader,
    pub timeline: Timeline,
    pub cores: (Option<usize>, Option<usize>),
    to_main: spsc::Producer<Event>,
    events: spsc::Consumer<Event>,
    pub done_sending: Arc<AtomicBool>,
    done_tracking: Arc<AtomicBool>,
}

impl Setup {
    pub fn new(schedule: Schedule, rt: &RealtimeOptions) -> Self {
        let (to_main, events) = spsc::channel::<Event>(1 << 16);
        let cores = rt.cores.map_or((None, None), |(a, b)| (Some(a), Some(b)));
        let reader = Reader::spawn(schedule, cores.0, rt.stop.clone());
        reader.prefill();
        Self {
            reader,
            timeline: Timeline {
                origin: rt.clock.now() + 20_000_000,
                rate: rt.rate.max(1e-3),
            },
            cores,
            to_main,
            events,
            done_sending: Arc::new(AtomicBool::new(false)),
            done_tracking: Arc::new(AtomicBool::new(false)),
        }
    }
}

/// Hands an event to the main thread, waiting for room rather than drop it.
fn push(to_main: &mut spsc::Producer<Event>, mut ev: Event) {
    while let Err(back) = to_main.push(ev) {
        ev = back;
        std::hint::spin_loop();
    }
}

/// Deliveries the replayer holds, by send time: the schedule yields them by
/// arrival, and a held-back datagram was sent before ones that arrive
/// earlier.
type BySend = BinaryHeap<Reverse<ByKey<ArrivalKey, Delivery>>>;
/// Deliveries the tracker holds until they are due, by arrival.
type ByArrival = BinaryHeap<Reverse<ByKey<ArrivalKey, Sent>>>;

/// Reads the session ahead on its own thread (beside the replayer, at
/// normal priority), so that chunk decompression never delays a send.
pub(crate) struct Reader {
    rx: spsc::Consumer<Delivery>,
    done: Arc<AtomicBool>,
    handle: std::thread::JoinHandle<Schedule>,
}

impl Reader {
    fn spawn(mut schedule: Schedule, core: Option<usize>, stop: Arc<AtomicBool>) -> Self {
        let (mut tx, rx) = spsc::channel::<Delivery>(1 << 15);
        let done = Arc::new(AtomicBool::new(false));
        let d = done.clone();
        let handle = std::thread::spawn(move || {
            if let Some(c) = core {
                pin_current(c);
            }
            'read: while let Some(mut item) = schedule.next() {
                while let Err(back) = tx.push(item) {
                    item = back;
                    if stop.load(Ordering::Relaxed) {
                        break 'read;
                    }
                    std::thread::sleep(std::time::Duration::from_millis(1));
                }
            }
            d.store(true, Ordering::Release);
            schedule
        });
        Self { rx, done, handle }
    }

    /// The schedule, once the reader has read it through (or stopped).
    pub(crate) fn finish(self) -> Schedule {
        self.handle.join().expect("reader thread")
    }

    /// Waits until the first deliveries are read (or the session is), so
    /// the clock can start.
    fn prefill(&self) {
        while self.rx.len() < 4096 && !self.done.load(Ordering::Acquire) {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
    }

    /// The next delivery; None at the end (or on stop).
    pub(crate) fn next(&mut self, stop: &AtomicBool) -> Option<Delivery> {
        loop {
            if let Some(d) = self.rx.pop() {
                return Some(d);
            }
            if self.done.load(Ordering::Acquire) {
                return self.rx.pop();
            }
            if stop.load(Ordering::Relaxed) {
                return None;
            }
            // Let the reader run (it may share this core).
            std::thread::sleep(std::time::Duration::from_micros(50));
        }
    }
}

/// The main thread's part: hands the tracker's events to the outputs and
/// the progress bar until the tracker is done.
fn drain(
    events: &mut spsc::Consumer<Event>,
    done: &AtomicBool,
    on_event: &mut impl FnMut(&Event),
    on_progress: &mut impl FnMut(i64),
) {
    let mut last_progress = SessionTime(0);
    loop {
        let mut any = false;
        while let Some(e) = events.pop() {
            on_event(&e);
            any = true;
            if let Some(d) = e.delivery() {
                if d.arrival - last_progress > 100_000_000 {
                    last_progress = d.arrival;
                    on_progress(last_progress.ns());
                }
            }
        }
        if done.load(Ordering::Acquire) && events.is_empty() {
            break;
        }
        if !any {
            std::thread::sleep(std::time::Duration::from_micros(500));
        }
    }
}

/// What the replayer thread hands back.
pub(crate) struct Replayed {
    pub schedule: Schedule,
    pub pacing: Latency,
    pub core: Option<usize>,
    pub backpressure: u64,
    pub fifo: bool,
    /// With one socket for everything (a device under test): each
    /// detection sent, with when it entered the network.
    pub sent: Vec<(Delivery, MonoTime)>,
}

/// The inproc replayer: each delivery onto the ring at its send time,
/// `max_delay_ns` the most a delivery can arrive after its send.
fn send_inproc(
    mut reader: Reader,
    mut to_tracker: spsc::Producer<Sent>,
    timeline: Timeline,
    max_delay_ns: i64,
    core: Option<usize>,
    rt: &RealtimeOptions,
    done: &AtomicBool,
) -> Replayed {
    let given = core.and_then(pin_current);
    // The replayer sleeps between sends: FIFO priority keeps the other
    // threads from delaying its wake-ups (pacing error), where allowed.
    let fifo = set_fifo_priority(10);
    let mut pacing = Latency::new();
    let pacer = Pacer::new(&*rt.clock, OsSleeper);
    let mut pending = BySend::with_capacity(4096);
    let mut latest_arrival = SessionTime(i64::MIN);
    let mut exhausted = false;
    let mut backpressure = 0u64;
    let stopped = || rt.stop.load(Ordering::Relaxed);
    'send: loop {
        // Refill until the earliest send is safe to go.
        while !exhausted
            && pending
                .peek()
                .is_none_or(|Reverse(k)| latest_arrival < k.0 .0 + max_delay_ns)
        {
            match reader.next(&rt.stop) {
                Some(d) => {
                    latest_arrival = latest_arrival.max(d.arrival);
                    pending.push(Reverse(ByKey(d.send_key(), d)));
                }
                None => exhausted = true,
            }
        }
        let Some(Reverse(ByKey(_, d))) = pending.pop() else {
            break;
        };
        let due = timeline.at(d.send);
        let Some(at) = pacer.wait_until(due, &stopped) else {
            break 'send;
        };
        pacing.record((at - due).abs());
        let mut item = Sent { d, sent_at: at };
        while let Err(back) = to_tracker.push(item) {
            item = back;
            backpressure += 1;
            if stopped() {
                break 'send;
            }
            std::hint::spin_loop();
        }
    }
    done.store(true, Ordering::Release);
    Replayed {
        schedule: reader.handle.join().expect("reader thread"),
        pacing,
        core: given,
        backpressure,
        fifo,
        sent: Vec::new(),
    }
}

/// The inproc tracker: holds deliveries until their arrival, drives them
/// in arrival order, measures, and hands the events to the main thread.
#[allow(clippy::too_many_arguments)] // the thread's whole context
fn track_inproc(
    mut driver: Driver,
    mut from_replayer: spsc::Consumer<Sent>,
    mut to_main: spsc::Producer<Event>,
    timeline: Timeline,
    core: Option<usize>,
    rt: &RealtimeOptions,
    done_sending: &AtomicBool,
    done: &AtomicBool,
) -> (Driver, Measured) {
    let given = core.and_then(pin_current);
    // It naps between deliveries and spins only near a due time, so FIFO
    // priority cannot starve its core.
    set_fifo_priority(10);
    let clock = &rt.clock;
    let mut stall = rt.stall;
    let mut m = Measured::default();
    let mut heap = ByArrival::with_capacity(1 << 14);
    let mut last_key = (SessionTime(i64::MIN), 0u64, 0u8);
    loop {
        while let Some(s) = from_replayer.pop() {
            heap.push(Reverse(ByKey(s.d.arrival_key(), s)));
        }
        if rt.stop.load(Ordering::Relaxed) {
            m.interrupted = true;
            break;
        }
        let Some(&Reverse(ByKey(key, s))) = heap.peek() else {
            if done_sending.load(Ordering::Acquire) && from_replayer.is_empty() {
                break;
            }
            std::thread::sleep(std::time::Duration::from_micros(100));
            continue;
        };
        let due = timeline.at(s.d.arrival);
        let now = clock.now();
        if now < due {
            // Far from due: nap in short slices (a datagram sent meanwhile
            // may arrive first, and a spinning core slows its sibling);
            // close to due: spin.
            if due - now > 400_000 {
                std::thread::sleep(std::time::Duration::from_micros(100));
            } else {
                std::hint::spin_loop();
            }
            continue;
        }
        heap.pop();
        if let Some((at, dur)) = stall {
            if s.d.arrival >= at {
                stall = None;
                std::thread::sleep(std::time::Duration::from_nanos(dur as u64));
            }
        }
        if key < last_key {
            m.out_of_order += 1;
        }
        last_key = last_key.max(key);
        let depth = heap.len() + from_replayer.len();
        m.queue_depth_max = m.queue_depth_max.max(depth);
        let t0 = clock.now();
        let mut fed = false;
        // Each statement says how long after its send it came: the timing
        // is the event stream's (`drive::timing`), read on the main thread.
        driver.handle_sent(&s.d, Some(s.sent_at), &mut |ev| {
            fed |= ev.fed().is_some();
            push(&mut to_main, ev);
        });
        // Deferred work, once the prediction is out: a detection that
        // arrives meanwhile waits, and its end-to-end time shows it.
        driver.idle();
        if fed {
            m.work.record(clock.now() - t0);
        }
    }
    m.cores_given.1 = given;
    done.store(true, Ordering::Release);
    (driver, m)
}

/// Runs the driver in real time; `on_event` runs on the calling thread.
pub fn run(
    schedule: Schedule,
    driver: Driver,
    max_delay_ns: i64,
    rt: &RealtimeOptions,
    mut on_event: impl FnMut(&Event),
    mut on_progress: impl FnMut(i64),
) -> (Driver, Schedule, Measured) {
    let Setup {
        reader,
        timeline,
        cores,
        to_main,
        mut events,
        done_sending,
        done_tracking,
    } = Setup::new(schedule, rt);
    let (to_tracker, from_replayer) = spsc::channel::<Sent>(1 << 14);
    std::thread::scope(|s| {
        let replayer = s.spawn(|| {
            send_inproc(
                reader,
                to_tracker,
                timeline,
                max_delay_ns,
                cores.0,
                rt,
                &done_sending,
            )
        });
        let tracker = s.spawn(|| {
            track_inproc(
                driver,
                from_replayer,
                to_main,
                timeline,
                cores.1,
                rt,
                &done_sending,
                &done_tracking,
            )
        });
        // Main thread: outputs and progress, beside the replayer (which
        // runs only near its deadlines) rather than beside the tracker.
        if let Some(a) = cores.0 {
            pin_current(a);
        }
        drain(&mut events, &done_tracking, &mut on_event, &mut on_progress);
        let r = replayer.join().expect("replayer thread");
        let (driver, mut m) = tracker.join().expect("tracker thread");
        m.pacing = r.pacing;
        m.cores_given.0 = r.core;
        m.backpressure = r.backpressure;
        m.fifo = r.fifo;
        (driver, r.schedule, m)
    })
}

/// The udp replayer: each delivery as a real datagram, one socket per
/// camera host (and one for the rig's shot events and poses), or all from
/// `one` (a device under test answers there), sent at its arrival time (the
/// injected delay applied at the sender, as netem on its egress would),
/// stamped with when it entered the network.
pub(crate) fn send_udp(
    mut reader: Reader,
    addr: std::net::SocketAddr,
    timeline: Timeline,
    core: Option<usize>,
    rt: &RealtimeOptions,
    done: &AtomicBool,
    one: Option<&std::net::UdpSocket>,
) -> std::io::Result<Replayed> {
    use crate::datagram::{Datagram, Payload};
    use std::net::UdpSocket;
    let given = core.and_then(pin_current);
    let fifo = set_fifo_priority(10);
    let mut socks: std::collections::HashMap<u8, UdpSocket> = std::collections::HashMap::new();
    let own = UdpSocket::bind(crate::udp::local_for(addr))?;
    let rig = one.unwrap_or(&own);
    let mut sent = SentLog::new(one.is_some());
    let mut pacing = Latency::new();
    let pacer = Pacer::new(&*rt.clock, OsSleeper);
    let stopped = || rt.stop.load(Ordering::Relaxed);
    while let Some(d) = reader.next(&rt.stop) {
        let due = timeline.at(d.arrival);
        let Some(at) = pacer.wait_until(due, &stopped) else {
            break;
        };
        pacing.record((at - due).abs());
        let wire = timeline.at(d.send) + (at - due);
        let (payload, sock) = match d.kind {
            Kind::Detection {
                camera,
                stamp,
                frame,
                u,
                v,
            } => {
                sent.push((d, wire));
                let s = match (one, socks.entry(camera)) {
                    (Some(s), _) => s,
                    (None, std::collections::hash_map::Entry::Occupied(e)) => &*e.into_mut(),
                    (None, std::collections::hash_map::Entry::Vacant(e)) => {
                        &*e.insert(UdpSocket::bind(crate::udp::local_for(addr))?)
                    }
                };
                (
                    Payload::Detection {
                        camera,
                        stamp_ns: stamp.ns(),
                        frame,
                        u,
                        v,
                        radius: 0.0,
                        confidence: 1.0,
                    },
                    s,
                )
            }
            Kind::Shot { id, contact } => (
                Payload::Shot {
                    id,
                    contact_ns: contact.ns(),
                },
                rig,
            ),
            Kind::Pose { camera, sample } => (
                Payload::Pose {
                    camera,
                    stamp_ns: SessionTime::from_secs(sample.t).ns(),
                    track: sample.track,
                    kp: sample.kp,
                },
                rig,
            ),
        };
        let dg = Datagram {
            seq: d.seq,
            wire_ns: wire.0,
            copy: d.copy,
            payload,
        };
        sock.send_to(&dg.encode(), addr)?;
    }
    done.store(true, Ordering::Release);
    Ok(Replayed {
        schedule: reader.handle.join().expect("reader thread"),
        pacing,
        core: given,
        backpressure: 0,
        fifo,
        sent: sent.joined(),
    })
}

/// What was sent to a tracker under test, kept in chunks: a long session
/// adds a chunk where a single Vec would copy everything sent so far on the
/// replayer's thread (a pacing outlier at each doubling); joined after the
/// replay, off the clock.
pub(crate) struct SentLog<T> {
    on: bool,
    chunks: Vec<Vec<T>>,
}

impl<T: Clone> SentLog<T> {
    const CHUNK: usize = 1 << 16;

    pub(crate) fn new(on: bool) -> Self {
        let chunks = if on {
            vec![Vec::with_capacity(Self::CHUNK)]
        } else {
            Vec::new()
        };
        Self { on, chunks }
    }

    pub(crate) fn push(&mut self, item: T) {
        if !self.on {
            return;
        }
        if self.chunks.last().is_none_or(|c| c.len() == Self::CHUNK) {
            self.chunks.push(Vec::with_capacity(Self::CHUNK));
        }
        if let Some(c) = self.chunks.last_mut() {
            c.push(item);
        }
    }

    pub(crate) fn joined(self) -> Vec<T> {
        self.chunks.concat()
    }
}

/// The `udp` transport: the replayer sends real datagrams over loopback
/// ([`send_udp`]); the tracker thread runs the field service
/// ([`crate::serve`]) on its socket, or, with an external service, only
/// waits.
pub fn run_udp(
    schedule: Schedule,
    driver: Driver,
    cameras: Vec<u8>,
    rt: &RealtimeOptions,
    mut on_event: impl FnMut(&Event),
    mut on_progress: impl FnMut(i64),
) -> std::io::Result<(Driver, Schedule, Measured, crate::serve::ServeCounters)> {
    let socket = std::net::UdpSocket::bind("127.0.0.1:0")?;
    let addr = rt.external.unwrap_or(socket.local_addr()?);
    let Setup {
        reader,
        timeline,
        cores,
        mut to_main,
        mut events,
        done_sending,
        done_tracking,
    } = Setup::new(schedule, rt);
    std::thread::scope(|s| {
        let replayer =
            s.spawn(|| send_udp(reader, addr, timeline, cores.0, rt, &done_sending, None));
        let tracker = s.spawn(|| -> std::io::Result<_> {
            let given = cores.1.and_then(pin_current);
            set_fifo_priority(10);
            let mut service = crate::serve::Service::new(
                driver,
                rt.clock.clone(),
                &cameras,
                crate::serve::Predictions::None,
                Some(0),
            );
            service.timing.budget = rt.budget;
            let res = if rt.external.is_some() {
                // The tracker runs elsewhere: nothing to receive here.
                while !done_sending.load(Ordering::Acquire) && !rt.stop.load(Ordering::Relaxed) {
                    std::thread::sleep(std::time::Duration::from_millis(5));
                }
                Ok(())
            } else {
                crate::serve::run(&socket, &mut service, &rt.stop, &done_sending, |mut ev| {
                    // The delivery arrived now, on the replay's time axis.
                    if let Some(d) = ev.delivery_mut() {
                        d.arrival = timeline.session(rt.clock.now());
                    }
                    push(&mut to_main, ev);
                })
            };
            done_tracking.store(true, Ordering::Release);
            res.map(|_| (service, given))
        });
        drain(&mut events, &done_tracking, &mut on_event, &mut on_progress);
        let r = replayer.join().expect("replayer thread")?;
        let (service, given_b) = tracker.join().expect("tracker thread")?;
        let m = Measured {
            pacing: r.pacing,
            cores_given: (r.core, given_b),
            interrupted: rt.stop.load(Ordering::Relaxed),
            fifo: r.fifo,
            ..Measured::default()
        };
        Ok((service.driver, r.schedule, m, service.counters))
    })
}

#[cfg(test)]
mod sent_log_tests {
    use super::SentLog;

    #[test]
    fn a_sent_log_keeps_every_item_in_order_across_chunks_and_nothing_when_off() {
        let n = SentLog::<u32>::CHUNK * 2 + 3;
        let mut on = SentLog::new(true);
        let mut off = SentLog::new(false);
        for i in 0..n as u32 {
            on.push(i);
            off.push(i);
        }
        assert_eq!(on.chunks.len(), 3);
        assert!(on
            .chunks
            .iter()
            .all(|c| c.capacity() == SentLog::<u32>::CHUNK));
        let all = on.joined();
        assert_eq!(all.len(), n);
        assert!(all.iter().enumerate().all(|(i, v)| *v == i as u32));
        assert!(off.joined().is_empty());
    }
}
