//! Real-time replay: the replayer on one core sends each delivery at its
//! recorded send time against absolute monotonic deadlines; the tracker on
//! the other takes them at their arrival time (send + injected network) and
//! processes them in arrival order.
//!
//! inproc: a lock-free ring carries deliveries between the cores and the
//! tracker side holds them until their arrival time (the delay queue). The
//! tracker never blocks on I/O: its events go back through a second ring to
//! the main thread, which writes outputs and draws the progress bar.

use super::engine::Engine;
use super::schedule::{Delivery, Schedule};
use super::Event;
use ballrig_timing::histogram::Latency;
use ballrig_timing::pacing::{OsSleeper, Pacer};
use ballrig_timing::pinning::{monotonic_ns, pin_current, set_fifo_priority};
use ballrig_timing::spsc;
use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// A clock reading CLOCK_MONOTONIC (shared with other processes).
pub struct Mono;
impl ballrig_timing::clock::Clock for Mono {
    fn now_ns(&self) -> i64 {
        monotonic_ns()
    }
}

#[derive(Clone, Debug)]
pub struct RealtimeOptions {
    /// Replay speed: 1 is real time, 2 twice as fast.
    pub rate: f64,
    /// Cores for the replayer and the tracker.
    pub cores: Option<(usize, usize)>,
    /// Deadline for a detection's prediction, from its send, ns.
    pub budget_ns: i64,
    pub stop: Arc<AtomicBool>,
    /// With the udp transport: send to this external `ballrig serve` (e.g.
    /// in a network namespace behind netem) instead of the built-in one.
    pub external: Option<std::net::SocketAddr>,
    /// Fault injection: the tracker stalls for `.1` ns at the first delivery
    /// due after session time `.0` ns (inproc).
    pub stall: Option<(i64, i64)>,
}

/// What the real-time run measured.
#[derive(Default)]
pub struct Measured {
    pub compute: Latency,
    /// The statement's compute plus the deferred step after it.
    pub work: Latency,
    pub end_to_end: Latency,
    pub pacing: Latency,
    pub queue_depth_max: usize,
    pub deadline_misses: u64,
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
    /// When the replayer put it on the wire, monotonic ns.
    sent_at: i64,
}

#[derive(Clone, Copy, PartialEq)]
struct ByArrival(i64, u64, u8, Sent);
impl PartialEq for Sent {
    fn eq(&self, o: &Self) -> bool {
        self.d == o.d
    }
}
impl Eq for ByArrival {}
impl PartialOrd for ByArrival {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for ByArrival {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        (self.0, self.1, self.2).cmp(&(o.0, o.1, o.2))
    }
}

/// Deliveries re-ordered by send time: the schedule yields them by
/// arrival, and a held-back datagram was sent before ones that arrive
/// earlier. `max_delay_ns` bounds how far they can be apart.
struct BySend {
    heap: BinaryHeap<Reverse<(i64, u64, u8, DeliveryKey)>>,
}
#[derive(Clone, Copy, PartialEq)]
struct DeliveryKey(Delivery);
impl Eq for DeliveryKey {}
impl PartialOrd for DeliveryKey {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for DeliveryKey {
    fn cmp(&self, _: &Self) -> std::cmp::Ordering {
        std::cmp::Ordering::Equal
    }
}

/// Reads the session ahead on its own thread (beside the replayer, at
/// normal priority), so that chunk decompression never delays a send.
struct Reader {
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

    /// Waits until the first deliveries are read (or the session is), so
    /// the clock can start.
    fn prefill(&self) {
        while self.rx.len() < 4096 && !self.done.load(Ordering::Acquire) {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
    }

    /// The next delivery; None at the end (or on stop).
    fn next(&mut self, stop: &AtomicBool) -> Option<Delivery> {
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
    let mut last_progress = 0;
    loop {
        let mut any = false;
        while let Some(e) = events.pop() {
            on_event(&e);
            any = true;
            if e.delivery.arrival_ns - last_progress > 100_000_000 {
                last_progress = e.delivery.arrival_ns;
                on_progress(last_progress);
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

/// Runs the engine in real time; `on_event` runs on the calling thread.
pub fn run(
    schedule: Schedule,
    engine: Engine,
    max_delay_ns: i64,
    rt: &RealtimeOptions,
    mut on_event: impl FnMut(&Event),
    mut on_progress: impl FnMut(i64),
) -> (Engine, Schedule, Measured) {
    let (mut to_tracker, mut from_replayer) = spsc::channel::<Sent>(1 << 14);
    let (mut to_main, mut events) = spsc::channel::<Event>(1 << 16);
    let done_sending = Arc::new(AtomicBool::new(false));
    let done_tracking = Arc::new(AtomicBool::new(false));
    let rate = rt.rate.max(1e-3);
    let (core_a, core_b) = rt.cores.map_or((None, None), |(a, b)| (Some(a), Some(b)));

    let stop = rt.stop.clone();
    let ds = done_sending.clone();
    let mut reader = Reader::spawn(schedule, core_a, rt.stop.clone());
    reader.prefill();
    let origin = monotonic_ns() + 20_000_000;
    let wall = move |session_ns: i64| origin + (session_ns as f64 / rate) as i64;
    let replayer = std::thread::spawn(move || {
        let given = core_a.and_then(pin_current);
        // The replayer sleeps between sends: FIFO priority keeps the other
        // threads from delaying its wake-ups (pacing error), where allowed.
        let fifo = set_fifo_priority(10);
        let mut pacing = Latency::new();
        let clock = Mono;
        let pacer = Pacer::new(&clock, OsSleeper);
        let mut pending = BySend {
            heap: BinaryHeap::with_capacity(4096),
        };
        let mut latest_arrival = i64::MIN;
        let mut exhausted = false;
        let mut backpressure = 0u64;
        let stopped = || stop.load(Ordering::Relaxed);
        'send: loop {
            // Refill until the earliest send is safe to go.
            while !exhausted
                && pending
                    .heap
                    .peek()
                    .is_none_or(|Reverse(k)| latest_arrival < k.0 + max_delay_ns)
            {
                match reader.next(&stop) {
                    Some(d) => {
                        latest_arrival = latest_arrival.max(d.arrival_ns);
                        pending
                            .heap
                            .push(Reverse((d.send_ns, d.seq, d.copy, DeliveryKey(d))));
                    }
                    None => exhausted = true,
                }
            }
            let Some(Reverse((send_ns, _, _, DeliveryKey(d)))) = pending.heap.pop() else {
                break;
            };
            let Some(at) = pacer.wait_until(wall(send_ns), &stopped) else {
                break 'send;
            };
            pacing.record((at - wall(send_ns)).abs());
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
        ds.store(true, Ordering::Release);
        let schedule = reader.handle.join().expect("reader thread");
        (schedule, pacing, given, backpressure, fifo)
    });

    let stop = rt.stop.clone();
    let ds = done_sending.clone();
    let dt = done_tracking.clone();
    let budget = rt.budget_ns;
    let mut stall = rt.stall;
    let tracker = std::thread::spawn(move || {
        let given = core_b.and_then(pin_current);
        // It naps between deliveries and spins only near a due time, so FIFO
        // priority cannot starve its core.
        set_fifo_priority(10);
        let mut engine = engine;
        let mut m = Measured::default();
        let mut heap: BinaryHeap<Reverse<ByArrival>> = BinaryHeap::with_capacity(1 << 14);
        let mut last_key = (i64::MIN, 0u64, 0u8);
        loop {
            while let Some(s) = from_replayer.pop() {
                heap.push(Reverse(ByArrival(s.d.arrival_ns, s.d.seq, s.d.copy, s)));
            }
            if stop.load(Ordering::Relaxed) {
                m.interrupted = true;
                break;
            }
            let Some(Reverse(next)) = heap.peek().copied() else {
                if ds.load(Ordering::Acquire) && from_replayer.is_empty() {
                    break;
                }
                std::thread::sleep(std::time::Duration::from_micros(100));
                continue;
            };
            let due = wall(next.0);
            let now = monotonic_ns();
            if now < due {
                // Far from due: nap in short slices (a datagram sent
                // meanwhile may arrive first, and a spinning core slows its
                // sibling); close to due: spin.
                if due - now > 400_000 {
                    std::thread::sleep(std::time::Duration::from_micros(100));
                } else {
                    std::hint::spin_loop();
                }
                continue;
            }
            heap.pop();
            let s = next.3;
            if let Some((at, dur)) = stall {
                if s.d.arrival_ns >= at {
                    stall = None;
                    std::thread::sleep(std::time::Duration::from_nanos(dur as u64));
                }
            }
            let key = (next.0, next.1, next.2);
            if key < last_key {
                m.out_of_order += 1;
            }
            last_key = last_key.max(key);
            let depth = heap.len() + from_replayer.len();
            m.queue_depth_max = m.queue_depth_max.max(depth);
            let t0 = monotonic_ns();
            let p = engine.handle(&s.d);
            let t1 = monotonic_ns();
            if p.outcome.is_some() {
                m.compute.record(t1 - t0);
                let e2e = t1 - s.sent_at;
                m.end_to_end.record(e2e);
                if e2e > budget {
                    m.deadline_misses += 1;
                }
            }
            let mut ev = Event {
                delivery: s.d,
                outcome: p.outcome,
                estimate: p.estimate,
                compute_ns: t1 - t0,
            };
            // The main thread drains events; wait for it rather than drop.
            while let Err(back) = to_main.push(ev) {
                ev = back;
                std::hint::spin_loop();
            }
            // Deferred work, once the prediction is out: a detection that
            // arrives meanwhile waits, and its end-to-end time shows it.
            engine.idle();
            if p.outcome.is_some() {
                m.work.record(monotonic_ns() - t0);
            }
        }
        m.cores_given.1 = given;
        dt.store(true, Ordering::Release);
        (engine, m)
    });

    // Main thread: outputs and progress, beside the replayer (which runs
    // only near its deadlines) rather than beside the tracker.
    if let Some(a) = core_a {
        pin_current(a);
    }
    drain(&mut events, &done_tracking, &mut on_event, &mut on_progress);
    let (schedule, pacing, given_a, backpressure, fifo) = replayer.join().expect("replayer thread");
    let (engine, mut m) = tracker.join().expect("tracker thread");
    m.pacing = pacing;
    m.cores_given.0 = given_a;
    m.backpressure = backpressure;
    m.fifo = fifo;
    (engine, schedule, m)
}

/// The `udp` transport: the replayer sends real datagrams over loopback,
/// one socket per camera host (and one for the rig's shot events), each at
/// its arrival time (the injected delay applied at the sender, as netem on
/// its egress would); the tracker thread runs the field service
/// ([`crate::serve`]) on its socket.
pub fn run_udp(
    schedule: Schedule,
    engine: Engine,
    cameras: Vec<u8>,
    rt: &RealtimeOptions,
    mut on_event: impl FnMut(&Event),
    mut on_progress: impl FnMut(i64),
) -> std::io::Result<(Engine, Schedule, Measured, crate::serve::ServeCounters)> {
    use crate::datagram::{Datagram, Payload};
    use crate::replay::schedule::Kind;
    use std::net::UdpSocket;
    let socket = UdpSocket::bind("127.0.0.1:0")?;
    let external = rt.external;
    let addr = external.unwrap_or(socket.local_addr()?);
    let (mut to_main, mut events) = spsc::channel::<Event>(1 << 16);
    let done_sending = Arc::new(AtomicBool::new(false));
    let done_tracking = Arc::new(AtomicBool::new(false));
    let rate = rt.rate.max(1e-3);
    let (core_a, core_b) = rt.cores.map_or((None, None), |(a, b)| (Some(a), Some(b)));

    let stop = rt.stop.clone();
    let ds = done_sending.clone();
    let mut reader = Reader::spawn(schedule, core_a, rt.stop.clone());
    reader.prefill();
    let origin = monotonic_ns() + 20_000_000;
    let wall = move |session_ns: i64| origin + (session_ns as f64 / rate) as i64;
    let replayer = std::thread::spawn(move || -> std::io::Result<_> {
        let given = core_a.and_then(pin_current);
        let fifo = set_fifo_priority(10);
        let mut socks: std::collections::HashMap<u8, UdpSocket> = std::collections::HashMap::new();
        let any = if addr.ip().is_loopback() {
            "127.0.0.1:0"
        } else {
            "0.0.0.0:0"
        };
        let rig = UdpSocket::bind(any)?;
        let mut pacing = Latency::new();
        let clock = Mono;
        let pacer = Pacer::new(&clock, OsSleeper);
        let stopped = || stop.load(Ordering::Relaxed);
        while let Some(d) = reader.next(&stop) {
            let due = wall(d.arrival_ns);
            let Some(at) = pacer.wait_until(due, &stopped) else {
                break;
            };
            pacing.record((at - due).abs());
            let wire = wall(d.send_ns) + (at - due);
            let (payload, sock) = match d.kind {
                Kind::Detection {
                    camera,
                    stamp_ns,
                    frame,
                    u,
                    v,
                } => {
                    let s = match socks.entry(camera) {
                        std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
                        std::collections::hash_map::Entry::Vacant(e) => {
                            e.insert(UdpSocket::bind(any)?)
                        }
                    };
                    (
                        Payload::Detection {
                            camera,
                            stamp_ns,
                            frame,
                            u,
                            v,
                            radius: 0.0,
                            confidence: 1.0,
                        },
                        &*s,
                    )
                }
                Kind::Shot { id, contact_ns } => (Payload::Shot { id, contact_ns }, &rig),
                Kind::Pose { camera, sample } => (
                    Payload::Pose {
                        camera,
                        stamp_ns: (sample.t * 1e9).round() as i64,
                        track: sample.track,
                        kp: sample.kp,
                    },
                    &rig,
                ),
            };
            let dg = Datagram {
                seq: d.seq,
                wire_ns: wire,
                copy: d.copy,
                payload,
            };
            sock.send_to(&dg.encode(), addr)?;
        }
        ds.store(true, Ordering::Release);
        let schedule = reader.handle.join().expect("reader thread");
        Ok((schedule, pacing, given, fifo))
    });

    let stop = rt.stop.clone();
    let ds = done_sending.clone();
    let dt = done_tracking.clone();
    let budget = rt.budget_ns;
    let tracker = std::thread::spawn(move || -> std::io::Result<_> {
        let given = core_b.and_then(pin_current);
        set_fifo_priority(10);
        if external.is_some() {
            // The tracker runs elsewhere: nothing to receive here.
            while !ds.load(Ordering::Acquire) && !stop.load(Ordering::Relaxed) {
                std::thread::sleep(std::time::Duration::from_millis(5));
            }
            dt.store(true, Ordering::Release);
            return Ok((
                crate::serve::Service::new(engine, &cameras, None, Some(0)),
                given,
            ));
        }
        let mut service = crate::serve::Service::new(engine, &cameras, None, Some(0));
        service.budget_ns = budget;
        let res = crate::serve::run(&socket, &mut service, &stop, &ds, |d, p, c| {
            let mut ev = Event {
                delivery: Delivery {
                    arrival_ns: ((monotonic_ns() - origin) as f64 * rate) as i64,
                    ..*d
                },
                outcome: p.outcome,
                estimate: p.estimate,
                compute_ns: c,
            };
            while let Err(back) = to_main.push(ev) {
                ev = back;
                std::hint::spin_loop();
            }
        });
        dt.store(true, Ordering::Release);
        res.map(|_| (service, given))
    });

    drain(&mut events, &done_tracking, &mut on_event, &mut on_progress);
    let (schedule, pacing, given_a, fifo) = replayer.join().expect("replayer thread")?;
    let (service, given_b) = tracker.join().expect("tracker thread")?;
    let m = Measured {
        compute: service.compute,
        end_to_end: service.end_to_end,
        pacing,
        deadline_misses: service.deadline_misses,
        cores_given: (given_a, given_b),
        interrupted: rt.stop.load(Ordering::Relaxed),
        fifo,
        ..Measured::default()
    };
    Ok((service.engine, schedule, m, service.counters))
}
