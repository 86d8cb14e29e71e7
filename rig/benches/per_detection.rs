//! Per-detection compute of each tracker on the default fixture: criterion
//! times whole passes over the session's detections (update and landing
//! prediction for each), and the pass also records every detection's own
//! time in a histogram, printed as p50/p99/max.
//!
//! `cargo bench --bench per_detection` (release profile, one core).

use ballrig_estimator::fg::{FgConfig, FgTracker};
use ballrig_estimator::tracker::{Detection, SpinPrior, Tracker};
use ballrig_timing::histogram::Latency;
use criterion::{criterion_group, criterion_main, Criterion};
use rig::replay::network::NetworkOptions;
use rig::replay::schedule::{Kind, Schedule};
use rig::session::calibration::read_cameras;
use rig::session::SessionReader;
use rig::truth::SessionTruth;
use std::path::PathBuf;
use std::time::{Duration, Instant};

enum Step {
    Shot(f64),
    Det(Detection),
}

fn load() -> (Vec<ballrig_estimator::camera::Camera>, Vec<Step>) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/default.mcap");
    let cams = read_cameras(&path).unwrap();
    let truth = SessionTruth::read(&path).unwrap();
    let mut s = Schedule::new(
        SessionReader::open(&path).unwrap(),
        truth.epoch_ns,
        NetworkOptions::default(),
    );
    let mut steps = Vec::new();
    while let Some(d) = s.next() {
        if matches!(d.kind, Kind::Pose { .. }) {
            continue;
        }
        steps.push(match d.kind {
            Kind::Shot { contact, .. } => Step::Shot(contact.secs()),
            Kind::Detection {
                camera,
                stamp,
                u,
                v,
                ..
            } => Step::Det(Detection {
                camera,
                t: stamp.secs(),
                px: [u, v],
            }),
            Kind::Pose { .. } => unreachable!(),
        });
    }
    (cams, steps)
}

/// One pass over the session: each detection's compute (feed and estimate)
/// into `hist`, and with the deferred work after it (`Tracker::idle`, the
/// re-folds) into `with_idle`. Returns the total compute.
fn pass(
    tracker: &mut dyn Tracker,
    steps: &[Step],
    hist: &mut Latency,
    with_idle: &mut Latency,
) -> Duration {
    tracker.reset();
    let mut total = Duration::ZERO;
    for s in steps {
        match s {
            Step::Shot(t) => tracker.start_shot(*t, SpinPrior::none()),
            Step::Det(d) => {
                let t0 = Instant::now();
                let _ = tracker.feed(d);
                let e = tracker.estimate();
                let dt = t0.elapsed();
                std::hint::black_box(e);
                tracker.idle();
                total += dt;
                hist.record(dt.as_nanos() as i64);
                with_idle.record(t0.elapsed().as_nanos() as i64);
            }
        }
    }
    total
}

fn bench(c: &mut Criterion) {
    use rig::ball::{Ball, BounceKind, CourtKind};
    let (cams, steps) = load();
    let n = steps.iter().filter(|s| matches!(s, Step::Det(_))).count() as u32;
    let mut g = c.benchmark_group("per_detection");
    g.sample_size(10).measurement_time(Duration::from_secs(8));
    let ball = Ball::built_in();
    let fg = |b: BounceKind, c: CourtKind| {
        let mut cfg = FgConfig::default();
        cfg.model = ball.model(b, c, cfg.model);
        Box::new(FgTracker::new(&cams, cfg)) as Box<dyn Tracker>
    };
    // The slip bounce with the court held and learned, and the published
    // grip, side by side in one run.
    let trackers: Vec<(&str, Box<dyn Tracker>)> = vec![
        ("fg", fg(BounceKind::Slip, CourtKind::Fixed)),
        ("fg-learned", fg(BounceKind::Slip, CourtKind::Learned)),
        ("fg-grip", fg(BounceKind::Grip, CourtKind::Fixed)),
        (
            "ekf",
            Box::new(ballrig_estimator::baseline::ekf(
                &cams,
                Default::default(),
                ball.params(BounceKind::Slip),
            )),
        ),
        (
            "aekf",
            Box::new(ballrig_estimator::baseline::aekf(
                &cams,
                Default::default(),
                ball.params(BounceKind::Slip),
            )),
        ),
        (
            "aekf-grip",
            Box::new(ballrig_estimator::baseline::aekf(
                &cams,
                Default::default(),
                ball.params(BounceKind::Grip),
            )),
        ),
    ];
    let mut hists = Vec::new();
    for (name, mut t) in trackers {
        let (mut h, mut hi) = (Latency::new(), Latency::new());
        g.bench_function(name, |b| {
            b.iter_custom(|iters| {
                let mut d = Duration::ZERO;
                for _ in 0..iters {
                    d += pass(t.as_mut(), &steps, &mut h, &mut hi) / n;
                }
                d
            })
        });
        hists.push((name, h, hi));
    }
    g.finish();
    for (name, hist, idle) in &hists {
        let p = hist.percentiles().unwrap();
        let q = hist.quantiles(&[0.999, 0.9999]);
        println!(
            "{name} per-detection compute over {} detections: p50 {:.1} us, p99 {:.1} us, p99.9 {:.1} us, p99.99 {:.1} us, max {:.1} us, over 1 ms: {}",
            hist.len(),
            p.p50,
            p.p99,
            q[0],
            q[1],
            p.max,
            hist.count_above(1_000_000)
        );
        let p = idle.percentiles().unwrap();
        println!(
            "{name} with its deferred work (compute + idle): p50 {:.1} us, p99 {:.1} us, max {:.1} us",
            p.p50, p.p99, p.max
        );
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
