//! `ballrig calibrate` on a simulated session whose recorded calibration
//! is off: camera 3 turned 2 degrees about its optical axis and camera 1
//! moved 15 cm. The refined session's cameras are back near the truth, the
//! leave-one-out residuals drop to the pixel noise, the court plane is
//! found level at z = 0, and the landing error with the refined
//! calibration is no worse than with the true one by more than a little.

use rig::replay::{run_fast, ReplayOptions};
use rig::session::calibration::read_cameras;
use rig::session::{Payload, SessionReader, SessionWriter};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ballrig-calibrate-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn default_fixture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/default.mcap")
}

/// The default fixture with camera 3 turned and camera 1 moved.
fn miscalibrated(name: &str) -> PathBuf {
    let src = default_fixture();
    let bad = tmp(name);
    let mut r = SessionReader::open(&src).unwrap();
    let mut w = SessionWriter::create(&bad, &r.metadata.clone()).unwrap();
    while let Some(mut rec) = r.next() {
        if let Payload::Tf(tf) = &mut rec.payload {
            for t in &mut tf.transforms {
                if t.child_frame_id == "camera_3" {
                    let [x, y, z, w] = t.rotation;
                    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                        w, x, y, z,
                    ));
                    let q2 = q * nalgebra::UnitQuaternion::from_scaled_axis(
                        nalgebra::Vector3::new(0.0, 0.0, 2f64.to_radians()),
                    );
                    t.rotation = [q2.i, q2.j, q2.k, q2.w];
                }
                if t.child_frame_id == "camera_1" {
                    t.translation[0] += 0.15;
                }
            }
        }
        w.write_record(&rec).unwrap();
    }
    w.finish().unwrap();
    bad
}

/// The default fixture with each listed camera's stamps moved by its ms
/// (a clock that far ahead), poses as recorded.
fn clocks_off(name: &str, shifts: &[(u8, f64)]) -> PathBuf {
    let out = tmp(name);
    let mut r = SessionReader::open(&default_fixture()).unwrap();
    let mut w = SessionWriter::create(&out, &r.metadata.clone()).unwrap();
    while let Some(mut rec) = r.next() {
        if let Payload::Detection { camera, det } = &mut rec.payload {
            if let Some((_, ms)) = shifts.iter().find(|(c, _)| c == camera) {
                det.header.stamp_ns += (ms * 1e6).round() as i64;
            }
        }
        w.write_record(&rec).unwrap();
    }
    w.finish().unwrap();
    out
}

/// Each camera's clock offset in the default fixture (ms), as the
/// simulator drew it: the fixture made again by its command
/// (fixtures/README.md, byte-identical, tests/foundation.rs) with its report.
fn simulated_clock_offsets_ms() -> BTreeMap<String, f64> {
    let (out, json) = (tmp("again.mcap"), tmp("again.json"));
    let o = Command::new(env!("CARGO_BIN_EXE_ballrig"))
        .args([
            "simulate",
            "--shots",
            "20",
            "--seed",
            "1",
            "--profile",
            "competitive",
        ])
        .arg("--out")
        .arg(&out)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    rep["cameras"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(id, c)| {
            (
                format!("camera_{id}"),
                c["clock_offset_us"].as_f64().unwrap() / 1e3,
            )
        })
        .collect()
}

/// Each ball camera's leave-one-out median (px) with the true calibration
/// (calibrate's "before" on the fixture itself, nothing refined).
fn true_calibrations_loo() -> BTreeMap<String, f64> {
    let json = tmp("true-loo.json");
    let rep = calibrate(
        &default_fixture(),
        &tmp("true-loo.mcap"),
        &[
            "--rounds",
            "0",
            "--no-bundle",
            "--json",
            json.to_str().unwrap(),
        ],
    );
    rep["cameras"]
        .as_object()
        .unwrap()
        .iter()
        .filter_map(|(n, c)| Some((n.clone(), c["before"]["median"].as_f64()?)))
        .collect()
}

/// Runs `ballrig calibrate BAD --out OUT ARGS` (ARGS with `--json FILE`)
/// and returns its report.
fn calibrate(bad: &Path, out: &Path, args: &[&str]) -> serde_json::Value {
    let o = Command::new(env!("CARGO_BIN_EXE_ballrig"))
        .arg("calibrate")
        .arg(bad)
        .arg("--out")
        .arg(out)
        .args(args)
        .output()
        .unwrap();
    println!("{}", String::from_utf8_lossy(&o.stdout));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let json = args[args.iter().position(|a| *a == "--json").unwrap() + 1];
    serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap()
}

/// Each ball camera's median distance (px) between its detections and the
/// ball's true pixel: `/truth/ball` (500 Hz, Hermite-interpolated to the
/// detection's stamp) through the cameras recorded in `cameras`, projected
/// here from the definitions (ROS's `plumb_bob` and the `/tf_static`
/// transform world <- camera_N), not with the rig's camera model, so the
/// figure shares no code with calibrate's leave-one-out. Detections more
/// than 2 ms from a truth sample (false positives between shots) are left
/// out.
fn truth_residual_medians(truth: &Path, cameras: &Path) -> BTreeMap<String, f64> {
    type Cam = (
        nalgebra::UnitQuaternion<f64>,
        nalgebra::Vector3<f64>,
        [f64; 9],
        Vec<f64>,
    );
    let mut cams: BTreeMap<u8, Cam> = BTreeMap::new();
    let (mut infos, mut poses) = (BTreeMap::new(), BTreeMap::new());
    let mut r = SessionReader::open(cameras).unwrap();
    while let Some(rec) = r.next() {
        match rec.payload {
            Payload::CameraInfo { camera, info } => {
                infos.insert(camera, (info.k, info.d.clone()));
            }
            Payload::Tf(tf) => {
                for t in tf.transforms {
                    let n: u8 = t
                        .child_frame_id
                        .trim_start_matches("camera_")
                        .parse()
                        .unwrap();
                    let [x, y, z, w] = t.rotation;
                    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                        w, x, y, z,
                    ));
                    poses.insert(n, (q, nalgebra::Vector3::from(t.translation)));
                }
            }
            _ => {}
        }
    }
    for (n, (k, d)) in infos {
        let (q, c) = poses[&n];
        cams.insert(n, (q, c, k, d));
    }
    let project = |(q, c, k, d): &Cam, p: nalgebra::Vector3<f64>| -> Option<[f64; 2]> {
        let x = q.inverse() * (p - c);
        if x.z <= 0.1 {
            return None;
        }
        let (a, b) = (x.x / x.z, x.y / x.z);
        let r2 = a * a + b * b;
        let dd = |i: usize| d.get(i).copied().unwrap_or(0.0);
        let radial = 1.0 + dd(0) * r2 + dd(1) * r2 * r2 + dd(4) * r2 * r2 * r2;
        let xd = a * radial + 2.0 * dd(2) * a * b + dd(3) * (r2 + 2.0 * a * a);
        let yd = b * radial + dd(2) * (r2 + 2.0 * b * b) + 2.0 * dd(3) * a * b;
        Some([k[0] * xd + k[2], k[4] * yd + k[5]])
    };
    let mut states: Vec<(i64, [f64; 3], [f64; 3])> = Vec::new();
    let mut dets: Vec<(u8, i64, [f64; 2])> = Vec::new();
    let mut r = SessionReader::open(truth).unwrap();
    while let Some(rec) = r.next() {
        match rec.payload {
            Payload::TruthBall(b) => states.push((b.header.stamp_ns, b.position, b.velocity)),
            Payload::Detection { camera, det } => {
                dets.push((camera, det.header.stamp_ns, [det.u, det.v]))
            }
            _ => {}
        }
    }
    states.sort_by_key(|s| s.0);
    let mut per: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for (camera, t, uv) in dets {
        let i = states.partition_point(|s| s.0 <= t);
        if i == 0 || i == states.len() {
            continue;
        }
        let ((t0, p0, v0), (t1, p1, v1)) = (states[i - 1], states[i]);
        if t1 - t0 > 2_000_000 {
            continue;
        }
        // Cubic Hermite on [t0, t1] from positions and velocities.
        let h = (t1 - t0) as f64 * 1e-9;
        let s = (t - t0) as f64 / (t1 - t0) as f64;
        let (h00, h10) = (
            2.0 * s.powi(3) - 3.0 * s * s + 1.0,
            s.powi(3) - 2.0 * s * s + s,
        );
        let (h01, h11) = (-2.0 * s.powi(3) + 3.0 * s * s, s.powi(3) - s * s);
        let p = nalgebra::Vector3::from_fn(|j, _| {
            h00 * p0[j] + h10 * h * v0[j] + h01 * p1[j] + h11 * h * v1[j]
        });
        if let Some(px) = cams.get(&camera).and_then(|c| project(c, p)) {
            per.entry(format!("camera_{camera}"))
                .or_default()
                .push((px[0] - uv[0]).hypot(px[1] - uv[1]));
        }
    }
    per.into_iter()
        .map(|(n, mut v)| {
            v.sort_by(f64::total_cmp);
            (n, v[v.len() / 2])
        })
        .collect()
}

fn every_camera_within(rep: &serde_json::Value, px: f64) {
    for (name, c) in rep["cameras"].as_object().unwrap() {
        if name == "camera_6" {
            // The pose camera (the fixture's `pose_camera`) sees no ball.
            assert_eq!(c["after"]["n"], 0, "{name}");
            continue;
        }
        assert!(
            c["after"]["n"].as_u64().unwrap() > 100,
            "{name}: {}",
            c["after"]
        );
        let after = c["after"]["median"].as_f64().unwrap();
        assert!(after <= px, "{name}: leave-one-out median {after} px after");
    }
}

/// The miscalibrated fixture calibrated with no options (and its
/// residuals), once for the tests that read it: its report, the input and
/// the output.
fn default_calibration() -> &'static (serde_json::Value, PathBuf, PathBuf) {
    static C: std::sync::OnceLock<(serde_json::Value, PathBuf, PathBuf)> =
        std::sync::OnceLock::new();
    C.get_or_init(|| {
        let bad = miscalibrated("bad.mcap");
        let out = tmp("refined.mcap");
        let json = tmp("report.json");
        let rep = calibrate(
            &bad,
            &out,
            &[
                "--json",
                json.to_str().unwrap(),
                "--residuals",
                tmp("residuals.csv").to_str().unwrap(),
            ],
        );
        (rep, bad, out)
    })
}

#[test]
fn a_miscalibrated_session_is_refined_back_to_its_truth() {
    let src = default_fixture();
    let (rep, bad, out) = default_calibration();
    let (rep, bad, out) = (rep.clone(), bad.clone(), out.clone());
    every_camera_within(&rep, 2.0);
    // The residuals file holds the detections the "after" figures are of.
    let csv = std::fs::read_to_string(tmp("residuals.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("camera,t_s,u,v,u_loo,v_loo,du_px_s,dv_px_s")
    );
    let mut per_cam: std::collections::BTreeMap<String, Vec<f64>> = Default::default();
    for l in lines {
        let f: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
        per_cam
            .entry(format!("camera_{}", f[0]))
            .or_default()
            .push((f[2] - f[4]).hypot(f[3] - f[5]));
    }
    for (name, v) in &mut per_cam {
        let c = &rep["cameras"][name.as_str()]["after"];
        assert_eq!(v.len() as u64, c["n"].as_u64().unwrap(), "{name}");
        v.sort_by(f64::total_cmp);
        let med = v[((v.len() - 1) as f64 * 0.5).round() as usize];
        let want = c["median"].as_f64().unwrap();
        assert!((med - want).abs() < 0.01, "{name}: {med} vs {want}");
    }
    // Calibrate's leave-one-out against the simulated truth (each
    // detection's true pixel, through the true, the miscalibrated and the
    // refined cameras).
    let through_true = truth_residual_medians(&src, &src);
    let through_bad = truth_residual_medians(&src, &bad);
    let through_refined = truth_residual_medians(&src, &out);
    for (name, c) in rep["cameras"].as_object().unwrap() {
        let Some(t) = through_true.get(name) else {
            continue;
        };
        let (b, a) = (
            c["before"]["median"].as_f64().unwrap(),
            c["after"]["median"].as_f64().unwrap(),
        );
        println!(
            "{name}: truth residual through the true / miscalibrated / refined cameras {t:.3} / {:.3} / {:.3} px; leave-one-out before {b:.3}, after {a:.3} px",
            through_bad[name], through_refined[name]
        );
        // The projection written here agrees with the simulator: pixel
        // noise of 1 px (a median of 1.18 px) plus the cameras' clock
        // offsets. Measured 1.22-1.62 px.
        assert!((1.0..1.8).contains(t), "{name}: {t} px through the truth");
        // What calibrate reports before is what the miscalibration does to
        // the true pixels: camera 3 turned 2 deg, 8.13 px against 8.28
        // (2 %); camera 1 moved 15 cm, 2.13 against 1.94 (10 %; the other
        // cameras' triangulation adds to it). Bounds 8 % and 20 %.
        let rel = (b - through_bad[name]).abs() / through_bad[name];
        match name.as_str() {
            "camera_3" => assert!(rel < 0.08, "{name}: {b} vs {}", through_bad[name]),
            "camera_1" => assert!(rel < 0.20, "{name}: {b} vs {}", through_bad[name]),
            _ => {}
        }
        // After: the refined cameras put the true ball no further than
        // the true cameras do, less 0.4 px (camera 3, its clock offset
        // absorbed) to 0.01 px more; bound 0.1 px more. Calibrate's own
        // figure is within 0.1 px of that, bound 0.2.
        let r = through_refined[name];
        assert!(
            r < t + 0.1,
            "{name}: {r} px through the refined cameras, {t} the true"
        );
        assert!(
            (a - r).abs() < 0.2,
            "{name}: leave-one-out {a} px, truth {r} px"
        );
    }
    let before3 = rep["cameras"]["camera_3"]["before"]["median"]
        .as_f64()
        .unwrap();
    assert!(before3 > 5.0, "the 2 degrees show: {before3} px");
    // The simulated court is z = 0: the plane is found level, at 0. Its
    // fitted tilt (0.06 deg, 2.6 standard errors) is not resolved by the
    // bounces, so the world is not turned to it, only moved in height.
    assert!(
        rep["plane_tilt_deg"].as_f64().unwrap() < 0.2,
        "{}",
        rep["plane_tilt_deg"]
    );
    assert_eq!(
        rep["plane_tilt_levelled"], false,
        "{}",
        rep["plane_tilt_sigmas"]
    );
    assert!(
        rep["plane_height_m"].as_f64().unwrap().abs() < 0.005,
        "{}",
        rep["plane_height_m"]
    );
    // The rig's horizontal position and heading are held by the cameras
    // that agree with the record: the moved camera is named, the turned
    // one is not (its centre did not move).
    let g = &rep["gauge"];
    assert_eq!(
        g["moved_from_record"],
        serde_json::json!(["camera_1"]),
        "{g}"
    );
    assert_eq!(g["held_by"].as_array().unwrap().len(), 5, "{g}");
    // Cameras back near the truth (the simulator's calibration), to the
    // issue's 0.1 deg and 3 cm. Measured 0.012-0.061 deg and 1.0-2.2 cm
    // for every camera (camera 1, moved 15 cm, back to 1.6 cm).
    let truth = read_cameras(&src).unwrap();
    let refined = read_cameras(&out).unwrap();
    for (t, c) in truth.iter().zip(&refined).filter(|(t, _)| t.id < 6) {
        let deg = t.rotation.angle_to(&c.rotation).to_degrees();
        let m = (t.center - c.center).norm();
        println!("camera {}: {deg:.4} deg, {:.4} m from the truth", c.id, m);
        assert!(
            deg < 0.1 && m < 0.03,
            "camera {}: {deg:.3} deg, {m:.3} m from the truth",
            c.id
        );
    }
    // The old calibration is kept in the metadata.
    let meta = SessionReader::open(&out).unwrap().metadata;
    assert!(meta["calibration_previous"].contains("camera_3"));
    // And the tracker is as good with it as with the truth.
    let clean = run_fast(&ReplayOptions::new(&src), |_| {}).unwrap();
    let fixed = run_fast(&ReplayOptions::new(&out), |_| {}).unwrap();
    let (a, b) = (
        clean.landing_rmse_m.second.mean[2].unwrap(),
        fixed.landing_rmse_m.second.mean[2].unwrap(),
    );
    assert!(
        b < a * 1.15 + 0.01,
        "second landing stage 3: {b:.3} vs {a:.3} m"
    );
}

#[test]
fn reconciling_against_the_other_cameras_views_also_refines_it() {
    // `--reconcile` (the real recording's camera groups disagree) must not
    // cost a consistent rig its calibration.
    let bad = miscalibrated("bad-reconcile.mcap");
    let json = tmp("reconcile.json");
    let rep = calibrate(
        &bad,
        &tmp("reconciled.mcap"),
        &["--reconcile", "--json", json.to_str().unwrap()],
    );
    every_camera_within(&rep, 2.0);
    let r = &rep["cameras"]["camera_3"];
    assert!(r["before"]["median"].as_f64().unwrap() > 5.0);
    assert!(r["rotation_change_deg"].as_f64().unwrap() > 1.5, "{r}");
}

/// `--focal` estimates what it names (the simulator's focal lengths are
/// the truth), and `--no-level` leaves the recorded frame: the same
/// refinement, not rotated onto the fitted court. (`--time-offsets` is
/// the clock test's, below.)
#[test]
fn focal_and_no_level_do_what_they_say() {
    let bad = miscalibrated("bad-options.mcap");
    let json = tmp("options.json");
    let out = tmp("options.mcap");
    let rep = calibrate(&bad, &out, &["--focal", "--json", json.to_str().unwrap()]);
    every_camera_within(&rep, 2.0);
    let cams = rep["cameras"].as_object().unwrap();
    let seen = |c: &&serde_json::Value| c["after"]["n"].as_u64().unwrap() > 0;
    let focal: Vec<f64> = cams
        .values()
        .filter(seen)
        .map(|c| c["focal_change_pct"].as_f64().unwrap())
        .collect();
    println!("focal changes {focal:?} %");
    assert!(focal.iter().any(|f| *f != 0.0), "no focal length estimated");
    assert!(
        focal.iter().all(|f| f.abs() < 1.0),
        "the true focal lengths stay: {focal:?}"
    );

    let (rep, bad, levelled) = default_calibration();
    let unlevelled = tmp("nolevel.mcap");
    let json3 = tmp("nolevel.json");
    calibrate(
        bad,
        &unlevelled,
        &["--no-level", "--json", json3.to_str().unwrap()],
    );
    let (a, b) = (
        read_cameras(levelled).unwrap(),
        read_cameras(&unlevelled).unwrap(),
    );
    // The bounces do not resolve a tilt here (the real recording's, which
    // they do, is checked in tests/interop/test_calibrate_loo.py): levelling moves the court
    // to z = 0 and nothing else, every camera by the same height, none
    // turned.
    assert_eq!(rep["plane_tilt_levelled"], false);
    let h = rep["plane_height_m"].as_f64().unwrap();
    for (x, y) in a.iter().zip(&b) {
        let d = x.center - y.center;
        println!("camera {}: levelling moved it by {:?} m", x.id, d);
        assert!(
            d.xy().norm() < 1e-9 && (d.z + h).abs() < 1e-9,
            "{d:?} vs {h}"
        );
        assert!(x.rotation.angle_to(&y.rotation) < 1e-9);
    }
}

/// The priors' options weigh the recorded cameras against the flights:
/// beside the default priors (5 deg, 0.5 m, 5 % focal), priors of 0.01 deg
/// and 1 mm leave camera 3 turned and camera 1 moved by most of what was
/// done to them, and a 0.01 % focal prior keeps the focal lengths that
/// `--focal` alone moves. (Thousands of detections a camera still outweigh
/// even these priors a little: camera 3 turns 0.87 deg with them.)
#[test]
fn tight_priors_hold_the_recorded_cameras() {
    let bad = miscalibrated("bad-priors.mcap");
    let run = |name: &str, args: &[&str]| -> serde_json::Value {
        let json = tmp(&format!("{name}.json"));
        calibrate(
            &bad,
            &tmp(&format!("{name}.mcap")),
            // Three rounds each and no joint adjustment, so that only the
            // rounds' priors differ (the adjustment takes them too, but
            // with every flight's views against them: it turns the held
            // camera 3 from 0.87 to 1.01 deg).
            &[
                args,
                &[
                    "--rounds",
                    "3",
                    "--no-bundle",
                    "--no-level",
                    "--json",
                    json.to_str().unwrap(),
                ],
            ]
            .concat(),
        )
    };
    let free = run("priors-default", &["--focal"]);
    let held = run(
        "priors-held",
        &["--prior-rotation-deg", "0.01", "--prior-center-m", "0.001"],
    );
    let focal = run("priors-focal", &["--focal", "--prior-focal", "0.0001"]);
    let cam = |v: &serde_json::Value, n: &str, k: &str| v["cameras"][n][k].as_f64().unwrap();
    let (r_free, r_held) = (
        cam(&free, "camera_3", "rotation_change_deg"),
        cam(&held, "camera_3", "rotation_change_deg"),
    );
    let (c_free, c_held) = (
        cam(&free, "camera_1", "center_change_m"),
        cam(&held, "camera_1", "center_change_m"),
    );
    println!("camera 3 turned {r_free:.3} / {r_held:.3} deg, camera 1 moved {c_free:.3} / {c_held:.3} m (default / tight priors)");
    // Measured 1.94 vs 0.87 deg and 0.148 vs 0.026 m; bounds half of the
    // default's.
    assert!(
        r_free > 1.5 && r_held < r_free / 2.0,
        "{r_free} vs {r_held} deg"
    );
    assert!(
        c_free > 0.075 && c_held < c_free / 2.0,
        "{c_free} vs {c_held} m"
    );
    // Held cameras explain the detections worse: 3.24 vs 1.31 px.
    let after = |v: &serde_json::Value| {
        v["cameras"]["camera_3"]["after"]["median"]
            .as_f64()
            .unwrap()
    };
    println!(
        "camera 3 after: {:.2} / {:.2} px",
        after(&free),
        after(&held)
    );
    assert!(
        after(&held) > 2.0 * after(&free),
        "{} vs {} px",
        after(&held),
        after(&free)
    );
    let max_focal = |v: &serde_json::Value| {
        v["cameras"]
            .as_object()
            .unwrap()
            .values()
            .map(|c| c["focal_change_pct"].as_f64().unwrap().abs())
            .fold(0.0, f64::max)
    };
    let (f_free, f_held) = (max_focal(&free), max_focal(&focal));
    println!("largest focal change {f_free:.4} / {f_held:.4} % (default / 0.01 % prior)");
    assert!(
        f_held < 0.05 && f_held < f_free / 5.0,
        "{f_free} vs {f_held} %"
    );
}

/// A camera that saw too little of the ball to be resected is named, left
/// as recorded, and calibrate exits 1; the input is untouched and the rest
/// is calibrated.
#[test]
fn a_camera_with_too_few_views_is_named_and_left_as_recorded() {
    let src = default_fixture();
    let thin = tmp("thin.mcap");
    let mut r = SessionReader::open(&src).unwrap();
    let mut w = SessionWriter::create(&thin, &r.metadata.clone()).unwrap();
    let mut kept = 0;
    while let Some(rec) = r.next() {
        if let Payload::Detection { camera: 5, .. } = rec.payload {
            kept += 1;
            if kept > 15 {
                continue;
            }
        }
        w.write_record(&rec).unwrap();
    }
    w.finish().unwrap();
    let before = std::fs::read(&thin).unwrap();
    let (out, json) = (tmp("thin-cal.mcap"), tmp("thin.json"));
    let o = Command::new(env!("CARGO_BIN_EXE_ballrig"))
        .arg("calibrate")
        .arg(&thin)
        .arg("--out")
        .arg(&out)
        // One round is enough to show it (and keeps the test short).
        .args(["--rounds", "1", "--no-bundle", "--json"])
        .arg(&json)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("camera_5: too few views of the ball during the flights"),
        "{err}"
    );
    assert!(!err.contains("camera_0:"), "only camera 5 is named: {err}");
    assert_eq!(
        std::fs::read(&thin).unwrap(),
        before,
        "the input is untouched"
    );
    let rep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let c5 = &rep["cameras"]["camera_5"];
    assert!(c5["left_as_recorded"].is_string(), "{c5}");
    // As recorded, in the recorded world (levelling moves the world, not
    // the calibration).
    assert!(
        c5["rotation_change_deg"].as_f64().unwrap() < 1e-6
            && c5["center_change_m"].as_f64().unwrap() < 1e-6,
        "{c5}"
    );
    assert!(rep["cameras"]["camera_0"]["left_as_recorded"].is_null());
    assert!(out.exists());
}

/// The default fixture with camera 2's clock 2 ms ahead and camera 4's 2
/// ms behind: `--time-offsets` (the clocks settled with the poses held,
/// then the rounds, then the joint adjustment with a clock per camera and
/// each flight's own drag and lift, run again weighing the detections by
/// the noise the first run's residuals show) finds both, measured against
/// the reference camera's (a common offset is not observable), and every
/// camera's leave-one-out is no worse than with the true calibration.
///
/// Measured: the offsets 0.05-0.18 ms from the truth (the simulator's own,
/// 0.2 ms std, plus the 2 ms), each with a std of 0.08 ms by the
/// adjustment's own covariance, and their chi^2 under it 8.8 on 5 degrees
/// of freedom; the poses within 1.3 cm and 0.05 deg of it; the detections'
/// noise by the residuals 0.99 px (the simulator's is 1). Bounds: offsets
/// the 0.2 ms (measured 0.184: these are this fixture's noise, and
/// on a third of other draws of what its cameras saw the largest is more,
/// docs/field.md); the chi^2 below 20.5 (exceeded once in a thousand by
/// noise alone), poses the 0.1 deg and 3 cm, leave-one-out no more
/// than 0.1 px above the true calibration's (measured 0.05-0.27 px below
/// it: the true calibration is scored without the simulator's clock
/// offsets, which the refined one has); the flights' median drag
/// coefficient within 0.02 of the simulator's mean, 0.51 (it draws each
/// shot's from N(0.51, 0.025); the model starts from 0.55; measured
/// 0.521); the measured noise within 0.05 px of the simulator's 1 px.
#[test]
fn clock_offsets_of_two_milliseconds_are_found_with_the_poses() {
    let truth = simulated_clock_offsets_ms();
    let true_loo = true_calibrations_loo();
    let added = [(2u8, 2.0), (4u8, -2.0)];
    let bad = clocks_off("clocks.mcap", &added);
    let (out, json) = (tmp("clocks-refined.mcap"), tmp("clocks.json"));
    let rep = calibrate(
        &bad,
        &out,
        &["--time-offsets", "--json", json.to_str().unwrap()],
    );
    let reference = rep["clock_reference"].as_str().unwrap().to_string();
    let mut checks = Vec::new();
    let want = |name: &str| {
        let id: u8 = name.trim_start_matches("camera_").parse().unwrap();
        let add = added.iter().find(|(c, _)| *c == id).map_or(0.0, |a| a.1);
        truth[name] + add - truth[reference.as_str()]
    };
    for (name, c) in rep["cameras"].as_object().unwrap() {
        if c["after"]["n"].as_u64().unwrap() == 0 {
            continue;
        }
        let (got, w) = (c["clock_offset_ms"].as_f64().unwrap(), want(name));
        let (loo, t) = (c["after"]["median"].as_f64().unwrap(), true_loo[name]);
        println!(
            "{name}: clock {got:+.3} ms, truth {w:+.3} ms (against {reference}); leave-one-out {loo:.3} px, {t:.3} with the true calibration"
        );
        checks.push((name.clone(), got, w, loo, t));
    }
    let sd = &rep["bundle"]["clock_std_ms"];
    println!("the clocks' std by the adjustment's covariance (ms): {sd}");
    let noise = rep["bundle"]["pixel_noise_px"].as_f64().unwrap();
    assert!(
        (noise - 1.0).abs() < 0.05,
        "the detections' noise {noise} px"
    );
    let drag = rep["bundle"]["drag_coefficient"][1].as_f64().unwrap();
    println!("the flights' median drag coefficient {drag:.3}");
    assert!((drag - 0.51).abs() < 0.02, "median C_D {drag}");
    // The errors against the adjustment's own covariance: a bias (model
    // error the covariance does not know of) shows as a large chi^2.
    let cov = &rep["bundle"]["clock_covariance_ms2"];
    let names: Vec<&str> = (cov["cameras"].as_array().unwrap().iter())
        .map(|c| c.as_str().unwrap())
        .collect();
    let m = nalgebra::DMatrix::from_fn(names.len(), names.len(), |i, j| {
        cov["ms2"][i][j].as_f64().unwrap()
    });
    let err = nalgebra::DVector::from_fn(names.len(), |i, _| {
        let c = checks.iter().find(|c| c.0 == names[i]).unwrap();
        c.1 - c.2
    });
    for (i, n) in names.iter().enumerate() {
        let s = sd[n].as_f64().unwrap();
        assert!((m[(i, i)].sqrt() - s).abs() < 1e-9 * s.max(1.0), "{n}");
    }
    let chi2 = err.dot(&(m.clone().cholesky().expect("a covariance").solve(&err)));
    println!(
        "the errors' chi^2 under that covariance: {chi2:.1} on {} degrees of freedom",
        names.len()
    );
    // chi^2 with 5 degrees of freedom exceeds 20.5 once in a thousand.
    assert!(names.len() == 5 && chi2 < 20.5, "chi^2 {chi2}");
    for (name, got, w, loo, t) in checks {
        assert!((got - w).abs() < 0.2, "{name}: {got} ms, truth {w} ms");
        if name != reference {
            let s = sd[name.as_str()].as_f64().unwrap();
            assert!(s > 0.0 && s < 1.0, "{name}: clock std {s} ms");
        }
        assert!(loo < t + 0.1, "{name}: {loo} px, {t} px with the truth");
    }
    let (t, c) = (
        read_cameras(&default_fixture()).unwrap(),
        read_cameras(&out).unwrap(),
    );
    for (t, c) in t.iter().zip(&c).filter(|(t, _)| t.id < 6) {
        let deg = t.rotation.angle_to(&c.rotation).to_degrees();
        let m = (t.center - c.center).norm();
        println!("camera {}: {deg:.4} deg, {m:.4} m from the truth", c.id);
        assert!(
            deg < 0.1 && m < 0.03,
            "camera {}: {deg:.3} deg, {m:.3} m",
            c.id
        );
    }
}
