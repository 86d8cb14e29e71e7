//! The command line against hostile input: outputs that would destroy an
//! input or a device, absurd numbers, a clock that jumps to another
//! century, a FIFO for a session, and the exit codes CI relies on.

use rig::session::{Payload, Record, SessionReader, SessionWriter};
use std::path::PathBuf;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_ballrig")
}

fn ballrig(args: &[&str]) -> Output {
    Command::new(bin())
        .args(args)
        .output()
        .expect("ballrig runs")
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ballrig-hostile-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn fixture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/default.mcap")
}

const T0: u64 = 1_767_225_600_000_000_000;

/// The default fixture's first `secs` seconds through `f`, into `name`.
fn cut(name: &str, secs: u64, mut f: impl FnMut(&mut Vec<Record>)) -> PathBuf {
    let dst = tmp(name);
    let mut r = SessionReader::open(&fixture()).unwrap();
    let mut recs = Vec::new();
    while let Some(rec) = r.next() {
        if rec.log_time < T0 + secs * 1_000_000_000 {
            recs.push(rec);
        }
    }
    f(&mut recs);
    let mut w = SessionWriter::create(&dst, &r.metadata.clone()).unwrap();
    for rec in &recs {
        w.write_record(rec).unwrap();
    }
    w.finish().unwrap()
}

/// The child's exit status, or `None` (and the child killed) when it has
/// not ended within `limit`.
fn wait_for(child: &mut std::process::Child, limit: Duration) -> Option<std::process::ExitStatus> {
    let t = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return Some(s);
        }
        if t.elapsed() > limit {
            child.kill().unwrap();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn no_output_option_can_overwrite_the_session_by_any_name() {
    let session = tmp("victim.mcap");
    std::fs::copy(fixture(), &session).unwrap();
    let before = std::fs::read(&session).unwrap();
    let link = tmp("victim-link.mcap");
    let hard = tmp("victim-hard.mcap");
    let _ = std::fs::remove_file(&link);
    let _ = std::fs::remove_file(&hard);
    std::os::unix::fs::symlink(&session, &link).unwrap();
    std::fs::hard_link(&session, &hard).unwrap();
    let s = session.to_str().unwrap();
    for opt in ["--out", "--json", "--trace", "--export-tracks"] {
        for target in [&session, &link, &hard] {
            let o = ballrig(&[
                "replay",
                s,
                "--fast",
                "--quiet",
                opt,
                target.to_str().unwrap(),
            ]);
            assert_eq!(o.status.code(), Some(2), "{opt} {target:?}: {}", stderr(&o));
            assert!(
                stderr(&o).contains("is the input SESSION"),
                "{}",
                stderr(&o)
            );
        }
    }
    for args in [
        vec!["info", s, "--dump", s],
        vec!["calibrate", s, "--out", s],
        vec!["label", s, "--out", s],
        vec!["serve", "--calibration", s, "--json", s],
    ] {
        let o = ballrig(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
    }
    assert_eq!(
        std::fs::read(&session).unwrap(),
        before,
        "the session is intact"
    );
}

#[test]
fn outputs_that_are_devices_fifos_or_folders_are_refused_before_the_run() {
    let short = cut("short-out.mcap", 3, |_| {});
    let s = short.to_str().unwrap();
    let dir = tmp("a-folder");
    std::fs::create_dir_all(&dir).unwrap();
    let d = dir.to_str().unwrap();
    for (opt, target, says) in [
        ("--out", "/dev/full", "a character device"),
        ("--json", "/dev/null", "a character device"),
        ("--export-tracks", d, "a directory"),
        ("--trace", d, "a directory"),
        ("--out", "/no/such/folder/x.mcap", "does not exist"),
    ] {
        let t = Instant::now();
        let o = ballrig(&["replay", s, "--fast", "--quiet", opt, target]);
        assert_eq!(o.status.code(), Some(2), "{opt} {target}: {}", stderr(&o));
        assert!(stderr(&o).contains(says), "{}", stderr(&o));
        // Refused up front, not after the run: no provisional results left.
        assert!(t.elapsed() < Duration::from_secs(2), "{opt} {target}");
    }
    use std::os::unix::fs::FileTypeExt;
    let full = std::fs::metadata("/dev/full").unwrap();
    assert!(
        full.file_type().is_char_device(),
        "/dev/full is still a device"
    );
    let o = ballrig(&["simulate", "--shots", "1", "--out", "/dev/full"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

#[test]
fn a_fifo_for_a_session_is_refused_without_blocking() {
    let fifo = tmp("session.fifo");
    let _ = std::fs::remove_file(&fifo);
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: a path we own, a valid C string.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let f = fifo.to_str().unwrap();
    for args in [
        vec!["info", f],
        vec!["replay", f, "--fast"],
        vec!["calibrate", f, "--out", "/tmp/never.mcap"],
    ] {
        let mut child = Command::new(bin())
            .args(&args)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let status = wait_for(&mut child, Duration::from_secs(5));
        assert_eq!(
            status.and_then(|s| s.code()),
            Some(2),
            "{args:?} blocked or passed"
        );
    }
}

#[test]
fn durations_past_a_day_and_fractions_past_one_are_refused() {
    for args in [
        ["--latency", "1e300s"],
        ["--jitter", "9223372036854775807"],
        ["--budget", "=-1ms"],
        ["--loss", "1.5"],
        ["--rate", "0"],
        ["--rate", "NaN"],
        ["--inject-stall", "1e300s:1ms"],
    ] {
        let arg = format!("{}{}", args[0], args[1]);
        let (a, b) = match args[1].strip_prefix('=') {
            Some(_) => (arg.as_str(), None),
            None => (args[0], Some(args[1])),
        };
        let mut v = vec!["replay", "--fast", a];
        v.extend(b);
        let o = ballrig(&v);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(stderr(&o).contains(args[0]), "{args:?}: {}", stderr(&o));
    }
}

#[test]
fn a_run_that_scores_nothing_fails() {
    // Calibration only: no detection, no shot.
    let empty = cut("no-detections.mcap", 3, |recs| {
        recs.retain(|r| matches!(r.payload, Payload::CameraInfo { .. } | Payload::Tf(_)))
    });
    let o = ballrig(&["replay", empty.to_str().unwrap(), "--fast", "--quiet"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("nothing was scored"), "{}", stderr(&o));
    // Every datagram lost.
    let short = cut("short-loss.mcap", 10, |_| {});
    let o = ballrig(&[
        "replay",
        short.to_str().unwrap(),
        "--fast",
        "--quiet",
        "--loss",
        "1.0",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let o = ballrig(&["replay", short.to_str().unwrap(), "--fast", "--quiet"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
}

/// Six seconds of the fixture plus one detection logged years later: `info`
/// names it, and a real-time replay closes the gap and ends (it waited
/// until killed). In 2037 (a stamp ROS's int32 seconds still hold) the gap
/// is named `time_gap`; in 2200 the header's stamp cannot follow and the
/// detection is refused as `bad_stamp`.
#[test]
fn a_far_future_log_time_is_named_and_does_not_hang_a_real_time_replay() {
    for (name, log_ns, stamp_follows, kind) in [
        ("2037", 2_114_380_800_000_000_000u64, true, "time_gap"),
        ("2200", 7_258_118_400_000_000_000, false, "bad_stamp"),
    ] {
        let path = cut(&format!("far-future-{name}.mcap"), 6, |recs| {
            let mut det = recs
                .iter()
                .rev()
                .find(|r| matches!(r.payload, Payload::Detection { .. }))
                .unwrap()
                .clone();
            det.log_time = log_ns;
            det.publish_time = log_ns;
            if let Payload::Detection { det: d, .. } = &mut det.payload {
                if stamp_follows {
                    d.header.stamp_ns = log_ns as i64;
                }
            }
            recs.push(det);
        });
        let p = path.to_str().unwrap();
        let o = ballrig(&["info", p, "--json", "-"]);
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(v["problems"][kind], 1, "{name}: {}", v["problem_lines"]);
        let json = tmp(&format!("far-future-{name}.json"));
        let mut child = Command::new(bin())
            .args(["replay", p, "--quiet", "--json"])
            .arg(&json)
            .stdout(Stdio::null())
            .spawn()
            .unwrap();
        let t = Instant::now();
        let status = wait_for(&mut child, Duration::from_secs(60))
            .unwrap_or_else(|| panic!("{name}: the replay hangs"));
        // Six seconds of session and the one-second closed gap.
        assert!(
            t.elapsed() < Duration::from_secs(20),
            "{name}: {:?}",
            t.elapsed()
        );
        let r: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        assert_eq!(r["complete"], true, "{name}");
        assert_eq!(
            r["session_problems"][kind], 1,
            "{name}: {}",
            r["session_problems"]
        );
        assert!(status.code().is_some_and(|c| c <= 1), "{name}: {status:?}");
    }
}

/// A shot event whose contact is at i64::MIN or i64::MAX (it made every
/// detection of the session `late`) is refused as `bad_stamp`; the shots
/// still replay as without it.
#[test]
fn a_shot_contact_at_the_ends_of_time_is_refused() {
    let clean = cut("shot-clean.mcap", 12, |_| {});
    for (name, contact) in [("min", i64::MIN), ("max", i64::MAX)] {
        let path = cut(&format!("shot-{name}.mcap"), 12, |recs| {
            let mut shot = recs
                .iter()
                .find(|r| matches!(r.payload, Payload::Shot(_)))
                .unwrap()
                .clone();
            if let Payload::Shot(s) = &mut shot.payload {
                s.header.stamp_ns = contact;
                s.shot_id = 999;
            }
            shot.log_time += 1;
            recs.push(shot);
            recs.sort_by_key(|r| r.log_time);
        });
        let o = ballrig(&["info", path.to_str().unwrap(), "--json", "-"]);
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(
            v["problems"]["bad_stamp"], 1,
            "{name}: {}",
            v["problem_lines"]
        );
        let run = |p: &PathBuf| {
            let json = tmp(&format!("shot-{name}.json"));
            let o = ballrig(&[
                "replay",
                p.to_str().unwrap(),
                "--fast",
                "--quiet",
                "--json",
                json.to_str().unwrap(),
            ]);
            assert_eq!(o.status.code(), Some(0), "{name}: {}", stderr(&o));
            let r: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
            (r["detections"]["late"].clone(), r["landing_rmse_m"].clone())
        };
        assert_eq!(run(&path), run(&clean), "{name}");
    }
}

/// A results file whose figures are out of any range ballrig writes (means
/// of -1e308 and 1e308 once hung `report` with its memory growing) is
/// refused at once, naming the file and the key, by `report` and by
/// `report --baseline`; nothing is drawn from it.
#[test]
fn results_with_figures_out_of_range_are_refused_naming_file_and_key() {
    let session = cut("range.mcap", 12, |_| {});
    let good = tmp("range-good");
    std::fs::create_dir_all(&good).unwrap();
    let o = ballrig(
        &[
            "replay",
            session.to_str().unwrap(),
            "--fast",
            "--quiet",
            "--json",
        ]
        .iter()
        .copied()
        .chain([good.join("run.json").to_str().unwrap()])
        .collect::<Vec<_>>(),
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let text = std::fs::read_to_string(good.join("run.json")).unwrap();
    for (key, value, want) in [
        (
            "first",
            "-1e308",
            "landing_rmse_m.first.mean[0] = -1e+308 is out of range",
        ),
        (
            "second",
            "1e308",
            "landing_rmse_m.second.mean[0] = 1e+308 is out of range",
        ),
        (
            "second",
            "20000",
            "landing_rmse_m.second.mean[0] = 20000 is out of range",
        ),
    ] {
        let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
        v["landing_rmse_m"][key]["mean"][0] = serde_json::from_str(value).unwrap();
        let bad = tmp(&format!("range-bad-{key}-{value}"));
        std::fs::create_dir_all(&bad).unwrap();
        let file = bad.join("run.json");
        std::fs::write(&file, serde_json::to_string(&v).unwrap()).unwrap();
        for baseline in [None, Some(&good)] {
            let mut cmd = Command::new(bin());
            cmd.args(["report", "--results"]).arg(&bad);
            if let Some(b) = baseline {
                cmd.arg("--baseline").arg(b);
            }
            let mut child = cmd
                .arg("--out")
                .arg(tmp("range-report"))
                .stderr(std::process::Stdio::piped())
                .stdout(std::process::Stdio::null())
                .spawn()
                .unwrap();
            let status = wait_for(&mut child, Duration::from_secs(20));
            let mut err = String::new();
            use std::io::Read;
            child
                .stderr
                .take()
                .unwrap()
                .read_to_string(&mut err)
                .unwrap();
            assert_eq!(status.and_then(|s| s.code()), Some(2), "{value}: {err}");
            assert!(
                err.contains(file.to_str().unwrap()) && err.contains(want),
                "{err}"
            );
        }
    }
}

/// `fit-ball` counts each session once and never blames a file it did not
/// write: one session given twice (by the same path, `./`, or a hard
/// link) is refused naming both; a fit outside a constant's physical range
/// (e0 1.049 from an 8-shot session) is that constant not determined,
/// named, with the prior's value kept and the fit's JSON written.
#[test]
fn fit_ball_counts_each_session_once_and_refuses_a_fit_out_of_range_by_name() {
    let s = tmp("fit8.mcap");
    let o = ballrig(&[
        "simulate",
        "--shots",
        "8",
        "--seed",
        "3",
        "--out",
        s.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let link = tmp("fit8-link.mcap");
    let _ = std::fs::remove_file(&link);
    std::fs::hard_link(&s, &link).unwrap();
    let dotted = format!("{}/./{}", s.parent().unwrap().display(), "fit8.mcap");
    let out = tmp("fit8-ball.toml");
    for twice in [s.to_str().unwrap(), dotted.as_str(), link.to_str().unwrap()] {
        let o = ballrig(&[
            "fit-ball",
            s.to_str().unwrap(),
            twice,
            "--out",
            out.to_str().unwrap(),
        ]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains("are the same file: give each once"), "{err}");
        assert!(!out.exists());
    }
    let json = tmp("fit8.json");
    let o = ballrig(&[
        "fit-ball",
        s.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("restitution_e0 not determined") && err.contains("outside the physical range"),
        "{err}"
    );
    assert!(
        !err.contains(&format!("{}: key", out.display())),
        "blames the output: {err}"
    );
    assert!(!out.exists(), "nothing determined, nothing written");
    let f: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(
        f["refused"]
            .to_string()
            .contains("outside the physical range"),
        "{f}"
    );
}

/// A session whose shots have no truth for the second landing (its
/// `/truth/bounce` index 2 records removed): coverage, first statement and
/// horizons for that landing are null with the reason, never 0 or 1; the
/// first landing's are scored as before.
#[test]
fn a_landing_without_truth_has_null_coverage_and_horizons_with_the_reason() {
    let s = cut("no-second-bounce.mcap", 20, |recs| {
        recs.retain(|r| !matches!(&r.payload, Payload::TruthBounce(b) if b.index == 2))
    });
    let json = tmp("no-second-bounce.json");
    let o = ballrig(&[
        "replay",
        s.to_str().unwrap(),
        "--fast",
        "--quiet",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for key in [
        "landing_coverage",
        "first_statement_s",
        "landing_at_horizon_m",
    ] {
        let b = &r[key];
        assert!(b["second"].is_null(), "{key}: {b}");
        let why = b["why"]["second"].as_str().unwrap_or_default();
        assert!(
            why.contains("no shot has a true second bounce"),
            "{key}: {b}"
        );
        assert!(
            b["first"].is_object() || b["first"].is_array(),
            "{key}: {b}"
        );
    }
    let cov = r["landing_coverage"]["first"][1].as_f64().unwrap();
    assert!(cov > 0.9 && cov <= 1.0, "{cov}");
}
