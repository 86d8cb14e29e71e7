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
use ballrig_timing::pinning::{monotonic_ns, pin_current};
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
}

/// What the real-time run measured.
#[derive(Default)]
pub struct Measured {
    pub compute: Latency,
    pub end_to_end: Latency,
    pub pacing: Latency,
    pub queue_depth_max: usize,
    pub deadline_misses: u64,
    /// Deliveries processed after one that should have come later.
    pub out_of_order: u64,
    pub cores_given: (Option<usize>, Option<usize>),
    pub interrupted: bool,
    pub backpressure: u64,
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
    // Session time 0 maps to now + 50 ms (threads start and pin).
    let origin = monotonic_ns() + 50_000_000;
    let wall = move |session_ns: i64| origin + (session_ns as f64 / rate) as i64;
    let (core_a, core_b) = rt.cores.map_or((None, None), |(a, b)| (Some(a), Some(b)));

    let stop = rt.stop.clone();
    let ds = done_sending.clone();
    let replayer = std::thread::spawn(move || {
        let given = core_a.and_then(pin_current);
        let mut schedule = schedule;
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
                match schedule.next() {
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
        (schedule, pacing, given, backpressure)
    });

    let stop = rt.stop.clone();
    let ds = done_sending.clone();
    let dt = done_tracking.clone();
    let budget = rt.budget_ns;
    let tracker = std::thread::spawn(move || {
        let given = core_b.and_then(pin_current);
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
                std::hint::spin_loop();
                continue;
            };
            let due = wall(next.0);
            if monotonic_ns() < due {
                // Spin: this core is the tracker's, and a datagram sent
                // meanwhile may arrive first.
                std::hint::spin_loop();
                continue;
            }
            heap.pop();
            let s = next.3;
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
        }
        m.cores_given.1 = given;
        dt.store(true, Ordering::Release);
        (engine, m)
    });

    // Main thread: outputs and progress.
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
        if done_tracking.load(Ordering::Acquire) && events.is_empty() {
            break;
        }
        if !any {
            std::thread::sleep(std::time::Duration::from_micros(500));
        }
    }
    let (schedule, pacing, given_a, backpressure) = replayer.join().expect("replayer thread");
    let (engine, mut m) = tracker.join().expect("tracker thread");
    m.pacing = pacing;
    m.cores_given.0 = given_a;
    m.backpressure = backpressure;
    (engine, schedule, m)
}
