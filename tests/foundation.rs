//! End-to-end checks of the foundation: fixtures regenerate byte for byte,
//! `ballrig info` reads them cleanly, and every kind of bad session file is
//! named with file, channel and log time while the rest still reads.

use rig::session::calibration::{camera_info_of, transform_of};
use rig::session::msgdef::full_definition;
use rig::session::msgs::*;
use rig::session::Payload;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn ballrig(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ballrig"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("ballrig runs")
}

fn info_json(path: &Path) -> (i32, serde_json::Value) {
    let out = ballrig(&["info", path.to_str().unwrap(), "--json", "-"]);
    let v = serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null);
    (out.status.code().unwrap_or(-1), v)
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ballrig-foundation-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn fixtures_regenerate_byte_for_byte_from_the_readme_commands() {
    let readme = std::fs::read_to_string(root().join("fixtures/README.md")).unwrap();
    let cmds: Vec<&str> = readme
        .lines()
        .filter(|l| l.starts_with("ballrig simulate "))
        .collect();
    assert_eq!(cmds.len(), 2, "fixtures/README.md lists the commands");
    for cmd in cmds {
        let mut args: Vec<String> = cmd.split_whitespace().skip(1).map(String::from).collect();
        let i = args.iter().position(|a| a == "--out").expect("--out");
        let committed = root().join(&args[i + 1]);
        let fresh = tmp(committed.file_name().unwrap().to_str().unwrap());
        args[i + 1] = fresh.to_str().unwrap().to_string();
        let argv: Vec<&str> = args.iter().map(String::as_str).collect();
        let out = ballrig(&argv);
        assert!(
            out.status.success(),
            "{cmd}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let a = std::fs::read(&committed).unwrap();
        let b = std::fs::read(&fresh).unwrap();
        assert!(
            a == b,
            "{cmd} no longer makes {} (regenerate the fixture)",
            committed.display()
        );
        assert!(a.len() < 10_000_000, "fixture under 10 MB");
    }
}

#[test]
fn info_reads_the_default_fixture_cleanly() {
    let (code, v) = info_json(&root().join("fixtures/default.mcap"));
    assert_eq!(code, 0);
    assert_eq!(v["replayable"], true);
    assert_eq!(v["problem_lines"].as_array().unwrap().len(), 0);
    assert_eq!(v["shots"], 20);
    assert_eq!(v["truth_bounces"], 40);
    let cams = v["cameras"].as_object().unwrap();
    for id in 0..6 {
        let c = &cams[&id.to_string()];
        let rate = c["frame_rate_hz"].as_f64().unwrap();
        assert!((rate - 140.0).abs() < 2.0, "camera {id} at {rate} Hz");
        assert!(c["detections"].as_u64().unwrap() > 1000);
        assert!(c["calibration"].as_str().unwrap().contains("1440x1080"));
    }
}

#[test]
fn a_reader_that_goes_away_ends_the_output_quietly() {
    // `ballrig info ... | head -1`: the pipe closes before ballrig writes.
    let mut child = Command::new(env!("CARGO_BIN_EXE_ballrig"))
        .args(["info", "fixtures/default.mcap"])
        .current_dir(root())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    // Nothing said, and ended as `cat` would: by SIGPIPE, or done before
    // the pipe closed.
    assert!(err.is_empty(), "{err}");
    use std::os::unix::process::ExitStatusExt;
    assert!(
        out.status.success() || out.status.signal() == Some(libc::SIGPIPE),
        "{:?}",
        out.status
    );
}

/// A small session written with the mcap crate directly, so tests can put
/// anything in it. Camera 0 is calibrated; `bad` adds the faulty parts.
fn write_session(
    path: &Path,
    profile: &str,
    bad: impl FnOnce(&mut mcap::Writer<std::io::BufWriter<std::fs::File>>),
) {
    let f = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new()
        .profile(profile)
        .create(f)
        .unwrap();
    let mut meta = BTreeMap::new();
    meta.insert("format_version".to_string(), "1".to_string());
    w.write_metadata(&mcap::records::Metadata {
        name: "ballrig.session".into(),
        metadata: meta,
    })
    .unwrap();
    let qos: BTreeMap<String, String> =
        [("offered_qos_profiles".to_string(), String::new())].into();
    let chan = |w: &mut mcap::Writer<_>, topic: &str, ty: &str| {
        let s = w
            .add_schema(ty, "ros2msg", full_definition(ty).as_bytes())
            .unwrap();
        w.add_channel(s, topic, "cdr", &qos).unwrap()
    };
    let cam = ballrig_estimator::camera::Camera::looking_at(
        0,
        ballrig_estimator::camera::Intrinsics {
            width: 1440,
            height: 1080,
            fx: 1000.0,
            fy: 1000.0,
            cx: 719.5,
            cy: 539.5,
            distortion: ballrig_estimator::camera::Distortion::None,
        },
        nalgebra::Vector3::new(-18.0, 0.0, 5.5),
        nalgebra::Vector3::zeros(),
    );
    let tf = chan(&mut w, "/tf_static", TfMessage::TYPE);
    let ci = chan(&mut w, "/camera_0/camera_info", CameraInfo::TYPE);
    let ball = chan(&mut w, "/camera_0/ball", BallDetection::TYPE);
    let put = |w: &mut mcap::Writer<_>, ch: u16, t: u64, data: &[u8]| {
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: 0,
                log_time: t,
                publish_time: t,
            },
            data,
        )
        .unwrap();
    };
    put(
        &mut w,
        tf,
        1,
        &TfMessage {
            transforms: vec![transform_of(&cam, 1)],
        }
        .to_cdr(),
    );
    put(&mut w, ci, 2, &camera_info_of(&cam, 2).to_cdr());
    for k in 0..20u64 {
        let d = BallDetection {
            header: Header::new(1000 + k as i64, "camera_0"),
            frame: k as u32,
            u: 700.0,
            v: 500.0,
            radius: 3.0,
            confidence: 0.9,
        };
        put(&mut w, ball, 1000 + k, &d.to_cdr());
    }
    bad(&mut w);
    w.finish().unwrap();
}

/// Detections `info --json` counted over all cameras.
fn detections_in(v: &serde_json::Value) -> u64 {
    v["cameras"]
        .as_object()
        .unwrap()
        .values()
        .map(|c| c["detections"].as_u64().unwrap())
        .sum()
}

fn problems(v: &serde_json::Value) -> Vec<String> {
    v["problem_lines"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l.as_str().unwrap().to_string())
        .collect()
}

fn qos() -> BTreeMap<String, String> {
    [("offered_qos_profiles".to_string(), String::new())].into()
}

#[test]
fn a_clean_hand_made_session_reads() {
    let p = tmp("clean.mcap");
    write_session(&p, "ros2", |_| {});
    let (code, v) = info_json(&p);
    assert_eq!(code, 0, "{v}");
    assert_eq!(v["cameras"]["0"]["detections"], 20);
    assert!(problems(&v).is_empty());
}

#[test]
fn undecodable_and_non_finite_detections_are_named_counted_and_skipped() {
    let p = tmp("bad-messages.mcap");
    write_session(&p, "ros2", |w| {
        let s = w
            .add_schema(
                BallDetection::TYPE,
                "ros2msg",
                full_definition(BallDetection::TYPE).as_bytes(),
            )
            .unwrap();
        let ch = w.add_channel(s, "/camera_0/ball", "cdr", &qos()).unwrap();
        let good = BallDetection {
            header: Header::new(5000, "camera_0"),
            u: f64::NAN,
            ..Default::default()
        }
        .to_cdr();
        for (t, data) in [
            (5000u64, good.clone()),
            (5001, good[..20].to_vec()),
            (5002, vec![0, 0, 0, 0, 1]),
        ] {
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: ch,
                    sequence: 0,
                    log_time: t,
                    publish_time: t,
                },
                &data,
            )
            .unwrap();
        }
    });
    let (code, v) = info_json(&p);
    assert_eq!(code, 0, "bad messages do not make a session unreplayable");
    assert_eq!(
        v["cameras"]["0"]["detections"], 20,
        "the good ones still read"
    );
    assert_eq!(v["problems"]["non_finite"], 1);
    assert_eq!(v["problems"]["decode"], 2);
    let lines = problems(&v);
    assert!(lines.iter().any(
        |l| l.contains("bad-messages.mcap: channel /camera_0/ball at log time 5000 ns: non_finite")
    ));
    assert!(lines
        .iter()
        .any(|l| l.contains("at log time 5001 ns: decode") && l.contains("truncated")));
    assert!(
        lines
            .iter()
            .any(|l| l.contains("at log time 5002 ns: decode")
                && l.contains("expected little-endian")),
        "{lines:?}"
    );
}

#[test]
fn wrong_encoding_bad_schema_and_uncalibrated_camera_are_refused_by_channel() {
    let p = tmp("bad-channels.mcap");
    write_session(&p, "ros2", |w| {
        let put = |w: &mut mcap::Writer<_>, ch: u16| {
            let d = BallDetection {
                header: Header::new(9000, "camera_x"),
                ..Default::default()
            }
            .to_cdr();
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: ch,
                    sequence: 0,
                    log_time: 9000,
                    publish_time: 9000,
                },
                &d,
            )
            .unwrap();
        };
        let s = w
            .add_schema(
                BallDetection::TYPE,
                "ros2msg",
                full_definition(BallDetection::TYPE).as_bytes(),
            )
            .unwrap();
        let json = w.add_channel(s, "/camera_1/ball", "json", &qos()).unwrap();
        put(w, json);
        let broken = w
            .add_schema(
                BallDetection::TYPE,
                "ros2msg",
                b"std_msgs/Header header\nfloat64\n",
            )
            .unwrap();
        let ch = w
            .add_channel(broken, "/camera_2/ball", "cdr", &qos())
            .unwrap();
        put(w, ch);
        let nocal = w.add_channel(s, "/camera_9/ball", "cdr", &qos()).unwrap();
        put(w, nocal);
    });
    let (code, v) = info_json(&p);
    assert_eq!(code, 0, "camera 0 still replays");
    let lines = problems(&v);
    assert!(
        lines.iter().any(|l| l.contains("channel /camera_1/ball")
            && l.contains(": encoding: ")
            && l.contains("`json`")),
        "{lines:?}"
    );
    assert!(
        lines
            .iter()
            .any(|l| l.contains("channel /camera_2/ball") && l.contains(": schema: ")),
        "{lines:?}"
    );
    assert!(
        lines
            .iter()
            .any(|l| l.contains("channel /camera_9/ball at log time 9000 ns: no_calibration")),
        "{lines:?}"
    );
}

#[test]
fn wrong_profile_makes_the_session_unreplayable() {
    let p = tmp("ros1.mcap");
    write_session(&p, "ros1", |_| {});
    let (code, v) = info_json(&p);
    assert_eq!(code, 1);
    assert!(problems(&v)
        .iter()
        .any(|l| l.contains("ros1.mcap") && l.contains("profile `ros1`")));
}

#[test]
fn a_truncated_session_reads_up_to_the_cut_and_says_so() {
    let full = std::fs::read(root().join("fixtures/default.mcap")).unwrap();
    let p = tmp("truncated.mcap");
    std::fs::write(&p, &full[..full.len() / 2]).unwrap();
    let (code, v) = info_json(&p);
    assert_eq!(code, 0, "what is there still replays");
    let lines = problems(&v);
    assert!(
        lines
            .iter()
            .any(|l| l.contains("truncated.mcap") && l.contains(": truncated: ")),
        "{lines:?}"
    );
    let dets = detections_in(&v);
    assert!(dets > 5_000, "read {dets} detections before the cut");
}

#[test]
fn not_an_mcap_file_is_an_error_naming_the_file() {
    let p = tmp("notes.mcap");
    std::fs::write(&p, b"this is not a session").unwrap();
    let out = ballrig(&["info", p.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("notes.mcap") && err.contains("not an MCAP"),
        "{err}"
    );
    let out = ballrig(&["info", "/nonexistent/x.mcap"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/x.mcap"));
}

#[test]
fn simulate_is_deterministic_and_seed_sensitive() {
    let a = tmp("a.mcap");
    let b = tmp("b.mcap");
    let c = tmp("c.mcap");
    for (p, seed) in [(&a, "7"), (&b, "7"), (&c, "8")] {
        let out = ballrig(&[
            "simulate",
            "--shots",
            "2",
            "--seed",
            seed,
            "--out",
            p.to_str().unwrap(),
        ]);
        assert!(out.status.success());
    }
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    assert_ne!(std::fs::read(&a).unwrap(), std::fs::read(&c).unwrap());
    assert!(!PathBuf::from(format!("{}.partial", a.display())).exists());
}

/// `--detection-seed` draws what the cameras saw again and nothing else:
/// the shots, the truth and the calibration are the seed's, the
/// detections are not.
#[test]
fn a_detection_seed_sees_the_same_shots_again() {
    let (a, b) = (tmp("seen-once.mcap"), tmp("seen-again.mcap"));
    for (p, extra) in [(&a, None), (&b, Some("9"))] {
        let mut args = vec!["simulate", "--shots", "2", "--seed", "7"];
        if let Some(d) = extra {
            args.extend(["--detection-seed", d]);
        }
        args.extend(["--out", p.to_str().unwrap()]);
        assert!(ballrig(&args).status.success());
    }
    let split = |p: &Path| {
        let mut r = rig::session::SessionReader::open(p).unwrap();
        let (mut seen, mut rest) = (Vec::new(), Vec::new());
        while let Some(rec) = r.next() {
            match rec.payload {
                Payload::Detection { .. } => seen.push(rec),
                _ => rest.push(rec),
            }
        }
        (seen, rest, r.metadata.clone())
    };
    let (seen_a, rest_a, meta_a) = split(&a);
    let (seen_b, rest_b, meta_b) = split(&b);
    assert!(rest_a
        .iter()
        .any(|r| matches!(r.payload, Payload::TruthBall(_))));
    assert_eq!(
        rest_a, rest_b,
        "the shots, truth and calibration are the seed's"
    );
    assert!(seen_a.len() > 100 && seen_b.len() > 100);
    assert_ne!(seen_a, seen_b, "the detections are drawn again");
    assert_eq!(meta_b.get("detection_seed").map(String::as_str), Some("9"));
    assert_eq!(meta_a.get("detection_seed"), None);
}

/// Every input the fuzzers found a crash with (fuzz/regressions/, named
/// TARGET-what) is handled: an error or a problem, never a panic or an
/// unbounded allocation.
#[test]
fn inputs_the_fuzzers_crashed_on_are_handled() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fuzz/regressions");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let path = e.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        let bytes = std::fs::read(&path).unwrap();
        if name.starts_with("session_file-") {
            let mut r = rig::session::SessionReader::open(&path).unwrap();
            while r.next().is_some() {}
            assert!(r.problems.total() > 0, "{name}: its damage is reported");
        } else if name.starts_with("datagram-") {
            assert!(rig::datagram::Datagram::decode(&bytes).is_err(), "{name}");
        } else if name.starts_with("alphapose-") {
            let text = String::from_utf8_lossy(&bytes);
            let (times, results) = text.split_once('\0').unwrap_or(("0\n", &text));
            if let Ok(ft) = rig::session::alphapose::FrameTimes::parse(times, "t") {
                let _ = rig::session::alphapose::parse(results, "r.json", &ft, 6);
            }
        } else if name.starts_with("budgets-") {
            let _ = rig::gate::budgets::BudgetFile::parse(&path, &String::from_utf8_lossy(&bytes));
        } else {
            panic!("{name}: which target?");
        }
        n += 1;
    }
    assert!(n >= 1);
}

/// `ballrig info` under a 1 GiB address-space cap (RLIMIT_AS), its exit
/// code (None: killed by a signal, e.g. the abort of a failed allocation)
/// and its standard output.
fn info_capped(path: &Path) -> (Option<i32>, String) {
    use std::os::unix::process::CommandExt;
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_ballrig"));
    cmd.args(["info", path.to_str().unwrap(), "--json", "-"]);
    // SAFETY: setrlimit is async-signal-safe; it runs in the child alone.
    unsafe {
        cmd.pre_exec(|| {
            let cap = libc::rlimit {
                rlim_cur: 1 << 30,
                rlim_max: 1 << 30,
            };
            if libc::setrlimit(libc::RLIMIT_AS, &cap) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let out = cmd.output().expect("ballrig runs");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into(),
    )
}

/// The session files the fuzzers crashed on, read by the binary with its
/// address space capped at 1 GiB: a reader that trusted a damaged length
/// and allocated what it claims (3.8 GB was found) aborts here, where in
/// an uncapped process the kernel's overcommit can let such an allocation
/// through. The default fixture reads under the same cap (the control).
#[test]
fn fuzz_regressions_read_under_a_1_gib_address_space_cap() {
    let (code, out) = info_capped(&root().join("fixtures/default.mcap"));
    assert_eq!(
        code,
        Some(0),
        "the control does not read under the cap: {out}"
    );
    let dir = root().join("fuzz/regressions");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let path = e.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        if !name.starts_with("session_file-") {
            continue;
        }
        let (code, out) = info_capped(&path);
        // 0 or 1: replayable or not, but read to its end (a failed
        // allocation aborts: no exit code).
        assert!(
            matches!(code, Some(0 | 1)),
            "{name}: exit {code:?} under the cap: {out}"
        );
        let v: serde_json::Value = serde_json::from_str(&out).expect("the summary");
        assert!(
            !v["problem_lines"].as_array().unwrap().is_empty(),
            "{name}: its damage is named"
        );
        n += 1;
    }
    assert!(n >= 2, "{n} session regressions");
}

/// The MCAP project's conformance files (foxglove/mcap,
/// `tests/conformance/data`): every variant (chunked or not, indexes,
/// repeated channels and schemas, statistics, padding) reads without a
/// panic, delivers as many messages as its `.json` lists, and none reads
/// short (no `Incomplete` problem). They are not ballrig sessions (profile
/// `""`, foreign encodings), so their channels are counted, not decoded.
#[test]
#[ignore = "needs foxglove/mcap's tests/conformance/data, which is not committed (third-party data): set MCAP_CONFORMANCE_DIR to it"]
fn mcap_conformance_files_read_with_their_record_counts() {
    let dir = PathBuf::from(
        std::env::var("MCAP_CONFORMANCE_DIR").expect("MCAP_CONFORMANCE_DIR: the conformance data"),
    );
    let mut files = Vec::new();
    let mut stack = vec![dir];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).expect("conformance dir reads") {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "mcap") {
                files.push(p);
            }
        }
    }
    files.sort();
    assert!(files.len() > 100, "only {} conformance files", files.len());
    let (mut indexed, mut linear) = (0, 0);
    for mcap in &files {
        let listed: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(mcap.with_extension("json")).unwrap())
                .unwrap();
        let records = listed["records"].as_array().unwrap();
        let count = |t: &str| records.iter().filter(|r| r["type"] == t).count() as u64;
        let mut r = rig::session::SessionReader::open(mcap)
            .unwrap_or_else(|e| panic!("{}: {e}", mcap.display()));
        while r.next().is_some() {}
        let read: u64 = r.channels.values().map(|c| c.messages).sum();
        assert_eq!(read, count("Message"), "{}", mcap.display());
        let incomplete = r.problems.count(rig::session::ProblemKind::Incomplete);
        assert_eq!(incomplete, 0, "{}: {}", mcap.display(), r.problems);
        match r.read_path() {
            rig::session::reader::ReadPath::Indexed => indexed += 1,
            rig::session::reader::ReadPath::Linear { .. } => linear += 1,
        }
    }
    println!(
        "{} conformance files: {indexed} read through the chunk index, {linear} by the linear scan",
        files.len()
    );
}

/// `import csv --format generic`: times that start below 1 ms still put the
/// calibration before the first detection (it was written at a wrapped
/// log time and every detection read `no_calibration`); rows with camera
/// 255, a negative or non-finite time are skipped and named; a distortion
/// that is not a list of numbers is refused naming the file and camera.
#[test]
fn import_csv_takes_early_times_and_refuses_bad_rows_and_calibrations() {
    let dir = tmp("import-csv");
    std::fs::create_dir_all(&dir).unwrap();
    let cal = |d: &str| {
        format!(
            r#"{{"cameras": [
              {{"id": 0, "width": 1280, "height": 1024, "K": [1000,0,640, 0,1000,512, 0,0,1], "d": {d},
                "world_T_camera": [0,0,1,-18, -1,0,0,0, 0,-1,0,5.5, 0,0,0,1]}},
              {{"id": 1, "width": 1280, "height": 1024, "K": [1000,0,640, 0,1000,512, 0,0,1],
                "world_T_camera": [0,0,-1,18, 1,0,0,0, 0,-1,0,5.5, 0,0,0,1]}}]}}"#
        )
    };
    let good_cal = dir.join("cal.json");
    std::fs::write(&good_cal, cal("[0.01, 0, 0, 0, 0]")).unwrap();
    let csv = dir.join("det.csv");
    let mut rows = String::from("time,camera,u,v\n");
    for i in 0..20 {
        rows.push_str(&format!(
            "{},{},{},500\n",
            0.0002 + i as f64 * 0.007,
            i % 2,
            600 + i
        ));
    }
    rows.push_str("0.5,255,600,500\n-1.0,0,600,500\nNaN,1,600,500\n");
    std::fs::write(&csv, rows).unwrap();
    let out = dir.join("imported.mcap");
    let _ = std::fs::remove_file(&out);
    let run = |cal: &Path| {
        ballrig(&[
            "import",
            "csv",
            csv.to_str().unwrap(),
            "--calibration",
            cal.to_str().unwrap(),
            "--format",
            "generic",
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let o = run(&good_cal);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    for line in [22, 23, 24] {
        assert!(err.contains(&format!("line {line}: not")), "{err}");
    }
    assert!(err.contains("3 rows skipped"), "{err}");
    let (_, v) = info_json(&out);
    assert_eq!(problems(&v), Vec::<String>::new());
    let dets = detections_in(&v);
    assert_eq!(dets, 20);
    let bad_cal = dir.join("bad-cal.json");
    std::fs::write(&bad_cal, cal("\"0.01 0 0 0 0\"")).unwrap();
    let o = run(&bad_cal);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("bad-cal.json: camera 0: `d`"), "{err}");
    // An absurd focal length is refused at import, naming the camera.
    std::fs::write(
        &bad_cal,
        cal("[0.01, 0, 0, 0, 0]").replace("[1000,0,640", "[1e308,0,640"),
    )
    .unwrap();
    let o = run(&bad_cal);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("bad-cal.json: camera 0: fx = 1e308"), "{err}");
}

/// The default fixture rewritten by the mcap crate with `big` bytes on a
/// `/blob` channel inside its one uncompressed chunk, or as an attachment
/// before the messages; `cut_at` keeps that fraction of the file.
fn with_big_record(name: &str, big: usize, as_attachment: bool, cut_at: Option<f64>) -> PathBuf {
    use std::borrow::Cow;
    let src = std::fs::read(root().join("fixtures/default.mcap")).unwrap();
    let meta = rig::session::SessionReader::open(&root().join("fixtures/default.mcap"))
        .unwrap()
        .metadata;
    let path = tmp(name);
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .compression(None)
        // One chunk for the blob; 1 MiB chunks beside an attachment.
        .chunk_size(Some(if as_attachment { 1 << 20 } else { 1 << 30 }))
        .create(std::io::BufWriter::new(
            std::fs::File::create(&path).unwrap(),
        ))
        .unwrap();
    w.write_metadata(&mcap::records::Metadata {
        name: "ballrig.session".into(),
        metadata: meta,
    })
    .unwrap();
    let blob = vec![7u8; big];
    if as_attachment {
        w.attach(&mcap::Attachment {
            log_time: 0,
            create_time: 0,
            name: "blob".into(),
            media_type: "application/octet-stream".into(),
            data: Cow::Borrowed(&blob),
        })
        .unwrap();
    } else {
        let ch = w
            .add_channel(0, "/blob", "application/octet-stream", &BTreeMap::new())
            .unwrap();
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: 0,
                log_time: 1_767_225_600_000_000_000,
                publish_time: 1_767_225_600_000_000_000,
            },
            &blob,
        )
        .unwrap();
    }
    // Channels added by hand (mixing them with `Writer::write`'s own
    // channel ids panics inside the mcap crate).
    let mut ids = std::collections::HashMap::new();
    for m in mcap::MessageStream::new(&src).unwrap() {
        let m = m.unwrap();
        let id = *ids.entry(m.channel.id).or_insert_with(|| {
            let schema = m
                .channel
                .schema
                .as_ref()
                .map_or(0, |s| w.add_schema(&s.name, &s.encoding, &s.data).unwrap());
            w.add_channel(
                schema,
                &m.channel.topic,
                &m.channel.message_encoding,
                &m.channel.metadata,
            )
            .unwrap()
        });
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: id,
                sequence: m.sequence,
                log_time: m.log_time,
                publish_time: m.publish_time,
            },
            &m.data,
        )
        .unwrap();
    }
    w.finish().unwrap();
    drop(w);
    if let Some(f) = cut_at {
        let len = std::fs::metadata(&path).unwrap().len();
        let file = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
        file.set_len((len as f64 * f) as u64).unwrap();
    }
    path
}

/// Records larger than the old fixed 64 MiB guard are valid: a 93 MiB
/// chunk reads whole, and a cut file with a 70 MB attachment near its
/// start reads up to the cut (both read nothing before). The guard is now
/// the file's length (a chunk: 16 times it).
#[test]
fn a_93_mib_chunk_and_a_70_mb_attachment_read() {
    let count = |path: &Path| {
        let mut r = rig::session::SessionReader::open(path).unwrap();
        while r.next().is_some() {}
        let n: u64 = r
            .channels
            .values()
            .filter(|c| c.topic != "/blob")
            .map(|c| c.messages)
            .sum();
        (n, r.problems)
    };
    let (all, _) = count(&root().join("fixtures/default.mcap"));
    let chunk = with_big_record("big-chunk.mcap", 93 << 20, false, None);
    let (n, problems) = count(&chunk);
    assert_eq!(n, all, "{problems}");
    assert_eq!(problems.total(), 0, "{problems}");
    let cut = with_big_record("big-attachment-cut.mcap", 70_000_000, true, Some(0.95));
    let (n, problems) = count(&cut);
    // 95 % of a file that is 5/6 attachment keeps about 70 % of the
    // messages; before, none.
    assert!(n > all / 2 && n < all, "{n} of {all}: {problems}");
    assert_eq!(
        problems.count(rig::session::ProblemKind::Truncated),
        2,
        "{problems}"
    );
    let _ = std::fs::remove_file(&chunk);
    let _ = std::fs::remove_file(&cut);
}

/// `--json FILE|-` means one thing everywhere: with a file, the JSON is the
/// file's and the table is still printed; with `-`, the JSON is all there
/// is on standard output. `--json` without a value is refused.
#[test]
fn json_goes_to_its_file_or_alone_to_standard_output_on_info_simulate_and_replay() {
    let session = tmp("json-sim.mcap");
    let s = session.to_str().unwrap();
    let base = ["simulate", "--shots", "1", "--seed", "5", "--out", s];
    let o = ballrig(&[&base[..], &["--json", "-"]].concat());
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let sim: serde_json::Value = serde_json::from_slice(&o.stdout).expect("only JSON on stdout");
    assert_eq!(sim["shots"], 1);

    let file = tmp("json-sim.json");
    let o = ballrig(&[&base[..], &["--json", file.to_str().unwrap()]].concat());
    assert_eq!(o.status.code(), Some(0));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("camera_0"),
        "the table"
    );
    let from_file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    assert_eq!(from_file["shots"], 1);

    let (code, info) = info_json(&session);
    assert_eq!(code, 0);
    assert_eq!(info["replayable"], true);
    let info_file = tmp("json-info.json");
    let o = ballrig(&["info", s, "--json", info_file.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("camera_0"),
        "the table"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&info_file).unwrap()).unwrap();
    assert_eq!(v, info, "the file holds what standard output would");

    let o = ballrig(&["replay", s, "--fast", "--quiet", "--json", "-"]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).expect("only JSON on stdout");
    assert_eq!(r["complete"], true);

    for args in [
        vec!["info", s, "--json"],
        vec!["simulate", "--shots", "1", "--out", s, "--json"],
    ] {
        let o = ballrig(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(String::from_utf8_lossy(&o.stderr).contains("a value is required for '--json"));
    }
    let o = ballrig(&["info", s, "--json", "-", "--dump", "-"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("only one of them"));
}

/// The ballrig_msgs package (ros/ballrig_msgs/msg, which the files ballrig
/// writes embed) and the session format's tables of those messages say the
/// same fields, in the same order, of the same types.
#[test]
#[ignore = "needs ../shared/spec/session-format.md beside the clone; .ci/run runs it where that is"]
fn the_ballrig_msgs_package_is_the_session_formats_messages() {
    let spec = root().join("../shared/spec/session-format.md");
    let text = std::fs::read_to_string(&spec)
        .unwrap_or_else(|e| panic!("{}: {e}: this test cannot run", spec.display()));
    // Each message: a line with its name in backticks, then its table.
    let mut tables: BTreeMap<String, Vec<(String, String)>> = BTreeMap::new();
    let mut current: Option<String> = None;
    for line in text.lines() {
        let l = line.trim();
        if l.len() > 2 && l.starts_with('`') && l.ends_with('`') && !l[1..l.len() - 1].contains('`')
        {
            current = Some(l.trim_matches('`').to_string());
            continue;
        }
        let Some(name) = &current else { continue };
        if l.is_empty() && tables.contains_key(name) {
            current = None;
            continue;
        }
        let cells: Vec<&str> = l.trim_matches('|').split('|').map(str::trim).collect();
        if cells.len() < 2 || cells[0] == "field" || cells[0].starts_with("---") {
            continue;
        }
        tables
            .entry(name.clone())
            .or_default()
            .push((cells[1].to_string(), cells[0].to_string()));
    }
    let names: Vec<&str> = tables.keys().map(String::as_str).collect();
    assert_eq!(
        names,
        [
            "BallBounce",
            "BallDetection",
            "BallState",
            "PoseKeypoints",
            "ShotEvent",
            "SpinLabel"
        ],
        "the spec's ballrig_msgs messages"
    );
    let dir = root().join("ros/ballrig_msgs/msg");
    for (name, fields) in &tables {
        let path = dir.join(format!("{name}.msg"));
        // The file with its dependencies appended, as a schema carries it.
        let ty = format!("ballrig_msgs/msg/{name}");
        let full = full_definition(&ty);
        assert!(full.starts_with(&std::fs::read_to_string(&path).unwrap()));
        let schema = rig::session::msgdef::parse(&ty, &full)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(
            &schema.types[&format!("ballrig_msgs/{name}")],
            fields,
            "{} against {}",
            path.display(),
            spec.display()
        );
    }
}

/// ROS 2's own interface tooling reads the package: `rosidl translate`
/// (rosidl_adapter, the first step of `rosidl_generate_interfaces`) turns
/// every ros/ballrig_msgs/msg file into IDL, and each IDL struct has the
/// fields ballrig writes, in order, of the matching IDL types.
#[test]
#[ignore = "needs rosidl (Debian's rosidl-tools, python3-catkin-pkg, python3-empy); .ci/run installs them"]
fn rosidl_translates_the_ballrig_msgs_package_to_the_fields_ballrig_writes() {
    let out = std::env::temp_dir().join(format!("ballrig-rosidl-{}", std::process::id()));
    let pkg = root().join("ros/ballrig_msgs");
    let mut msgs: Vec<String> = std::fs::read_dir(pkg.join("msg"))
        .unwrap()
        .map(|e| format!("msg/{}", e.unwrap().file_name().to_string_lossy()))
        .collect();
    msgs.sort();
    assert_eq!(msgs.len(), 9, "{msgs:?}");
    let o = Command::new("rosidl")
        .args(["translate", "--to", "idl", "-o"])
        .arg(&out)
        .arg("ballrig_msgs")
        .args(&msgs)
        .current_dir(&pkg)
        .output()
        .expect("rosidl is installed: this test cannot run without it");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let idl_type = |t: &str| -> String {
        let (base, seq) = match t.strip_suffix("[]") {
            Some(b) => (b, true),
            None => (t, false),
        };
        let b = match base {
            "float64" => "double".to_string(),
            "float32" => "float".to_string(),
            "bool" => "boolean".to_string(),
            p if !p.contains('/') => p.to_string(),
            q => q.replace('/', "::msg::").replace("::msg::msg::", "::msg::"),
        };
        if seq {
            format!("sequence<{b}>")
        } else {
            b
        }
    };
    for m in &msgs {
        let name = m.trim_start_matches("msg/").trim_end_matches(".msg");
        let idl = std::fs::read_to_string(out.join(format!("msg/{name}.idl"))).unwrap();
        let mut body = idl[idl.find(&format!("struct {name} {{")).unwrap()..].to_string();
        // A field's comment in the .msg is an annotation before it in the
        // IDL: `@verbatim (language="comment", text="...")`, over lines.
        while let Some(at) = body.find("@verbatim (") {
            let end = body[at..].find("\")").map_or(body.len(), |e| at + e + 2);
            body.replace_range(at..end, "");
        }
        let fields: Vec<(String, String)> = body
            .lines()
            .skip(1)
            .map(str::trim)
            .take_while(|l| *l != "};")
            .filter(|l| !l.is_empty())
            .map(|l| {
                let (t, n) = l.trim_end_matches(';').rsplit_once(' ').unwrap();
                (t.to_string(), n.to_string())
            })
            .collect();
        let ty = format!("ballrig_msgs/msg/{name}");
        let schema = rig::session::msgdef::parse(&ty, &full_definition(&ty)).unwrap();
        let want: Vec<(String, String)> = schema.types[&format!("ballrig_msgs/{name}")]
            .iter()
            .map(|(t, n)| (idl_type(t), n.clone()))
            .collect();
        assert_eq!(fields, want, "{name}.idl");
    }
}

/// The rig's layers (rig/src/lib.rs), top first.
const LAYERS: [&[&str]; 5] = [
    &[
        "session", "datagram", "truth", "observed", "import", "ball", "sim", "udp",
    ],
    &["drive"],
    &["scoring", "tally", "results", "paired"],
    &["replay", "serve", "ros2"],
    &[
        "calibrate",
        "fit_ball",
        "label",
        "gate",
        "corpus",
        "report",
        "cli",
    ],
];

/// Every top-level module of rig/src and the others its code (tests left
/// out) names as `crate::MODULE`.
fn rig_imports() -> BTreeMap<String, std::collections::BTreeSet<String>> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|x| x == "rs") {
                out.push(p);
            }
        }
    }
    let src = root().join("rig/src");
    let mut files = Vec::new();
    walk(&src, &mut files);
    let mut g: BTreeMap<String, std::collections::BTreeSet<String>> = BTreeMap::new();
    for f in files {
        let rel = f.strip_prefix(&src).unwrap().to_string_lossy().into_owned();
        let top = rel
            .split('/')
            .next()
            .unwrap()
            .trim_end_matches(".rs")
            .to_string();
        if top == "lib" || top == "main" {
            continue;
        }
        let text = std::fs::read_to_string(&f).unwrap();
        let code = text.split("#[cfg(test)]\nmod tests").next().unwrap();
        let uses = g.entry(top.clone()).or_default();
        for (i, _) in code.match_indices("crate::") {
            let name: String = code[i + 7..]
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect();
            if name != top {
                uses.insert(name);
            }
        }
    }
    g
}

#[test]
fn every_rig_module_uses_only_its_layer_and_those_above_and_there_is_no_circle() {
    let g = rig_imports();
    let layer = |m: &str| LAYERS.iter().position(|l| l.contains(&m));
    for (m, uses) in &g {
        let lm = layer(m).unwrap_or_else(|| panic!("rig/src/{m} is in no layer of lib.rs"));
        for u in uses {
            let lu = layer(u).unwrap_or_else(|| panic!("{m} uses {u}, in no layer"));
            assert!(
                lu <= lm,
                "{m} (layer {}) uses {u} (layer {}), below it",
                lm + 1,
                lu + 1
            );
        }
    }
    // Within a layer too, no module reaches back to itself.
    for start in g.keys() {
        let mut stack: Vec<&String> = g[start].iter().collect();
        let mut seen = std::collections::BTreeSet::new();
        while let Some(m) = stack.pop() {
            assert!(m != start, "{start} reaches itself through {seen:?}");
            if seen.insert(m.clone()) {
                stack.extend(g.get(m).into_iter().flatten());
            }
        }
    }
    assert!(g.len() >= 15, "{:?}", g.keys());
}

/// The factor graph's files (estimator/src/fg) name one another by
/// `super::FILE` or `crate::fg::FILE`; no file reaches back to itself
/// (fold.rs and smoother.rs once imported each other).
#[test]
fn the_factor_graph_s_files_import_one_another_without_a_circle() {
    let dir = root().join("estimator/src/fg");
    let mut g: BTreeMap<String, std::collections::BTreeSet<String>> = BTreeMap::new();
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        let Some(name) = p
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_suffix(".rs"))
        else {
            continue;
        };
        if name == "mod" {
            continue;
        }
        let text = std::fs::read_to_string(&p).unwrap();
        let code = text.split("#[cfg(test)]\nmod tests").next().unwrap();
        let uses = g.entry(name.to_string()).or_default();
        for pat in ["super::", "crate::fg::"] {
            for (i, _) in code.match_indices(pat) {
                let m: String = code[i + pat.len()..]
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect();
                if m != name && dir.join(format!("{m}.rs")).exists() {
                    uses.insert(m);
                }
            }
        }
    }
    for start in g.keys() {
        let mut stack: Vec<&String> = g[start].iter().collect();
        let mut seen = std::collections::BTreeSet::new();
        while let Some(m) = stack.pop() {
            assert!(m != start, "fg/{start}.rs reaches itself through {seen:?}");
            if seen.insert(m.clone()) {
                stack.extend(g.get(m).into_iter().flatten());
            }
        }
    }
    assert!(g.len() >= 10, "{:?}", g.keys());
}

/// Every `#[ignore]` test is in `.ci/run`'s list, by the name it has now:
/// there it runs where what it needs is (exactly one test must then pass)
/// or is listed as not run with the reason. A test renamed or added
/// without its line would otherwise never run anywhere.
#[test]
fn every_ignored_test_is_run_or_listed_by_ci_run() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let ci = std::fs::read_to_string(root.join(".ci/run")).unwrap();
    let mut missing = Vec::new();
    let mut n = 0;
    for e in std::fs::read_dir(root.join("tests")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_none_or(|x| x != "rs") {
            continue;
        }
        let text = std::fs::read_to_string(&p).unwrap();
        let target = p.file_stem().unwrap().to_str().unwrap().to_string();
        for (i, _) in text.match_indices("\n#[ignore") {
            let rest = &text[i..];
            let f = rest.find("fn ").expect("an ignored test's fn");
            let name: String = rest[f + 3..]
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect();
            n += 1;
            if !ci.contains(&format!("ignored {target} {name} ")) {
                missing.push(format!("{target}::{name}"));
            }
        }
    }
    assert!(n >= 10, "{n} ignored tests found");
    assert!(missing.is_empty(), "not in .ci/run: {missing:?}");
}
