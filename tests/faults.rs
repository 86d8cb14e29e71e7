//! Network faults on the default fixture, against the clean run: the replay
//! completes and the landing error degrades by no more than measured bounds.
//! (Issue #9 adds the session-level faults: a camera dying, a clock jump,
//! false-positive bursts, a bad calibration, a stalled tracker.)

use rig::replay::network::NetworkOptions;
use rig::replay::{run_fast, ReplayOptions};
use rig::results::Results;
use std::path::PathBuf;

fn run(net: NetworkOptions) -> Results {
    let o = ReplayOptions {
        network: net,
        ..ReplayOptions::new(
            &PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/default.mcap"),
        )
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

use rig::session::msgs::{BallDetection, Header};
use rig::session::{Payload, SessionReader, SessionWriter};

/// Rewrites the default fixture through `f` (which may drop, change or add
/// records) into a temporary session.
fn rewrite(
    name: &str,
    mut f: impl FnMut(rig::session::Record) -> Vec<rig::session::Record>,
) -> PathBuf {
    let src = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/default.mcap");
    let dst =
        std::env::temp_dir().join(format!("ballrig-fault-{}-{name}.mcap", std::process::id()));
    let mut r = SessionReader::open(&src).unwrap();
    let mut w = SessionWriter::create(&dst, &r.metadata.clone()).unwrap();
    while let Some(rec) = r.next() {
        for rec in f(rec) {
            w.write_record(&rec).unwrap();
        }
    }
    w.finish().unwrap()
}

fn replay(session: &PathBuf) -> Results {
    let o = ReplayOptions::new(session);
    let r = run_fast(&o, |_| {}).unwrap();
    let _ = std::fs::remove_file(session);
    r
}

const T0: u64 = 1_767_225_600_000_000_000;

#[test]
fn session_faults_degrade_gracefully() {
    let clean = run(NetworkOptions::default());
    // Camera 0 (the one with the most detections) dies 45 s in, mid-session.
    let dead = replay(&rewrite("dead", |rec| match &rec.payload {
        Payload::Detection { camera: 0, .. } if rec.log_time > T0 + 45_000_000_000 => vec![],
        _ => vec![rec],
    }));
    // Measured +3/+20/+20 %: the busiest camera gone for half the session.
    within(&clean, &dead, 0.30, 0.01, "camera 0 dies at 45 s");
    // Camera 2's clock jumps by 2 ms at 30 s.
    let jump = replay(&rewrite("jump", |mut rec| {
        if let Payload::Detection { camera: 2, det } = &mut rec.payload {
            if rec.log_time > T0 + 30_000_000_000 {
                det.header.stamp_ns += 2_000_000;
            }
        }
        vec![rec]
    }));
    // Measured +1/+7/+0 %: 2 ms is ~5 cm of flight, seen by one camera of six.
    within(&clean, &jump, 0.12, 0.01, "camera 2 clock +2 ms");
    // A burst of 10 false positives in 10 ms on camera 1, in every shot's
    // flight (at each first truth bounce).
    let burst = replay(&rewrite("burst", |rec| {
        let mut out = vec![rec.clone()];
        if let Payload::TruthBounce(b) = &rec.payload {
            if b.index == 1 {
                for k in 0..10u64 {
                    let t = rec.log_time + k * 1_000_000;
                    out.push(rig::session::Record {
                        log_time: t + 5_000_000,
                        publish_time: t + 4_000_000,
                        payload: Payload::Detection {
                            camera: 1,
                            det: BallDetection {
                                header: Header::new(t as i64, "camera_1"),
                                frame: 900_000 + k as u32,
                                u: 100.0 + 120.0 * k as f64,
                                v: 80.0 + 90.0 * k as f64,
                                radius: 4.0,
                                confidence: 0.9,
                            },
                        },
                    });
                }
            }
        }
        out
    }));
    assert!(
        burst.detections.gated >= clean.detections.gated + 150,
        "the burst is gated: {:?}",
        burst.detections
    );
    // Measured +0/+4/+2 %.
    within(
        &clean,
        &burst,
        0.10,
        0.01,
        "10 false positives in 10 ms per shot",
    );
    // Camera 3's recorded calibration off by 2 degrees (about its optical axis).
    let tilted =
        replay(&rewrite("tilt", |mut rec| {
            if let Payload::Tf(tf) = &mut rec.payload {
                for t in tf
                    .transforms
                    .iter_mut()
                    .filter(|t| t.child_frame_id == "camera_3")
                {
                    let [x, y, z, w] = t.rotation;
                    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                        w, x, y, z,
                    ));
                    let q2 = q * nalgebra::UnitQuaternion::from_scaled_axis(
                        nalgebra::Vector3::new(0.0, 0.0, 2f64.to_radians()),
                    );
                    t.rotation = [q2.i, q2.j, q2.k, q2.w];
                }
            }
            vec![rec]
        }));
    // Measured +7/+27/+39 % (0.046 -> 0.064 m): the robust kernel bounds a
    // bad camera's pull, it does not remove it (issue #8 names and excludes it).
    within(
        &clean,
        &tilted,
        0.40,
        0.02,
        "camera 3 calibration off by 2 deg",
    );
    println!(
        "suspects: clean {:?}, tilted {:?}; camera 3 {:?}",
        clean.suspect_cameras,
        tilted.suspect_cameras,
        tilted.camera_residuals_px.get("3")
    );
    assert!(
        clean.suspect_cameras.is_empty(),
        "{:?}",
        clean.camera_residuals_px
    );
    assert_eq!(
        tilted.suspect_cameras,
        vec![3],
        "the bad camera is named: {:?}",
        tilted.camera_residuals_px
    );
}

/// A camera with an absurd but finite calibration (fx = fy = 1e308, or a
/// distortion coefficient of 1e300) is refused by the reader and left out:
/// the other five cameras carry the shots, as when a camera is missing.
#[test]
fn an_absurd_calibration_is_refused_and_that_camera_left_out() {
    let clean = run(NetworkOptions::default());
    let absurd = |name: &str, f: fn(&mut rig::session::msgs::CameraInfo)| {
        let path = rewrite(name, move |mut rec| {
            if let Payload::CameraInfo { camera: 3, info } = &mut rec.payload {
                f(info);
            }
            vec![rec]
        });
        let mut r = SessionReader::open(&path).unwrap();
        while r.next().is_some() {}
        let bad = r.problems.count(rig::session::ProblemKind::BadCalibration);
        assert_eq!(bad, 1, "{name}: {}", r.problems);
        assert!(!r.cameras().contains_key(&3), "{name}: camera 3 kept");
        // Six ball cameras and the pose camera, less camera 3.
        assert_eq!(r.cameras().len(), 6);
        replay(&path)
    };
    for (name, res) in [
        (
            "focal 1e308",
            absurd("focal", |i| {
                i.k[0] = 1e308;
                i.k[4] = 1e308;
            }),
        ),
        ("distortion 1e300", absurd("distortion", |i| i.d[0] = 1e300)),
    ] {
        // Measured: second landing 0.888 / 0.345 / 0.046 -> 0.875 / 0.304 /
        // 0.040 m, first landing stage 4 0.0087 -> 0.0118 m, as with camera
        // 3 gone (it was 11.2 m with the absurd camera used). Bounds: the
        // 30 % a lost camera may cost, and 0.015 m (3 mm over the measured).
        within(&clean, &res, 0.30, 0.01, name);
        let (a, b) = (
            clean.landing_rmse_m.first.mean[3].unwrap(),
            res.landing_rmse_m.first.mean[3].unwrap(),
        );
        println!("{name}: first landing stage 4: clean {a:.4} m, refused camera {b:.4} m");
        assert!(b < 0.015, "{name}: {a} -> {b}");
    }
}
