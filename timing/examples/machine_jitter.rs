//! How late this machine wakes a pinned real-time thread, with no replay:
//! the floor under the replay's pacing error and deadline misses.
//!
//! `cargo run --release -p ballrig-timing --example machine_jitter [SECONDS] [CORE]`
//!
//! Two probes on the same core, one after the other: the replayer's own
//! pacer (sleep until 1 ms before each deadline, then spin) on deadlines
//! 1.19 ms apart (840 detections/s), and a bare loop reading the clock as
//! fast as it can, whose largest gap between two reads is time the thread
//! was not running at all (preemption, or the hypervisor running another
//! guest). Steal is read from /proc/stat around each.

use ballrig_timing::clock::{Clock, Monotonic};
use ballrig_timing::histogram::Latency;
use ballrig_timing::pacing::{OsSleeper, Pacer};
use ballrig_timing::pinning::{pin_current, set_fifo_priority, steal_ms};
use ballrig_timing::time::ns;

fn main() {
    let mut args = std::env::args().skip(1);
    let secs: f64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(30.0);
    let core: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(0);
    let pinned = pin_current(core);
    let fifo = set_fifo_priority(50);
    println!("core {core} (got {pinned:?}), SCHED_FIFO {fifo}, {secs} s per probe");

    let clock = Monotonic::new();
    let pacer = Pacer::new(&clock, OsSleeper);
    let period = 1_190_000i64;
    let n = ns(secs) / period;
    let mut late = Latency::new();
    let s0 = steal_ms();
    let t0 = clock.now() + 10_000_000;
    for k in 0..n {
        let deadline = t0 + k * period;
        if let Some(now) = pacer.wait_until(deadline, &|| false) {
            late.record(now - deadline);
        }
    }
    report("pacer lateness", &late, s0);

    let mut gaps = Latency::new();
    let s0 = steal_ms();
    let end = clock.now() + ns(secs);
    let mut last = clock.now();
    while last < end {
        let now = clock.now();
        gaps.record(now - last);
        last = now;
    }
    report("gap between clock reads", &gaps, s0);
}

fn report(what: &str, h: &Latency, steal0: Option<f64>) {
    let p = h.percentiles().expect("samples");
    let steal = match (steal0, steal_ms()) {
        (Some(a), Some(b)) => format!("{:.0} ms", b - a),
        _ => "unknown".into(),
    };
    println!(
        "{what}: {} samples, p50 {:.1} us, p99 {:.1} us, max {:.1} us; over 500 us: {}, over 5 ms: {}; steal {steal}",
        h.len(),
        p.p50,
        p.p99,
        p.max,
        h.count_above(500_000),
        h.count_above(5_000_000),
    );
}
