//! The factor-graph tracker on the default fixture: the incremental
//! smoother agrees with the batch smoother, the per-detection path
//! allocates nothing, the same options give the same estimates, and each
//! shot gets one track.

use ballrig_estimator::camera::Camera;
use ballrig_estimator::fg::arrow::COURT;
use ballrig_estimator::fg::batch::{self, BatchConfig};
use ballrig_estimator::fg::FgTracker;
use ballrig_estimator::physics::HZ;
use ballrig_estimator::tracker::{Detection, Outcome, SpinPrior, Tracker};
use rig::drive::SpinPriorMode;
use rig::replay::network::NetworkOptions;
use rig::replay::schedule::{Kind, Schedule};
use rig::replay::{collect_tracks, run_fast, EstimatorKind, ReplayOptions};
use rig::results::TruthKind;
use rig::session::calibration::read_cameras;
use rig::session::SessionReader;
use rig::truth::SessionTruth;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};

fn fixture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/default.mcap")
}

fn opts(spin: SpinPriorMode) -> ReplayOptions {
    ReplayOptions {
        spin_prior: spin,
        ..ReplayOptions::new(&fixture())
    }
}

// Counts allocations made by the thread that asks for it.
struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);
thread_local! {
    static COUNT_HERE: Cell<bool> = const { Cell::new(false) };
}
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if COUNT_HERE.with(|c| c.get()) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if COUNT_HERE.with(|c| c.get()) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(p, l, n) }
    }
}
#[global_allocator]
static GLOBAL: Counting = Counting;

/// Worst final differences (L m, V m/s, W Hz) between the incremental
/// smoother and the batch smoother over the fixture's tracks.
fn agreement(spin: SpinPriorMode) -> (f64, f64, f64) {
    let (_, tracks, cams) = collect_tracks(&opts(spin)).unwrap();
    let all = ballrig_estimator::camera::by_id(&cams);
    let model = opts(spin).fg.model;
    let mut worst = (0.0f64, 0.0f64, 0.0f64);
    let mut worst_court = 0.0f64;
    let mut compared = 0;
    for t in tracks.iter().filter(|t| t.nodes.len() > 200) {
        // The court's prior the track started from: the flights before
        // it taught the graph (the court is learned by default).
        let b = batch::solve_with_court(
            &t.nodes,
            t.spins,
            &all,
            &model,
            t.spin_mean,
            t.spin_sigma,
            Some(&t.court),
            &BatchConfig::default(),
        )
        .unwrap();
        // The record keeps the track-start fit the first state's prior is
        // centred on (a cross-check must use it): not the refined state,
        // but near it.
        let moved = t.start - t.nodes[0].x;
        assert!(moved.norm() > 0.0, "start is the refined state");
        assert!(moved.fixed_rows::<3>(0).norm() < 0.5, "start {moved}");
        let (inc, bat) = (t.nodes.last().unwrap(), b.nodes.last().unwrap());
        let dl = (inc.l() - bat.l()).norm();
        let dv = (inc.v() - bat.v()).norm();
        let dw: Vec<f64> = (0..=inc.seg as usize)
            .map(|s| (t.spins[s] - b.spins[s]).norm() / HZ)
            .collect();
        let dc = (t.spins[COURT] - b.spins[COURT]).amax();
        println!("{:?} prior, track of {} states: final dL {:.2} mm, dV {:.2} cm/s, dW per segment {dw:.3?} Hz, court {dc:.5}", spin, t.nodes.len(), dl * 1e3, dv * 1e2);
        worst_court = worst_court.max(dc);
        worst = (
            worst.0.max(dl),
            worst.1.max(dv),
            dw.iter().fold(worst.2, |m, &x| m.max(x)),
        );
        compared += 1;
    }
    println!(
        "{spin:?} prior, worst over {compared} tracks: dL {:.2} mm, dV {:.2} cm/s, dW {:.3} Hz",
        worst.0 * 1e3,
        worst.1 * 1e2,
        worst.2
    );
    assert!(compared >= 18, "{compared} long tracks");
    println!("{spin:?} prior: learned court constants within {worst_court:.5} of the batch's");
    assert!(worst_court < COURT_AGREES, "court {worst_court}");
    worst
}

/// How far (in e0, e1 or mu) the incremental smoother's learned court may
/// end from the batch smoother's over the same flight and prior
/// (measured 0.0004 with either prior).
const COURT_AGREES: f64 = 0.002;

#[test]
fn incremental_smoother_agrees_with_the_batch_smoother() {
    // Final L, V within 1 cm and 5 cm/s, W within 1 Hz, with either prior.
    let (dl, dv, dw) = agreement(SpinPriorMode::Label);
    assert!(dl < 0.01 && dv < 0.05 && dw < 1.0, "{dl} {dv} {dw}");
    // With no prior the first states are marginalised while W is still
    // near zero, where the lift's 1/(1+2S) is twice its value at 50 Hz;
    // without re-folding them at the current spin (smoother.rs, Refold)
    // W_0 ends up to 2.9 Hz from the batch's.
    let (dl, dv, dw) = agreement(SpinPriorMode::None);
    assert!(dl < 0.01 && dv < 0.05 && dw < 1.0, "{dl} {dv} {dw}");
}

#[test]
fn one_track_per_shot_and_no_resets() {
    let (r, tracks, _) = collect_tracks(&opts(SpinPriorMode::None)).unwrap();
    let long = tracks.iter().filter(|t| t.nodes.len() > 200).count();
    assert_eq!(long, 20, "{} tracks, {} long", tracks.len(), long);
    assert!(r.track_resets.is_empty(), "{:?}", r.track_resets);
    assert_eq!(r.shots, 20);
    assert_eq!(r.detections.rejected, 0);
}

#[test]
fn the_same_options_give_the_same_estimates() {
    let trace = || {
        let mut v = Vec::new();
        run_fast(&opts(SpinPriorMode::Label), |e| {
            if let Some(est) = e.fed().and_then(|p| p.estimate) {
                v.push((
                    e.delivery().expect("a detection's").seq,
                    est.state.p,
                    est.state.v,
                    est.first.map(|l| l.p),
                    est.second.map(|l| l.p),
                ));
            }
        })
        .unwrap();
        v
    };
    let (a, b) = (trace(), trace());
    assert!(a.len() > 20_000);
    assert!(a == b, "two fast replays differ");
}

/// The fixture's detections in arrival order, each with its index, and
/// where its shots start (index of the next detection, contact time).
type Shots = Vec<(usize, f64)>;
fn fixture_detections() -> (Vec<Camera>, Vec<(usize, Detection)>, Shots) {
    let cams = read_cameras(&fixture()).unwrap();
    let truth = SessionTruth::read(&fixture()).unwrap();
    let mut sched = Schedule::new(
        SessionReader::open(&fixture()).unwrap(),
        truth.epoch_ns,
        NetworkOptions::default(),
    );
    let mut dets = Vec::new();
    let mut shots = Vec::new();
    while let Some(d) = sched.next() {
        match d.kind {
            Kind::Detection {
                camera,
                stamp,
                u,
                v,
                ..
            } => dets.push((
                dets.len(),
                Detection {
                    camera,
                    t: stamp.secs(),
                    px: [u, v],
                },
            )),
            Kind::Shot { contact, .. } => shots.push((dets.len(), contact.secs())),
            Kind::Pose { .. } => {}
        }
    }
    (cams, dets, shots)
}

#[test]
fn the_per_detection_path_allocates_nothing_once_a_shot_is_under_way() {
    let (cams, dets, shots) = fixture_detections();
    let mut tr = FgTracker::new(&cams, opts(SpinPriorMode::None).fg);
    let mut used_since_start = 0;
    let mut measured = 0;
    let mut next_shot = 0;
    for (i, d) in &dets {
        while next_shot < shots.len() && shots[next_shot].0 == *i {
            tr.start_shot(shots[next_shot].1, SpinPrior::none());
            used_since_start = 0;
            next_shot += 1;
        }
        // Measure once a track stands and has run a while (its buffers are
        // at their working size).
        let measure = tr.tracking() && used_since_start > 50;
        COUNT_HERE.with(|c| c.set(measure));
        let out = tr.feed(d);
        let _ = tr.estimate();
        COUNT_HERE.with(|c| c.set(false));
        if measure {
            measured += 1;
        }
        if out == Outcome::Used {
            used_since_start += 1;
        }
    }
    assert!(measured > 15_000, "measured {measured} detections");
    assert_eq!(
        ALLOCS.load(Ordering::Relaxed),
        0,
        "allocations on the per-detection path"
    );
}

#[test]
fn the_deferred_refolds_change_no_estimate_whoever_runs_them() {
    // `idle` after each statement (as the replays and the service call it)
    // or never (the next feed catches up): the same estimates, detection
    // for detection, and re-folds did happen.
    let (cams, dets, shots) = fixture_detections();
    let run = |idle: bool| {
        let mut tr = FgTracker::new(&cams, opts(SpinPriorMode::None).fg);
        let mut next_shot = 0;
        let mut out = Vec::with_capacity(dets.len());
        for (i, d) in &dets {
            while next_shot < shots.len() && shots[next_shot].0 == *i {
                tr.start_shot(shots[next_shot].1, SpinPrior::none());
                next_shot += 1;
            }
            tr.feed(d);
            out.push(tr.estimate().map(|e| {
                (
                    e.state.p,
                    e.state.v,
                    e.first.map(|l| l.p),
                    e.second.map(|l| l.p),
                )
            }));
            if idle {
                tr.idle();
            }
        }
        (out, tr.refolds())
    };
    let ((a, ra), (b, rb)) = (run(true), run(false));
    assert!(a.iter().flatten().count() > 20_000);
    assert!(ra > 100 && ra == rb, "re-folds {ra} and {rb}");
    assert!(a == b, "estimates differ with and without idle()");
}

#[test]
fn every_tracker_refuses_bad_detections_without_feeding_them() {
    use ballrig_estimator::tracker::Refusal;
    let cams = read_cameras(&fixture()).unwrap();
    let o = opts(SpinPriorMode::None);
    for kind in [EstimatorKind::Fg, EstimatorKind::Ekf, EstimatorKind::Aekf] {
        let mut t = rig::drive::make_tracker(kind, &cams, o.fg, o.baseline);
        let d = |camera: u8, px: [f64; 2]| Detection { camera, t: 1.0, px };
        assert_eq!(
            t.feed(&d(0, [f64::NAN, 3.0])),
            Outcome::Refused(Refusal::NonFinite),
            "{kind:?}"
        );
        assert_eq!(
            t.feed(&d(0, [3.0, f64::INFINITY])),
            Outcome::Refused(Refusal::NonFinite)
        );
        assert_eq!(
            t.feed(&d(42, [3.0, 3.0])),
            Outcome::Refused(Refusal::UnknownCamera)
        );
        assert_eq!(
            t.feed(&d(0, [-5.0, 3.0])),
            Outcome::Refused(Refusal::OutsideImage)
        );
        assert_eq!(
            t.feed(&d(0, [3.0, 5000.0])),
            Outcome::Refused(Refusal::OutsideImage)
        );
        assert!(
            t.estimate().is_none(),
            "{kind:?}: nothing reached the estimator"
        );
        t.start_shot(2.0, SpinPrior::none());
        assert_eq!(
            t.feed(&d(0, [700.0, 500.0])),
            Outcome::Late,
            "{kind:?}: before the shot"
        );
    }
}

#[test]
fn the_factor_graph_beats_both_baselines_on_the_second_landing_at_stages_2_to_4() {
    let run = |kind| {
        let o = ReplayOptions {
            estimator: kind,
            ..opts(SpinPriorMode::None)
        };
        run_fast(&o, |_| {}).unwrap()
    };
    let (fg, ekf, aekf) = (
        run(EstimatorKind::Fg),
        run(EstimatorKind::Ekf),
        run(EstimatorKind::Aekf),
    );
    for r in [&ekf, &aekf] {
        assert_eq!(r.shots, 20, "{}", r.estimator);
        assert!(
            r.detections.used > 10_000,
            "{}: {:?}",
            r.estimator,
            r.detections
        );
    }
    for s in 1..4 {
        let f = fg.landing_rmse_m.second.mean[s].unwrap();
        let e = ekf.landing_rmse_m.second.mean[s].unwrap();
        let a = aekf.landing_rmse_m.second.mean[s].unwrap();
        println!("stage {}: fg {f:.3} m, ekf {e:.3} m, aekf {a:.3} m", s + 1);
        assert!(f < e && f < a, "stage {}: fg {f} ekf {e} aekf {a}", s + 1);
    }
}

#[test]
fn a_session_without_truth_is_scored_against_hindsight_truth_when_asked() {
    use rig::session::{Payload, SessionWriter};
    // The default fixture with its truth and shot events removed, as a
    // field recording would be.
    let bare = std::env::temp_dir().join(format!("ballrig-bare-{}.mcap", std::process::id()));
    let mut r = SessionReader::open(&fixture()).unwrap();
    let mut meta = std::collections::BTreeMap::new();
    meta.insert("source".to_string(), "field".to_string());
    let mut w = SessionWriter::create(&bare, &meta).unwrap();
    while let Some(rec) = r.next() {
        let (l, p) = (rec.log_time, rec.publish_time);
        match &rec.payload {
            Payload::Detection { camera, det } => w
                .write(&format!("/camera_{camera}/ball"), l, p, det)
                .unwrap(),
            Payload::CameraInfo { camera, info } => w
                .write(
                    &format!("/camera_{camera}/camera_info"),
                    l,
                    p,
                    info.as_ref(),
                )
                .unwrap(),
            Payload::Tf(tf) => w.write("/tf_static", l, p, tf).unwrap(),
            _ => {}
        }
    }
    w.finish().unwrap();
    let with_truth = run_fast(&opts(SpinPriorMode::None), |_| {}).unwrap();
    // Hindsight truth only when asked: by default a session without truth
    // is scored against observed truth (tests/replay.rs grades that).
    let bare_opts = ReplayOptions {
        session: bare.clone(),
        truth: rig::results::TruthChoice::Hindsight,
        ..opts(SpinPriorMode::None)
    };
    let hind = run_fast(&bare_opts, |_| {}).unwrap();
    let (ht, kind) = rig::replay::truth_for(&bare_opts).unwrap();
    let (_, default_kind) = rig::replay::truth_for(&ReplayOptions {
        truth: rig::results::TruthChoice::Auto,
        ..bare_opts.clone()
    })
    .unwrap();
    let _ = std::fs::remove_file(&bare);
    assert_eq!(
        (with_truth.truth, hind.truth, kind, default_kind),
        (
            TruthKind::Session,
            TruthKind::Hindsight,
            TruthKind::Hindsight,
            TruthKind::Observed
        )
    );
    assert_eq!(hind.shots, 20, "every flight found without /shots");
    // Hindsight bounces (the batch smoother's) against the real ones.
    let real = SessionTruth::read(&fixture()).unwrap();
    let mut d = Vec::new();
    for (h, r) in ht.order.iter().zip(&real.order) {
        for k in 0..2 {
            if let (Some(a), Some(b)) = (ht.shots[h].bounces[k], real.shots[r].bounces[k]) {
                d.push(((a - b).xy()).norm());
            }
        }
    }
    let mean = d.iter().sum::<f64>() / d.len() as f64;
    let max = d.iter().copied().fold(0.0, f64::max);
    println!(
        "hindsight bounces vs truth over {} bounces: mean {:.3} m, max {:.3} m",
        d.len(),
        mean,
        max
    );
    for s in 0..4 {
        println!(
            "second landing stage {}: against the session's truth {:.3} m, against hindsight {:.3} m",
            s + 1,
            with_truth.landing_rmse_m.second.mean[s].unwrap(),
            hind.landing_rmse_m.second.mean[s].unwrap()
        );
    }
    // Every first bounce; second bounces past x = 15 m end the track first.
    assert!(d.len() >= 20, "{} bounces matched", d.len());
    assert!(mean < 0.05 && max < 0.25, "mean {mean}, max {max}");
}
