//! The TCN spin prior's cost per shot: building the pose window from the
//! pose history, and the network's inference (tract, the built-in model),
//! on the default fixture's shots. Both run once per shot, in the detection
//! whose latency they count in.
//!
//! `cargo bench --bench tcn`

use criterion::{criterion_group, criterion_main, Criterion};
use rig::label::{read_poses, window_at};
use rig::truth::SessionTruth;
use std::path::PathBuf;

fn bench(c: &mut Criterion) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/default.mcap");
    let truth = SessionTruth::read(&path).unwrap();
    let poses = read_poses(&path, truth.epoch_ns).unwrap();
    let contacts: Vec<f64> = truth
        .order
        .iter()
        .map(|id| truth.shots[id].contact.secs())
        .collect();
    let windows: Vec<_> = contacts
        .iter()
        .map(|&t| window_at(&poses, t, None).unwrap())
        .collect();
    let tcn = rig::replay::load_tcn(None).unwrap();
    // The history as the engine holds it at the first shot's contact.
    let mut history = ballrig_estimator::tcn::PoseHistory::new();
    for s in poses.iter().filter(|s| s.t <= contacts[0]) {
        history.push(*s);
    }
    c.bench_function("tcn window from history", |b| {
        b.iter(|| history.window(contacts[0], None).unwrap())
    });
    let mut k = 0;
    c.bench_function("tcn inference (tract)", |b| {
        b.iter(|| {
            k = (k + 1) % windows.len();
            tcn.prior(&windows[k], Some(0.0)).unwrap()
        })
    });
    // Worst of every window, timed one by one.
    let mut worst = 0f64;
    for _ in 0..20 {
        for w in &windows {
            let t0 = std::time::Instant::now();
            std::hint::black_box(tcn.prior(w, Some(0.0)).unwrap());
            worst = worst.max(t0.elapsed().as_secs_f64() * 1e6);
        }
    }
    println!(
        "tcn inference max over {} runs: {worst:.1} us",
        20 * windows.len()
    );
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(50);
    targets = bench
}
criterion_main!(benches);
