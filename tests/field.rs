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

fn ballrig(args: &[&std::ffi::OsStr]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_ballrig"))
        .args(args)
        .output()
        .unwrap()
}

fn os<S: AsRef<std::ffi::OsStr> + ?Sized>(s: &S) -> &std::ffi::OsStr {
    s.as_ref()
}

/// The committed lfg recording (fixtures/lfg-slice: one launcher shot,
/// three cameras, the authors' triangulation beside it): `import lfg`
/// carries the triangulation as the reference and the replay is scored
/// against it. Measured: the first bounce found in the reference, the
/// second not (the points end before it); first landing at stage 4 0.008 m
/// (limit 0.03 m).
#[test]
fn the_committed_lfg_recording_imports_with_its_reference_and_replays_against_it() {
    let d = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/lfg-slice");
    let dir = std::env::temp_dir().join(format!("ballrig-lfg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (session, json) = (dir.join("s.mcap"), dir.join("s.json"));
    let o = ballrig(&[
        os("import"),
        os("lfg"),
        d.join("detections/n3_p0_v14_clean.json").as_os_str(),
        os("--calibration"),
        d.join("calibration").as_os_str(),
        os("--out"),
        session.as_os_str(),
    ]);
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        said.contains(
            "1 shots, 325 detections from 3 cameras; reference: 1 bounces found, 1 landings not"
        ),
        "{said}"
    );
    let r = ballrig(&[
        os("replay"),
        os("--fast"),
        os("--quiet"),
        os("--json"),
        json.as_os_str(),
        session.as_os_str(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["truth"], "reference");
    assert_eq!(v["shots"], 1);
    let why = v["unscored"][0]["why"].as_str().unwrap();
    assert_eq!(v["unscored"][0]["landing"], 2);
    assert!(why.contains("no second bounce"), "{why}");
    let s4 = v["landing_rmse_m"]["first"]["mean"][3].as_f64().unwrap();
    assert!(s4 < 0.03, "first landing at stage 4: {s4} m");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Bad lfg input costs only itself: a calibration file that does not
/// parse, a camera missing from the recording, shots of unequal count and
/// a detection outside the image are each named (file, camera, shot,
/// detection) and the rest imported; exit 1 only where nothing could be
/// (no calibration at all); a recording given twice is refused.
#[test]
fn bad_lfg_input_is_named_and_the_rest_imported() {
    let d = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/lfg-slice");
    let dir = std::env::temp_dir().join(format!("ballrig-lfg-bad-{}", std::process::id()));
    let cal = dir.join("calibration");
    std::fs::create_dir_all(&cal).unwrap();
    for e in std::fs::read_dir(d.join("calibration")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), cal.join(e.file_name())).unwrap();
    }
    // camera_2's file (serial 22276209) loses a rotation entry.
    let bad = cal.join("22276209_calibration.yaml");
    let text = std::fs::read_to_string(&bad).unwrap();
    let cut = text.replacen(
        "rotation_matrix:\n  cols: 3\n  data:\n  - ",
        "rotation_matrix:\n  cols: 3\n  data:\n  - 1.0\n  - ",
        1,
    );
    let cut = cut.replacen(
        "  rows: 3\ntranslation",
        "  - 0.5\n  rows: 3\ntranslation",
        1,
    );
    std::fs::write(&bad, cut).unwrap();
    let mut rec: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(d.join("detections/n3_p0_v14_clean.json")).unwrap(),
    )
    .unwrap();
    rec.as_object_mut().unwrap().remove("camera_3");
    rec["camera_1"][0][3][0] = serde_json::json!(5000.0);
    rec["camera_1"]
        .as_array_mut()
        .unwrap()
        .push(serde_json::json!([]));
    let recording = dir.join("r_clean.json");
    std::fs::write(&recording, rec.to_string()).unwrap();
    let session = dir.join("s.mcap");
    let o = ballrig(&[
        os("import"),
        os("lfg"),
        recording.as_os_str(),
        os("--calibration"),
        cal.as_os_str(),
        os("--no-reference"),
        os("--out"),
        session.as_os_str(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("22276209_calibration.yaml: `rotation_matrix` has 11 values, 9 expected: camera_2 imported without its detections"), "{err}");
    assert!(err.contains("r_clean.json: no camera_3"), "{err}");
    assert!(err.contains("r_clean.json: camera_1 shot 0 detection 3: not [u, v, sec, nanosec, ...] inside the 1280x1024 image; skipped"), "{err}");
    assert!(
        err.contains("shot 1 has no detection in any camera; skipped"),
        "{err}"
    );
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(
        said.contains("1 shots, 106 detections from 1 camera; reference: none"),
        "{said}"
    );
    // Nothing to import with: exit 1, naming why.
    let none = dir.join("none");
    std::fs::create_dir_all(&none).unwrap();
    let o = ballrig(&[
        os("import"),
        os("lfg"),
        recording.as_os_str(),
        os("--calibration"),
        none.as_os_str(),
        os("--out"),
        session.as_os_str(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("no camera has a calibration"), "{err}");
    let o = ballrig(&[
        os("import"),
        os("lfg"),
        recording.as_os_str(),
        recording.as_os_str(),
        os("--calibration"),
        cal.as_os_str(),
        os("--out-dir"),
        dir.as_os_str(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("r_clean.json: given twice"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The lfg corpus (../shared/data/lfg-tennis-2024-07) as a field team
/// would run it: the training split of fixtures/lfg-split.toml imported as
/// one session and calibrated (`ballrig calibrate`, no options), the
/// scored split imported with that calibration, each replayed with fg,
/// EKF and AEKF against the authors' triangulation. Measured (75
/// recordings, 458 shots): 428 shots scored, 25 of the others have no
/// first bounce in the reference (its points end before it) and 5 are
/// not scored; detections used 91.8 %; first landing by stage, mean over
/// shots, fg 0.520 / 0.178 / 0.052 / 0.032 m, EKF 1.978 / 0.938 / 0.261 /
/// 0.049, AEKF 1.853 / 0.806 / 0.193 / 0.066. Asserted: 98 % of the
/// shots with a reference first bounce scored, 90 % of the detections
/// used, fg no worse than either baseline at any stage.
#[test]
#[ignore = "needs ../shared/data/lfg-tennis-2024-07 (the lfg corpus); .ci/run runs it where that is"]
fn the_lfg_corpus_calibrated_on_its_training_split_is_scored_on_the_rest() {
    let root =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/lfg-tennis-2024-07");
    assert!(
        root.is_dir(),
        "{} is absent: this test cannot run",
        root.display()
    );
    let split: toml::Table = std::fs::read_to_string(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/lfg-split.toml"),
    )
    .unwrap()
    .parse()
    .unwrap();
    let names = |k: &str| -> Vec<PathBuf> {
        split[k]
            .as_array()
            .unwrap()
            .iter()
            .map(|n| root.join(format!("detections/{}_clean.json", n.as_str().unwrap())))
            .collect()
    };
    let dir = std::env::temp_dir().join(format!("ballrig-lfg-corpus-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("scored")).unwrap();
    let (train, cal) = (dir.join("train.mcap"), dir.join("train-cal.mcap"));
    let run = |args: Vec<&std::ffi::OsStr>| {
        let o = ballrig(&args);
        assert!(
            o.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        o
    };
    let mut a = vec![os("import"), os("lfg")];
    let training = names("training");
    a.extend(training.iter().map(|p| p.as_os_str()));
    let calib = root.join("calibration");
    a.extend([
        os("--calibration"),
        calib.as_os_str(),
        os("--merge"),
        os("--out"),
        train.as_os_str(),
    ]);
    run(a);
    run(vec![
        os("calibrate"),
        train.as_os_str(),
        os("--out"),
        cal.as_os_str(),
    ]);
    let scored = names("scored");
    let mut a = vec![os("import"), os("lfg")];
    a.extend(scored.iter().map(|p| p.as_os_str()));
    let out_dir = dir.join("scored");
    a.extend([
        os("--calibration-from"),
        cal.as_os_str(),
        os("--out-dir"),
        out_dir.as_os_str(),
    ]);
    run(a);
    // Per estimator: shots scored, first landings unscored, detections
    // used and received, and each stage's first-landing RMSE over shots.
    let mut first = std::collections::BTreeMap::new();
    for est in ["fg", "ekf", "aekf"] {
        let (mut shots, mut no_first, mut used, mut received) = (0, 0, 0, 0);
        let mut stages = [(0.0, 0); 4];
        for rec in &scored {
            let name = rec
                .file_name()
                .unwrap()
                .to_str()
                .unwrap()
                .replace("_clean.json", "");
            let json = dir.join(format!("{name}-{est}.json"));
            let session = out_dir.join(format!("{name}.mcap"));
            run(vec![
                os("replay"),
                os("--fast"),
                os("--quiet"),
                os("--estimator"),
                os(est),
                os("--json"),
                json.as_os_str(),
                session.as_os_str(),
            ]);
            let v: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
            shots += v["shots"].as_u64().unwrap();
            used += v["detections"]["used"].as_u64().unwrap();
            received += v["detections"]["received"].as_u64().unwrap();
            no_first += v["unscored"]
                .as_array()
                .map_or(0, |u| u.iter().filter(|x| x["landing"] == 1).count() as u64);
            for s in v["shots_detail"].as_array().unwrap() {
                for (k, st) in stages.iter_mut().enumerate() {
                    if let Some(x) = s["rmse_by_stage"][0][k].as_f64() {
                        st.0 += x;
                        st.1 += 1;
                    }
                }
            }
        }
        let means: Vec<f64> = stages.iter().map(|(s, n)| s / *n as f64).collect();
        let in_files = 458;
        println!(
            "{est}: {shots} of {in_files} shots scored ({no_first} with no first bounce in the reference), detections used {used} of {received}, first landing {means:.3?}"
        );
        if est == "fg" {
            assert!(
                shots as f64 >= 0.98 * (in_files - no_first) as f64,
                "{shots} scored of {}",
                in_files - no_first
            );
            assert!(
                used as f64 >= 0.90 * received as f64,
                "{used} of {received} used"
            );
        }
        first.insert(est, means);
    }
    for base in ["ekf", "aekf"] {
        for (k, (fg, b)) in first["fg"].iter().zip(&first[base]).enumerate() {
            assert!(fg <= b, "stage {}: fg {fg:.3} m, {base} {b:.3} m", k + 1);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
