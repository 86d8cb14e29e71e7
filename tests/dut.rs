//! Trackers under test outside the rig (`ballrig replay --dut`,
//! docs/protocol.md), each a real child process answering over UDP:
//! `ballrig serve --reply`, and a faulty tracker in every way it can fail.

use std::path::Path;
use std::process::Command;

mod common;
use common::{bin, short as session, tmp};

/// One run at a time: a flooding tracker and a real-time replay beside it
/// would measure the machine, not the trackers.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static M: std::sync::Mutex<()> = std::sync::Mutex::new(());
    M.lock().unwrap_or_else(|e| e.into_inner())
}

/// A loopback port nobody holds now.
fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Replays the session to `cmd` listening on `port`; the exit code and the
/// results JSON (with what the replay printed, under `_stderr`).
fn replay_to(
    name: &str,
    port: u16,
    cmd: &str,
    rate: &str,
    budget: &str,
) -> (i32, serde_json::Value) {
    replay_to_addr(name, &format!("127.0.0.1:{port}"), cmd, rate, budget)
}

/// As `replay_to`, the tracker at `addr`.
fn replay_to_addr(
    name: &str,
    addr: &str,
    cmd: &str,
    rate: &str,
    budget: &str,
) -> (i32, serde_json::Value) {
    let json = tmp(&format!("{name}.json"));
    let out = Command::new(bin())
        .arg("replay")
        .arg(session())
        .args(["--quiet", "--rate", rate, "--budget", budget, "--dut", addr])
        .args(["--dut-cmd", cmd, "--json"])
        .arg(&json)
        .output()
        .unwrap();
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    v["_stderr"] = String::from_utf8_lossy(&out.stderr).into();
    let log = json.with_extension("dut-stderr.log");
    v["_dut_stderr"] = std::fs::read_to_string(log).unwrap_or_default().into();
    (out.status.code().unwrap_or(-1), v)
}

/// `ballrig serve` as the tracker under test: with nothing late, its
/// landing errors scored from outside are exactly the in-process fast
/// replay's, and its end-to-end times include the injected 1 ms and the
/// loopback round trip. The service sheds nothing (`--shed-after 0`), so a
/// loaded machine cannot change what it states; and the deadline is 250 ms
/// (the worst answer measured here took 8.3 ms, a loaded CI machine has
/// taken more than the default 5 ms), so that nothing is late is made true
/// and then checked, not hoped for: a prediction past its deadline would be
/// scored by an older one.
#[test]
fn ballrig_serve_under_test_scores_from_outside_as_the_fast_replay_in_process() {
    let _one = serial();
    let port = free_port();
    let cmd = format!(
        "{} serve --reply --session-time --shed-after 0 --listen 127.0.0.1:{port} --calibration {}",
        bin(),
        session().display()
    );
    let (code, r) = replay_to("serve", port, &cmd, "1", "250ms");
    assert_eq!(code, 0, "{r}");
    assert_eq!(r["deadline_misses"], 0, "nothing late at 250 ms: {r}");
    let fast = Command::new(bin())
        .arg("replay")
        .arg(session())
        .args(["--fast", "--json", "-"])
        .output()
        .unwrap();
    let f: serde_json::Value = serde_json::from_slice(&fast.stdout).unwrap();
    assert_eq!(r["complete"], true);
    assert_eq!(
        r["landing_rmse_m"], f["landing_rmse_m"],
        "scored from outside"
    );
    assert_eq!(r["shots"], f["shots"]);
    let d = &r["dut"];
    assert_eq!(
        (d["name"].as_str(), d["ready"].as_bool()),
        (Some("ballrig serve"), Some(true))
    );
    assert_eq!(d["never_answered"], 0);
    assert_eq!(d["stale"], 0);
    assert_eq!(d["detections_sent"], f["detections"]["received"]);
    assert!(d["ended"].as_str().unwrap().contains("SIGTERM"), "{d}");
    let e2e = r["latency_us"]["end_to_end"]["p50"].as_f64().unwrap();
    assert!(
        e2e > 1000.0 && e2e < 3000.0,
        "1 ms injected plus the round trip: {e2e} us"
    );
}

/// A tracker that fails in any way never stops the run: it completes, the
/// results are complete and say what the tracker did, and a run in which
/// it stated nothing exits 1 (a failure, not an error).
#[test]
fn a_faulty_tracker_never_stops_the_run_and_the_results_say_what_it_did() {
    let _one = serial();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/dut/faulty_tracker.py");
    for mode in [
        "silent", "die", "late", "garbage", "unknown", "flood", "early",
    ] {
        let port = free_port();
        let cmd = format!("python3 {} {mode} {port}", script.display());
        let (code, r) = replay_to(mode, port, &cmd, "4", "5ms");
        let d = &r["dut"];
        let n = |k: &str| d[k].as_u64().unwrap();
        assert_eq!(r["complete"], true, "{mode}: {r}");
        assert_eq!(code, 1, "{mode}: it never states a landing");
        let sent = n("detections_sent");
        assert!(sent > 2000, "{mode}: {d}");
        match mode {
            "silent" => {
                assert_eq!((n("predictions"), n("never_answered")), (0, sent));
                assert_eq!(r["deadline_misses"].as_u64(), Some(sent));
                assert!(d["first_prediction_s"].is_null());
            }
            "die" => {
                assert!(d["ended"].as_str().unwrap().contains("exited"), "{d}");
                assert!(
                    n("never_answered") > sent / 4 && n("predictions") > 0,
                    "{d}"
                );
            }
            "late" => {
                // The rig hears it out (it listens until every detection is
                // answered or the tracker falls quiet), and what a loaded
                // machine queues is kept in both sockets' 4 MiB buffers.
                assert_eq!(n("never_answered"), 0, "{d}");
                assert_eq!(d["kernel_drops"].as_u64(), Some(0), "{d}");
                assert_eq!(r["deadline_misses"].as_u64(), Some(sent), "50 ms > 5 ms");
                // At least the 50 ms it waits; how much more is the
                // machine's (under 60 ms idle, 61.5 ms beside a busy loop): the
                // upper bound is for a rig that mismeasures, not for load.
                let p50 = r["latency_us"]["end_to_end"]["p50"].as_f64().unwrap();
                assert!((50_000.0..1_000_000.0).contains(&p50), "{p50} us");
            }
            "garbage" => {
                assert_eq!(n("predictions"), 0);
                let m = d["malformed"].as_object().unwrap();
                for kind in [
                    "truncated",
                    "oversized",
                    "wrong_magic",
                    "bad_version",
                    "bad_checksum",
                ] {
                    assert!(m[kind].as_u64().unwrap() > sent / 6, "{kind}: {m:?}");
                }
            }
            "unknown" => {
                // Every answer names a number never sent: each one that
                // arrives is counted unknown, none as a prediction. How
                // many arrive depends on the machine (all of them here
                // idle; 2,459 of 2,823 in one loaded CI run, the rest lost
                // on loopback): the bound is half.
                assert_eq!(n("predictions"), 0, "{d}");
                assert!(n("unknown_seq") > sent / 2, "{d}");
            }
            "flood" => {
                // Twenty answers a detection; what a full socket buffer
                // drops is never answered, every repeat is stale.
                let answered = sent - n("never_answered");
                assert!(
                    answered > sent / 2 && n("predictions") > 5 * answered,
                    "{d}"
                );
                assert_eq!(n("stale"), n("predictions") - answered, "{d}");
            }
            "early" => {
                // Answers to detections not yet sent are counted and never
                // timed or scored: the honest answers alone are timed, from
                // the rig's 1 ms on, and the first prediction comes after
                // the first detection.
                assert!(n("acausal") > sent / 2, "{d}");
                // Each detection's own answer; a "1,000 later" one that a
                // loaded machine delayed past that detection's send is a
                // prediction like any other.
                assert!(n("predictions") >= sent, "{d}");
                assert_eq!(n("never_answered"), 0, "{d}");
                let p50 = r["latency_us"]["end_to_end"]["p50"].as_f64().unwrap();
                assert!(p50 > 100.0, "timed by honest answers only: {p50} us");
                assert!(d["first_prediction_s"].as_f64().unwrap() > 0.0, "{d}");
            }
            _ => unreachable!(),
        }
    }
}

/// A budgets run can gate a tracker that is not ballrig: `ballrig serve`
/// under test passes its limits, a silent tracker fails them with named
/// checks (exit 1, a failure, not an error), and the results say why.
#[test]
fn the_gate_holds_a_tracker_under_test_to_its_budgets() {
    let _one = serial();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/dut/faulty_tracker.py");
    let (good, bad) = (free_port(), free_port());
    // serve misses none at real time on an idle machine (2,823 detections),
    // the silent tracker all of them: the limit is far from both, so a
    // loaded machine's late answers cannot turn the verdict.
    let limits = "[run.budgets.ci]\nnever_answered_max = 0\ndeadline_misses_max = 1000\nlanding_second_m = [3.0, 2.0, 1.0, 0.5]\n";
    let budgets = format!(
        "[[run]]\nname = 'serve'\nsession = '{s}'\nmode = 'realtime'\ndut = '127.0.0.1:{good}'\n\
         dut_cmd = '{bin} serve --reply --session-time --shed-after 0 --listen 127.0.0.1:{good} --calibration {s}'\n{limits}\
         [[run]]\nname = 'silent'\nsession = '{s}'\nmode = 'realtime'\nrate = 4.0\ndut = '127.0.0.1:{bad}'\n\
         dut_cmd = 'python3 {py} silent {bad}'\n{limits}",
        s = session().display(),
        bin = bin(),
        py = script.display(),
    );
    let file = tmp("dut-budgets.toml");
    std::fs::write(&file, budgets).unwrap();
    let results = tmp("dut-gate");
    let out = Command::new(bin())
        .args(["gate", "--profile", "ci", "--budgets"])
        .arg(&file)
        .arg("--results")
        .arg(&results)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(1),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let verdict = |run: &str, check: &str| {
        text.lines()
            .find(|l| l.starts_with(run) && l.contains(check))
            .unwrap_or_else(|| panic!("no {run} {check} line in\n{text}"))
            .to_string()
    };
    for check in [
        "never_answered",
        "deadline_misses",
        "landing_second_stage4_m",
    ] {
        assert!(
            verdict("serve", check).ends_with("pass"),
            "{}",
            verdict("serve", check)
        );
        assert!(
            verdict("silent", check).ends_with("FAIL"),
            "{}",
            verdict("silent", check)
        );
    }
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(results.join("silent.json")).unwrap())
            .unwrap();
    assert_eq!(
        (r["complete"].as_bool(), r["dut"]["predictions"].as_u64()),
        (Some(true), Some(0))
    );
    assert!(results.join("silent.dut-stderr.log").is_file());
}

/// A replay that cannot own its tracker's port, or whose `--dut` names no
/// one tracker, refuses to start (exit 2, naming `--dut`): the command is
/// never run and no results file is claimed. IPv6 loopback is a tracker
/// address like any other.
#[test]
fn a_tracker_address_the_run_cannot_own_is_refused_before_anything_starts() {
    let _one = serial();
    let held = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = held.local_addr().unwrap().port();
    for (addr, want) in [
        (
            format!("127.0.0.1:{port}"),
            "already held by another process",
        ),
        ("127.0.0.1:0".to_string(), "port 0"),
        ("255.255.255.255:9870".to_string(), "broadcast"),
        ("0.0.0.0:9870".to_string(), "unspecified"),
    ] {
        let marker = tmp("started-marker");
        let json = tmp("refused.json");
        let _ = std::fs::remove_file(&marker);
        let _ = std::fs::remove_file(&json);
        let out = Command::new(bin())
            .arg("replay")
            .arg(session())
            .args(["--quiet", "--dut", &addr, "--dut-cmd"])
            .arg(format!("touch {}; sleep 30", marker.display()))
            .arg("--json")
            .arg(&json)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{addr}: {err}");
        assert!(
            err.contains(&format!("--dut {addr}")) && err.contains(want),
            "{err}"
        );
        assert!(!marker.exists(), "{addr}: the tracker was started");
        assert!(!json.exists(), "{addr}: a results file was claimed");
    }
    drop(held);
    // IPv6 loopback: sent to and listened on like IPv4 (the faulty tracker
    // listens on IPv4 only, so nothing answers and nothing is stated).
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/dut/faulty_tracker.py");
    let port = free_port();
    let cmd = format!("python3 {} silent {port}", script.display());
    let (code, r) = replay_to_addr("v6", &format!("[::1]:{port}"), &cmd, "8", "5ms");
    assert_eq!(code, 1, "{}", r["_stderr"]);
    assert_eq!(r["complete"], true);
    assert!(
        r["dut"]["detections_sent"].as_u64().unwrap() > 2000,
        "{}",
        r["dut"]
    );
}

/// A tracker that floods its standard error fills no disk: the log beside
/// the results stops at the cap and says how much more was dropped, and
/// the results count it.
#[test]
fn a_tracker_flooding_its_standard_error_is_kept_to_the_cap() {
    let _one = serial();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/dut/faulty_tracker.py");
    let port = free_port();
    let cmd = format!("python3 {} chatty {port}", script.display());
    let (code, r) = replay_to("chatty", port, &cmd, "8", "5ms");
    assert_eq!(code, 1, "it states nothing: {r}");
    let log = tmp("chatty.dut-stderr.log");
    let size = std::fs::metadata(&log).unwrap().len();
    let cap = rig::replay::dut::STDERR_CAP_BYTES;
    let dropped = r["dut"]["stderr_dropped_bytes"].as_u64().unwrap();
    eprintln!("stderr log {size} bytes, {dropped} dropped");
    assert!(size > cap && size < cap + 200, "{size} bytes on disk");
    assert!(dropped > 0, "{}", r["dut"]);
    let tail = std::fs::read(&log).unwrap();
    let tail = String::from_utf8_lossy(&tail[tail.len() - 150..]).to_string();
    assert!(
        tail.contains(&format!("{dropped} more bytes were dropped")),
        "{tail}"
    );
}

/// A tracker that exits before it says it is ready is a failed start, not
/// a run against no one: exit 2 naming `--dut-cmd` and how it ended, what
/// its shell started stopped with it, its standard error kept, and no
/// results file left (before, the rig replayed 95 s to nobody and left a
/// results file of 1 MiB).
#[test]
fn a_tracker_that_exits_before_it_is_ready_is_a_failed_start_that_leaves_nothing() {
    let _one = serial();
    let json = tmp("died-at-start.json");
    let log = json.with_extension("dut-stderr.log");
    let _ = std::fs::remove_file(&json);
    // A child of its shell, in its process group, outliving the shell.
    let marker = format!("sleep {}", 3000 + std::process::id() % 1000);
    let started = std::time::Instant::now();
    let out = Command::new(bin())
        .arg("replay")
        .arg(session())
        .args(["--quiet", "--dut", &format!("127.0.0.1:{}", free_port())])
        .arg("--dut-cmd")
        .arg(format!("{marker} & echo cannot open the model >&2; exit 3"))
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--dut-cmd")
            && err.contains("exited before it said it was ready")
            && err.contains("exit status: 3"),
        "{err}"
    );
    assert!(
        started.elapsed() < std::time::Duration::from_secs(10),
        "no replay ran"
    );
    assert!(!json.exists(), "a results file was left");
    let kept = std::fs::read_to_string(&log).unwrap();
    assert!(kept.contains("cannot open the model"), "{kept}");
    std::thread::sleep(std::time::Duration::from_millis(200));
    let ps = Command::new("pgrep")
        .args(["-f", &marker])
        .output()
        .unwrap();
    assert!(
        ps.stdout.is_empty(),
        "what its shell started is still running: {}",
        String::from_utf8_lossy(&ps.stdout)
    );
}
