//! The real recording (../shared/data/mcf4ball-2023-03-13): import, read,
//! replay with hindsight truth. Skips with a message where ../shared is
//! absent.

use std::path::PathBuf;
use std::process::Command;

fn data() -> Option<PathBuf> {
    let d = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/mcf4ball-2023-03-13");
    d.join("detections.csv").exists().then_some(d)
}

#[test]
fn the_real_recording_imports_reads_and_replays_against_hindsight_truth() {
    let Some(d) = data() else {
        eprintln!("SKIP: ../shared/data/mcf4ball-2023-03-13 is absent");
        return;
    };
    let dir = std::env::temp_dir().join(format!("ballrig-field-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let session = dir.join("mcf4ball.mcap");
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
    assert!(String::from_utf8_lossy(&out.stdout).contains("17487 detections from 6 cameras"));
    let info = Command::new(env!("CARGO_BIN_EXE_ballrig"))
        .args(["info", "--json"])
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
    let json = dir.join("fg.json");
    let r = Command::new(env!("CARGO_BIN_EXE_ballrig"))
        .args(["replay", "--fast", "--quiet", "--json"])
        .arg(&json)
        .arg(&session)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let res: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    println!("{}", String::from_utf8_lossy(&r.stdout));
    assert_eq!(res["truth"], "hindsight");
    assert!(
        res["shots"].as_u64().unwrap() >= 3,
        "flights found: {}",
        res["shots"]
    );
    let _ = std::fs::remove_dir_all(&dir);
}
