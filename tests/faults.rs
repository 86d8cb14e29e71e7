//! Network faults on the default fixture, against the clean run: the replay
//! completes and the landing error degrades by no more than measured bounds.
//! (Issue #9 adds the session-level faults: a camera dying, a clock jump,
//! false-positive bursts, a bad calibration, a stalled tracker.)

use rig::replay::engine::SpinPriorMode;
use rig::replay::network::NetworkOptions;
use rig::replay::{run_fast, EstimatorKind, ReplayOptions};
use rig::results::Results;
use std::path::PathBuf;

fn run(net: NetworkOptions) -> Results {
    let o = ReplayOptions {
        session: PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/default.mcap"),
        estimator: EstimatorKind::Fg,
        spin_prior: SpinPriorMode::None,
        network: net,
        fg: Default::default(),
        baseline: Default::default(),
    };
    run_fast(&o, |_| {}).unwrap()
}

/// Second-landing RMSE at stages 2-4 may grow by at most `rel` plus `abs` m.
fn within(clean: &Results, faulted: &Results, rel: f64, abs: f64, what: &str) {
    assert_eq!(faulted.shots, 20, "{what}: every shot scored");
    assert!(
        faulted.track_resets.is_empty(),
        "{what}: {:?}",
        faulted.track_resets
    );
    for s in 1..4 {
        let (a, b) = (
            clean.landing_rmse_m.second.mean[s].unwrap(),
            faulted.landing_rmse_m.second.mean[s].unwrap(),
        );
        println!(
            "{what}: second landing stage {}: clean {a:.3} m, faulted {b:.3} m",
            s + 1
        );
        assert!(
            b <= a * (1.0 + rel) + abs,
            "{what}: stage {} {a} -> {b}",
            s + 1
        );
    }
}

#[test]
fn network_faults_degrade_gracefully() {
    let clean = run(NetworkOptions::default());
    // 20 % loss: a fifth fewer detections; measured +0-5 % per stage.
    let lossy = run(NetworkOptions {
        loss: 0.2,
        ..Default::default()
    });
    assert!(lossy.detections.lost_in_network > 4000);
    within(&clean, &lossy, 0.10, 0.01, "20 % loss");
    // Duplicates are dropped before the tracker: identical estimates.
    let dup = run(NetworkOptions {
        duplicate: 0.2,
        ..Default::default()
    });
    assert!(dup.detections.duplicates > 4000);
    assert_eq!(dup.landing_rmse_m, clean.landing_rmse_m);
    // Held back 5 ms (inside the 10 ms reorder window): placed, not lost.
    let reordered = run(NetworkOptions {
        reorder: 0.2,
        ..Default::default()
    });
    assert!(reordered.detections.late < 20, "{:?}", reordered.detections);
    within(&clean, &reordered, 0.05, 0.005, "20 % reordered by 5 ms");
    // Held back 30 ms (beyond the window): refused as late, counted.
    let beyond = run(NetworkOptions {
        reorder: 0.2,
        reorder_delay_ns: 30_000_000,
        ..Default::default()
    });
    assert!(beyond.detections.late > 3000, "{:?}", beyond.detections);
    within(&clean, &beyond, 0.10, 0.01, "20 % reordered by 30 ms");
    // 2 ms of jitter.
    let jitter = run(NetworkOptions {
        jitter_ns: 2_000_000,
        ..Default::default()
    });
    within(&clean, &jitter, 0.05, 0.005, "2 ms jitter");
}
