//! The README's options, end to end: each run through the binary on a
//! short simulated session, and each checked for the effect it promises
//! (not only that it parses).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ballrig-options-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn ballrig(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ballrig"))
        .args(args)
        .output()
        .expect("ballrig runs")
}

/// A 3-shot session, made once per test process.
fn session() -> &'static Path {
    static S: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    S.get_or_init(|| {
        let p = tmp("three.mcap");
        let o = ballrig(&[
            "simulate",
            "--shots",
            "3",
            "--seed",
            "11",
            "--out",
            p.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        p
    })
}

/// `ballrig replay SESSION --fast --json - ARGS`: exit code and results.
fn replay(args: &[&str]) -> (Option<i32>, serde_json::Value) {
    let s = session().to_str().unwrap();
    let o = ballrig(&[&["replay", s, "--fast", "--quiet", "--json", "-"], args].concat());
    let v = serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("{args:?}: {e}: {}", String::from_utf8_lossy(&o.stderr)));
    (o.status.code(), v)
}

#[test]
fn exclude_camera_leaves_its_detections_out() {
    let (code, all) = replay(&[]);
    assert_eq!(code, Some(0));
    let (code, without) = replay(&["--exclude-camera", "3"]);
    assert_eq!(code, Some(0));
    let received = |v: &serde_json::Value| v["detections"]["received"].as_u64().unwrap();
    let cam3 = all["camera_residuals_px"]["3"]["received"]
        .as_u64()
        .unwrap();
    assert!(cam3 > 100, "camera 3 sees the shots: {cam3}");
    // Received by the rig, then left out before the tracker: counted.
    assert_eq!(without["excluded"].as_u64().unwrap(), cam3);
    assert_eq!(received(&without), received(&all));
    let used = |v: &serde_json::Value| v["detections"]["used"].as_u64().unwrap();
    assert!(used(&without) < used(&all));
    assert!(
        without["camera_residuals_px"].get("3").is_none(),
        "no residuals for camera 3"
    );
    assert_eq!(all["excluded"], 0);
}

#[test]
fn the_baselines_measurement_and_pairing_window_change_what_they_use() {
    let rmse = |v: &serde_json::Value| v["landing_rmse_m"].clone();
    let (c1, pairs) = replay(&["--estimator", "ekf"]);
    let (c2, pixels) = replay(&["--estimator", "ekf", "--baseline-measurement", "pixels"]);
    let (c3, narrow) = replay(&["--estimator", "ekf", "--pairing-window", "1ms"]);
    assert_eq!((c1, c2, c3), (Some(0), Some(0), Some(0)));
    for v in [&pairs, &pixels, &narrow] {
        assert_eq!(v["estimator"], "ekf");
        assert!(
            v["landing_rmse_m"]["first"]["mean"][3].as_f64().is_some(),
            "scored"
        );
    }
    assert_ne!(rmse(&pairs), rmse(&pixels), "pixels are not pairs");
    assert_ne!(
        rmse(&pairs),
        rmse(&narrow),
        "a 1 ms window pairs fewer detections"
    );
}

#[test]
fn an_injected_stall_from_the_command_line_misses_deadlines() {
    let s = session().to_str().unwrap();
    let o = ballrig(&[
        "replay",
        s,
        "--quiet",
        "--rate",
        "4",
        "--inject-stall",
        "2s:60ms",
        "--budget",
        "5ms",
        "--json",
        "-",
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    // At 4x a 60 ms stall 2 s in holds the detections of 240 ms of the
    // session past their 5 ms deadline: measured 144 misses.
    let misses = v["deadline_misses"].as_u64().unwrap();
    assert!(misses >= 50, "{misses} deadline misses");
    let e2e_max = v["latency_us"]["end_to_end"]["max"].as_f64().unwrap();
    assert!(e2e_max > 55_000.0, "end to end max {e2e_max} us");
}

#[test]
fn info_dump_to_standard_output_is_one_json_line_per_message() {
    let s = session().to_str().unwrap();
    let o = ballrig(&["info", s, "--dump", "-"]);
    assert_eq!(o.status.code(), Some(0));
    let text = String::from_utf8(o.stdout).unwrap();
    let lines: Vec<&str> = text.lines().filter(|l| l.starts_with('{')).collect();
    for l in &lines {
        serde_json::from_str::<serde_json::Value>(l).expect("a JSON line");
    }
    let o = ballrig(&["info", s, "--json", "-"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let messages: u64 = v["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c[2].as_u64().unwrap())
        .sum();
    assert_eq!(lines.len() as u64, messages);
}

#[test]
fn import_csv_generic_with_a_ground_height_records_it() {
    let csv = tmp("generic.csv");
    std::fs::write(
        &csv,
        "time,camera,u,v\n0.001,0,640.5,512.25\n0.008,0,600,500\n",
    )
    .unwrap();
    let cal = tmp("generic-cal.json");
    std::fs::write(
        &cal,
        r#"{"cameras": [{"id": 0, "width": 1280, "height": 1024, "K": [1000,0,640, 0,1000,512, 0,0,1], "d": [0.01,0,0,0,0], "world_T_camera": [0,0,1,-18, -1,0,0,0, 0,-1,0,5.5, 0,0,0,1]}]}"#,
    )
    .unwrap();
    let out = tmp("generic.mcap");
    let o = ballrig(&[
        "import",
        "csv",
        csv.to_str().unwrap(),
        "--calibration",
        cal.to_str().unwrap(),
        "--format",
        "generic",
        "--ground-z",
        "0.5",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let o = ballrig(&["info", out.to_str().unwrap(), "--json", "-"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["metadata"]["ground_z"], "0.5");
    assert_eq!(v["cameras"]["0"]["detections"], 2);
}
