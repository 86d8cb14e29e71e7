//! The real recording (../shared/data/mcf4ball-2023-03-13): import, read,
//! replay against observed truth (hindsight before calibration). Ignored by the plain test command: it
//! needs ../shared, which a clone of the repository alone does not have;
//! `.ci/run` runs it where ../shared is there and lists it as not run where
//! it is not.

use std::path::PathBuf;
use std::process::Command;

fn data() -> Option<PathBuf> {
    let d = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/mcf4ball-2023-03-13");
    d.join("detections.csv").exists().then_some(d)
}

/// `import csv --format mcf4ball` of `d` (detections.csv and calibration/)
/// into `dir/name.mcap`, checked to say `expect`; `info` there with every
/// camera at ~120 Hz; a fast fg replay. The session and the results.
fn import_info_replay(
    d: &std::path::Path,
    dir: &std::path::Path,
    name: &str,
    expect: &str,
) -> (PathBuf, serde_json::Value, serde_json::Value) {
    std::fs::create_dir_all(dir).unwrap();
    let session = dir.join(format!("{name}.mcap"));
    let out = Command::new(env!("CARGO_BIN_EXE_ballrig"))
        .args(["import", "csv"])
        .arg(d.join("detections.csv"))
        .arg("--calibration")
        .arg(d.join("calibration"))
        .args(["--format", "mcf4ball", "--out"])
        .arg(&session)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(said.contains(expect), "{said}");
    let info = Command::new(env!("CARGO_BIN_EXE_ballrig"))
        .args(["info", "--json", "-"])
        .arg(&session)
        .output()
        .unwrap();
    assert_eq!(info.status.code(), Some(0));
    let v: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
    for c in 0..6 {
        let rate = v["cameras"][c.to_string()]["frame_rate_hz"]
            .as_f64()
            .unwrap();
        assert!(
            (rate - 120.0).abs() < 2.0,
            "camera {c}: {rate} Hz (the README says ~120)"
        );
    }
    let json = dir.join(format!("{name}-fg.json"));
    let r = Command::new(env!("CARGO_BIN_EXE_ballrig"))
        // The recorded calibration disagrees by ~200 px between cameras:
        // observed truth cannot triangulate the ball, the smoother can.
        .args([
            "replay",
            "--fast",
            "--quiet",
            "--truth",
            "hindsight",
            "--json",
        ])
        .arg(&json)
        .arg(&session)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    println!("{}", String::from_utf8_lossy(&r.stdout));
    let res: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(res["truth"], "hindsight");
    (session, v, res)
}

#[test]
#[ignore = "needs ../shared/data/mcf4ball-2023-03-13 (the real recording); .ci/run runs it where that is"]
fn the_real_recording_imports_calibrates_and_replays_against_observed_truth() {
    let d = data().expect("../shared/data/mcf4ball-2023-03-13 is absent: this test cannot run");
    let dir = std::env::temp_dir().join(format!("ballrig-field-{}", std::process::id()));
    let (session, _, res) =
        import_info_replay(&d, &dir, "mcf4ball", "17487 detections from 6 cameras");
    assert!(
        res["shots"].as_u64().unwrap() >= 3,
        "flights found: {}",
        res["shots"]
    );
    // Calibrate twice (the second pass on the levelled world, where the
    // bounces survive tracking), then replay with every estimator.
    let mut input = session.clone();
    let mut reports = Vec::new();
    for (pass, rounds) in [(1, "6"), (2, "4")] {
        let out = dir.join(format!("cal{pass}.mcap"));
        let rep = dir.join(format!("cal{pass}.json"));
        let c = Command::new(env!("CARGO_BIN_EXE_ballrig"))
            .arg("calibrate")
            .arg(&input)
            .arg("--out")
            .arg(&out)
            .args(["--rounds", rounds, "--reconcile", "--json"])
            .arg(&rep)
            .output()
            .unwrap();
        println!("{}", String::from_utf8_lossy(&c.stdout));
        assert!(
            c.status.success(),
            "pass {pass}: {}",
            String::from_utf8_lossy(&c.stderr)
        );
        reports.push(
            serde_json::from_str::<serde_json::Value>(&std::fs::read_to_string(&rep).unwrap())
                .unwrap(),
        );
        input = out;
    }
    // Measured: cameras 2-5 from 52-92 px to 1.0-1.4 px, every camera
    // 0.95-1.41 px (p90 2.0-2.5) after the two passes.
    for cam in 0..6 {
        let name = format!("camera_{cam}");
        let after = reports[1]["cameras"][&name]["after"]["median"]
            .as_f64()
            .unwrap();
        assert!(after <= 2.0, "{name}: {after} px after calibration");
        let p90 = reports[1]["cameras"][&name]["after"]["p90"]
            .as_f64()
            .unwrap();
        assert!(p90 <= 4.0, "{name}: p90 {p90} px after calibration");
        if cam >= 2 {
            let before = reports[0]["cameras"][&name]["before"]["median"]
                .as_f64()
                .unwrap();
            assert!(after < before / 5.0, "{name}: {before} -> {after} px");
        }
    }
    assert!(reports[1]["bounce_points"].as_array().unwrap().len() >= 8);
    // The bounces come from two ballistic arcs meeting: measured 4.7 mm
    // over 10 once the camera groups agree (34 mm before `--reconcile`).
    assert!(reports[1]["plane_rms_m"].as_f64().unwrap() < 0.015);
    let used_against = |path: &std::path::Path, est: &str, truth: &str| {
        let j = dir.join(format!("{est}-{truth}.json"));
        let r = Command::new(env!("CARGO_BIN_EXE_ballrig"))
            .args(["replay", "--fast", "--quiet", "--estimator", est])
            .args(["--truth", truth, "--json"])
            .arg(&j)
            .arg(path)
            .output()
            .unwrap();
        assert!(
            r.status.success(),
            "{est}: {}",
            String::from_utf8_lossy(&r.stderr)
        );
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&j).unwrap()).unwrap();
        println!("{est} on {}: {}", path.display(), v["landing_rmse_m"]);
        v
    };
    let used = |path: &std::path::Path, est: &str| used_against(path, est, "auto");
    // The recorded calibration cannot triangulate the ball (observed truth
    // finds nothing there): the raw session against hindsight.
    let (before, after) = (
        used_against(&session, "fg", "hindsight"),
        used(&input, "fg"),
    );
    // Calibrated, every bounce is observed from the detections alone, and
    // where the factor graph's smoother puts it too. Measured: 10 of 10
    // fixed, within 0.015 m of hindsight's (limit: 0.03 m).
    assert_eq!(after["truth"], "observed");
    assert!(after.get("unscored").is_none(), "{}", after["unscored"]);
    let hind = used_against(&input, "fg", "hindsight");
    let shots = |v: &serde_json::Value| v["shots_detail"].as_array().unwrap().clone();
    assert_eq!(shots(&after).len(), shots(&hind).len());
    for (o, h) in shots(&after).iter().zip(shots(&hind).iter()) {
        for k in 0..2 {
            let (a, b) = (&o["truth"][k], &h["truth"][k]);
            let d = (a[0].as_f64().unwrap() - b[0].as_f64().unwrap())
                .hypot(a[1].as_f64().unwrap() - b[1].as_f64().unwrap());
            assert!(
                d < 0.03,
                "shot {} bounce {}: observed {a}, hindsight {b}",
                o["shot"],
                k + 1
            );
        }
    }
    assert!(
        after["detections"]["used"].as_u64().unwrap()
            > 2 * before["detections"]["used"].as_u64().unwrap(),
        "the refined calibration lets the tracker use more of the recording"
    );
    assert!(after["suspect_cameras"].as_array().unwrap().is_empty());
    for est in ["ekf", "aekf"] {
        let v = used(&input, est);
        assert!(v["shots"].as_u64().unwrap() >= 3);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The committed slice of the real recording (fixtures/mcf4ball-slice, its
/// first 11 s): `import csv --format mcf4ball` without ../shared, the
/// cameras at their ~120 Hz, and a fast replay that finds the first flight
/// against hindsight truth.
#[test]
fn the_committed_slice_of_the_real_recording_imports_and_replays() {
    let d = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/mcf4ball-slice");
    let dir = std::env::temp_dir().join(format!("ballrig-field-slice-{}", std::process::id()));
    let (_, v, res) = import_info_replay(&d, &dir, "slice", "2899 detections from 6 cameras");
    assert_eq!(v["problem_lines"], serde_json::json!([]));
    assert!(res["shots"].as_u64().unwrap() >= 1, "{}", res["shots"]);
}

/// The slice is too short to fit clock offsets with the camera groups
/// reconciled: calibrate refuses its own result (exit 1), naming each
/// camera it made worse and why, and still writes its report. Measured:
/// camera_1 none -> 101.5 px, camera_2 213 -> no residual, camera_3 206 ->
/// none, camera_4 190 -> 11, camera_5 215 -> 12 (the unit test
/// `a_camera_is_worse_when_its_residuals_grow_or_it_is_lost` has both
/// kinds too).
#[test]
fn calibrate_refuses_a_refinement_that_made_cameras_worse_naming_them() {
    let d = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/mcf4ball-slice");
    let dir = std::env::temp_dir().join(format!("ballrig-field-worse-{}", std::process::id()));
    let (session, _, _) = import_info_replay(&d, &dir, "slice", "2899 detections from 6 cameras");
    let (out, json) = (dir.join("cal.mcap"), dir.join("cal.json"));
    let c = Command::new(env!("CARGO_BIN_EXE_ballrig"))
        .arg("calibrate")
        .arg(&session)
        .arg("--out")
        .arg(&out)
        // Three rounds in one pass, as an expert would ask: the case where
        // a camera is lost outright.
        .args(["--time-offsets", "--reconcile", "--rounds", "3", "--json"])
        .arg(&json)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&c.stderr);
    assert_eq!(c.status.code(), Some(1), "{err}");
    assert!(err.contains("do not use"), "{err}");
    // A camera the refinement lost most of, or all of, counts as worse,
    // not as unchanged.
    assert!(err.contains("residuals of 190 before"), "{err}");
    assert!(err.contains("lost every residual (213 before)"), "{err}");
    let rep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let mut named = 0;
    for (name, cam) in rep["cameras"].as_object().unwrap() {
        let (b, a) = (&cam["before"], &cam["after"]);
        let grew = match (b["median"].as_f64(), a["median"].as_f64()) {
            (Some(b), Some(a)) => a > 1.1 * b,
            (None, Some(a)) => a > 5.0,
            _ => false,
        };
        let lost = 2 * a["n"].as_u64().unwrap() < b["n"].as_u64().unwrap();
        // The message names exactly the cameras the report shows worse.
        assert_eq!(
            err.contains(&format!("{name}:")),
            grew || lost,
            "{name}: {err}"
        );
        named += usize::from(grew || lost);
    }
    assert!(named >= 3, "{err}");
}
