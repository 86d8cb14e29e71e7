//! The replay rig end to end: real time with nothing late equals fast; a
//! replay stopped by SIGINT/SIGTERM leaves complete, readable outputs marked
//! interrupted; the udp transport delivers every datagram to the field
//! service; `ballrig serve` counts and drops every kind of malformed
//! datagram and keeps serving.

use ballrig_timing::time::SessionTime;
use rig::datagram::{Datagram, Payload, DETECTION_SIZE, PREDICTION_MAGIC};
use rig::drive::SpinPriorMode;
use rig::replay::realtime::RealtimeOptions;
use rig::replay::{run_fast, run_realtime, ReplayOptions, Transport};
use rig::results::Results;
use rig::session::{ProblemKind, SessionReader};
use std::io::{BufRead, BufReader};
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

/// Real-time runs and the tests that time or sample a process share the
/// two cores: one at a time.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static M: std::sync::Mutex<()> = std::sync::Mutex::new(());
    M.lock().unwrap_or_else(|e| e.into_inner())
}

/// Starts `ballrig serve` (or a command that runs it) and waits for its
/// first line, `listening on ADDR`: the child and the address.
fn listening(cmd: &mut Command) -> (std::process::Child, String) {
    let mut child = cmd.stdout(Stdio::piped()).spawn().unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.as_mut().unwrap())
        .read_line(&mut line)
        .unwrap();
    let addr = line
        .trim()
        .strip_prefix("listening on ")
        .unwrap_or_else(|| panic!("not the address line: {line:?}"))
        .to_string();
    (child, addr)
}

mod common;
use common::{bin, short, tmp};

fn opts(session: &Path) -> ReplayOptions {
    ReplayOptions {
        spin_prior: SpinPriorMode::Label,
        ..ReplayOptions::new(session)
    }
}

type Trace = Vec<(u64, [f64; 3], Option<[f64; 3]>, Option<[f64; 3]>)>;

fn collect(e: &rig::replay::Event, v: &mut Trace) {
    if let Some(p) = e.fed() {
        if let Some(est) = p.estimate {
            v.push((
                p.delivery.seq,
                est.state.p.into(),
                est.first.map(|l| l.p.into()),
                est.second.map(|l| l.p.into()),
            ));
        }
    }
}

#[test]
fn a_real_time_replay_with_nothing_late_gives_the_fast_estimates() {
    let _one = serial();
    // With the TCN prior: its timing (pose window complete, track standing)
    // follows arrival order, which real time must reproduce too.
    let o = ReplayOptions {
        spin_prior: SpinPriorMode::Tcn,
        ..opts(short())
    };
    let mut fast = Trace::new();
    run_fast(&o, |e| collect(e, &mut fast)).unwrap();
    // A shared machine can delay the replayer past the 1 ms margin; such a
    // run is recognised (out of order) and repeated.
    for attempt in 0..3 {
        let mut rt = Trace::new();
        let ro = RealtimeOptions {
            rate: 1.0,
            cores: Some((0, 1)),
            budget: ballrig_timing::time::Budget::DEFAULT,
            ..RealtimeOptions::new(Arc::new(AtomicBool::new(false)))
        };
        let (r, m) =
            run_realtime(&o, &ro, Transport::Inproc, |e| collect(e, &mut rt), |_| {}).unwrap();
        assert_eq!(r.mode, rig::results::Mode::Realtime);
        assert!(r.latency_us.end_to_end.is_some() && r.latency_us.pacing_error.is_some());
        if m.out_of_order > 0 {
            eprintln!(
                "attempt {attempt}: {} deliveries out of order; again",
                m.out_of_order
            );
            continue;
        }
        assert_eq!(rt.len(), fast.len());
        assert!(rt == fast, "real-time estimates differ from fast ones");
        return;
    }
    panic!("no real-time run without late deliveries in 3 attempts");
}

/// The fast runner and the driver time everything by the clock they are
/// given: on a manual clock that never moves, every compute and work time
/// is exactly 0 and the run takes no time, and the estimates are those of
/// the machine's clock.
#[test]
fn a_fast_replay_on_a_manual_clock_measures_nothing_and_states_the_same() {
    let o = ReplayOptions {
        spin_prior: SpinPriorMode::Tcn,
        ..opts(short())
    };
    let mut real = Trace::new();
    let r = run_fast(&o, |e| collect(e, &mut real)).unwrap();
    let manual_clock = std::sync::Arc::new(ballrig_timing::clock::Manual::default());
    manual_clock.set(123_456_789);
    let clock: std::sync::Arc<dyn ballrig_timing::clock::Clock> = manual_clock;
    let mut manual = Trace::new();
    let m = rig::replay::Prepared::new(&o, &clock)
        .and_then(|p| p.run_fast(&o, None, clock, |e| collect(e, &mut manual)))
        .unwrap();
    assert!(!manual.is_empty() && manual == real, "the same estimates");
    let c = m.latency_us.compute.expect("compute recorded");
    let w = m.work_us.expect("work recorded");
    // 1 ns, 0.001 us, is the histogram's least value.
    assert_eq!((c.max, w.max, m.wall_s), (0.001, 0.001, 0.0));
    assert!(
        r.latency_us.compute.unwrap().max > 0.0,
        "the machine's clock moves"
    );
    let tcn = m.tcn.expect("tcn block");
    assert_eq!(
        (tcn.priors, tcn.inference_us_max),
        (2, Some(0.0)),
        "raw ns, not a histogram"
    );
}

#[test]
fn the_udp_transport_delivers_every_datagram_to_the_service() {
    let _one = serial();
    let o = opts(short());
    let ro = RealtimeOptions {
        rate: 2.0,
        cores: Some((0, 1)),
        budget: ballrig_timing::time::Budget::DEFAULT,
        ..RealtimeOptions::new(Arc::new(AtomicBool::new(false)))
    };
    let o = ReplayOptions {
        spin_prior: SpinPriorMode::Tcn,
        ..o
    };
    let (r, _) = run_realtime(&o, &ro, Transport::Udp, |_| {}, |_| {}).unwrap();
    let fast = run_fast(&o, |_| {}).unwrap();
    let s = r.serve.expect("serve counters");
    assert_eq!(s.valid, s.datagrams, "{s:?}");
    assert_eq!(
        r.detections.received, fast.detections.received,
        "no datagram lost on loopback"
    );
    assert!(r.detections.used > 1000);
    // Pose frames cross as kind-3 datagrams and give the TCN its windows.
    let (t, f) = (r.tcn.expect("tcn block"), fast.tcn.expect("tcn block"));
    assert_eq!(t.pose_frames, f.pose_frames);
    assert!(f.pose_frames > 200, "{}", f.pose_frames);
    assert_eq!((t.priors, f.priors), (2, 2), "{:?}", t.failures);
}

fn stop_with(sig: i32, name: &str) {
    let json = tmp(&format!("{name}.json"));
    let out = tmp(&format!("{name}.mcap"));
    let mut child = Command::new(bin())
        .args(["replay", "--quiet", "--json"])
        .arg(&json)
        .arg("--out")
        .arg(&out)
        .arg(short())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(4000));
    // SAFETY: a signal to our own child.
    unsafe { libc::kill(child.id() as i32, sig) };
    let status = child.wait().unwrap();
    // An interrupted run is not a success (exit 1), its outputs still read.
    assert_eq!(status.code(), Some(1), "{name}: {status:?}");
    let r: Results = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(!r.complete, "{name}: marked interrupted");
    assert!(
        r.detections.received > 0,
        "{name}: what was processed is there"
    );
    let mut reader = SessionReader::open(&out).unwrap();
    while reader.next().is_some() {}
    let n: u64 = reader
        .channels
        .values()
        .filter(|c| c.topic.starts_with("/estimate/"))
        .map(|c| c.messages)
        .sum();
    assert_eq!(
        reader.problems.count(ProblemKind::Truncated),
        0,
        "{name}: estimates MCAP is complete"
    );
    assert!(n > 10, "{name}: {n} messages");
}

/// Messages on /estimate/ topics in an estimates MCAP, complete or cut.
fn estimate_messages(path: &Path) -> (u64, bool) {
    let mut reader = SessionReader::open(path).unwrap();
    while reader.next().is_some() {}
    let n = reader
        .channels
        .values()
        .filter(|c| c.topic.starts_with("/estimate/"))
        .map(|c| c.messages)
        .sum();
    (n, reader.problems.count(ProblemKind::Truncated) > 0)
}

#[test]
fn a_replay_killed_at_random_moments_leaves_outputs_that_read() {
    let _one = serial();
    // Seeded from the clock: each run of the suite kills at other moments;
    // the moments are printed so a failure can be repeated.
    let mut seed = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .subsec_nanos() as u64;
    for k in 0..5 {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let at_ms = 150 + (seed >> 33) % 2200;
        let sig = [
            libc::SIGKILL,
            libc::SIGINT,
            libc::SIGKILL,
            libc::SIGTERM,
            libc::SIGKILL,
        ][k];
        eprintln!("kill {k}: signal {sig} at {at_ms} ms");
        let json = tmp(&format!("kill{k}.json"));
        let out = tmp(&format!("kill{k}.mcap"));
        let mut child = Command::new(bin())
            .args(["replay", "--quiet", "--rate", "4", "--json"])
            .arg(&json)
            .arg("--out")
            .arg(&out)
            .arg(short())
            .stdout(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(at_ms));
        // SAFETY: a signal to our own child.
        unsafe { libc::kill(child.id() as i32, sig) };
        child.wait().unwrap();
        // The results JSON always reads, with every key of the format.
        let text = std::fs::read_to_string(&json).unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        for key in [
            "ballrig_results",
            "detections",
            "latency_us",
            "landing_rmse_m",
            "complete",
        ] {
            assert!(v.get(key).is_some(), "kill {k}: no `{key}`");
        }
        let complete = v["complete"].as_bool().unwrap();
        if sig == libc::SIGKILL {
            // Unless it finished first, a killed run's file is the latest
            // provisional one: marked incomplete, with its progress.
            if !complete {
                assert_eq!(v["provisional"], true, "kill {k}");
                assert!(v["progress"]["detections_received"].is_u64());
            }
            // The estimates: finished, or the partial file, which reads up
            // to where the run was killed.
            let partial = out.with_extension("mcap.partial");
            let path = if partial.exists() {
                partial
            } else {
                out.clone()
            };
            let (_, cut) = estimate_messages(&path);
            assert!(complete || cut || path == out, "kill {k}");
        } else {
            assert!(!complete || at_ms > 2000, "kill {k}: marked interrupted");
            // Complete (closed cleanly); the first estimates come after the
            // 2 s pose lead, 0.5 s into a 4x replay.
            let (n, cut) = estimate_messages(&out);
            assert!(
                !cut && (n > 0 || at_ms < 1000),
                "kill {k}: {n} messages, cut {cut}"
            );
        }
    }
}

#[test]
#[ignore = "needs root to mount a 2 MB tmpfs; .ci/run runs it where it is root"]
fn a_full_disk_leaves_complete_results_and_estimates_that_read() {
    let _one = serial();
    let dir = tmp("small-disk");
    std::fs::create_dir_all(&dir).unwrap();
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=2m", "tmpfs"])
        .arg(&dir)
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    assert!(
        mounted,
        "cannot mount a 2 MB tmpfs here (needs root): the full-disk case cannot be tested"
    );
    let json = dir.join("r.json");
    let out = dir.join("est.mcap");
    let o = Command::new(bin())
        .args(["replay", "--fast", "--quiet", "--json"])
        .arg(&json)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    let r: Result<Results, _> = std::fs::read_to_string(&json)
        .map_err(|e| e.to_string())
        .and_then(|t| serde_json::from_str(&t).map_err(|e| e.to_string()));
    let partial = out.with_extension("mcap.partial");
    let estimates = estimate_messages(&partial);
    let _ = Command::new("umount").arg(&dir).status();
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("No space left on device"), "{err}");
    let r = r.unwrap();
    assert!(!r.complete);
    assert!(r
        .incomplete
        .as_deref()
        .unwrap_or("")
        .contains("estimates MCAP"));
    // The replay itself ran to the end: every detection in the session
    // (counted here by reading it) is counted.
    let mut in_session = 0;
    let default = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/default.mcap");
    let mut reader = SessionReader::open(&default).unwrap();
    while let Some(rec) = reader.next() {
        in_session += u64::from(matches!(
            rec.payload,
            rig::session::Payload::Detection { .. }
        ));
    }
    assert_eq!(r.detections.received, in_session);
    assert!(r.landing_rmse_m.second.mean[3].is_some());
    let (n, cut) = estimates;
    assert!(cut && n > 100, "{n} estimates before the disk filled");
}

#[test]
fn sigint_and_sigterm_leave_complete_outputs_marked_interrupted() {
    let _one = serial();
    stop_with(libc::SIGINT, "sigint");
    stop_with(libc::SIGTERM, "sigterm");
}

#[test]
fn serve_counts_and_drops_every_kind_of_bad_datagram_and_keeps_serving() {
    let _one = serial();
    let calib = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/default.mcap");
    let preds = UdpSocket::bind("127.0.0.1:0").unwrap();
    preds
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let json = tmp("serve.json");
    let (mut child, addr) = listening(
        Command::new(bin())
            .args([
                "serve",
                "--listen",
                "127.0.0.1:0",
                "--session-time",
                "--calibration",
            ])
            .arg(&calib)
            .arg("--predictions-to")
            .arg(preds.local_addr().unwrap().to_string())
            .arg("--json")
            .arg(&json),
    );
    let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
    let good = |seq: u64, camera: u8| {
        Datagram {
            seq,
            wire_ns: 0,
            copy: 0,
            payload: Payload::Detection {
                camera,
                stamp_ns: 1_000_000_000 + seq as i64 * 1_000_000,
                frame: seq as u32,
                u: 700.0,
                v: 500.0,
                radius: 3.0,
                confidence: 0.9,
            },
        }
        .encode()
    };
    let mut bad: Vec<Vec<u8>> = Vec::new();
    bad.push(good(1, 0)[..40].to_vec()); // truncated
    let mut long = good(2, 0).to_vec();
    long.extend_from_slice(&[0; 8]);
    bad.push(long); // oversized
    let mut m = good(3, 0);
    m[0] = b'Z';
    bad.push(m.to_vec()); // wrong magic
    let mut v = good(4, 0);
    v[4] = 9;
    bad.push(v.to_vec()); // version
    let mut c = good(5, 0);
    c[44] ^= 0x40;
    bad.push(c.to_vec()); // checksum
    bad.push(good(6, 200).to_vec()); // unknown camera
    for b in &bad {
        tx.send_to(b, &addr).unwrap();
    }
    for seq in 10..30u64 {
        tx.send_to(&good(seq, (seq % 6) as u8), &addr).unwrap();
    }
    // The service keeps serving: a prediction comes back only once a track
    // stands, so just check it still answers with valid datagrams counted.
    std::thread::sleep(Duration::from_millis(300));
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    assert!(child.wait().unwrap().success());
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let c = &report["counters"];
    assert_eq!(c["datagrams"], 26);
    assert_eq!(c["truncated"], 1);
    assert_eq!(c["oversized"], 1);
    assert_eq!(c["wrong_magic"], 1);
    assert_eq!(c["bad_version"], 1);
    assert_eq!(c["bad_checksum"], 1);
    assert_eq!(c["unknown_camera"], 1);
    assert_eq!(c["valid"], 20);
    assert_eq!(report["detections"]["received"], 20);
    let _ = (DETECTION_SIZE, PREDICTION_MAGIC);
}

fn rss_kb(pid: u32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    s.lines()
        .find(|l| l.starts_with("VmRSS:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
}

#[test]
fn a_30_minute_session_streams_with_flat_memory() {
    // Alone: its replay would share the cores with the pinned real-time
    // replays of the other tests.
    let _one = serial();
    let p = tmp("thirty-minutes.mcap");
    let ok = Command::new(bin())
        .args(["simulate", "--shots", "380", "--seed", "30", "--out"])
        .arg(&p)
        .status()
        .unwrap();
    assert!(ok.success());
    let size = std::fs::metadata(&p).unwrap().len();
    // The replay's own process, sampled from outside (this test process
    // runs other tests at the same time).
    let json = tmp("thirty.json");
    let mut child = Command::new(bin())
        .args(["replay", "--fast", "--quiet", "--json"])
        .arg(&json)
        .arg(&p)
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let mut samples = Vec::new();
    while child.try_wait().unwrap().is_none() {
        if let Some(kb) = rss_kb(child.id()) {
            samples.push(kb);
        }
        std::thread::sleep(Duration::from_millis(250));
    }
    let r: Results = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let _ = std::fs::remove_file(&p);
    assert!(samples.len() >= 8, "{} samples", samples.len());
    let q = samples.len() / 4;
    let early = samples[..q.max(1)].iter().copied().max().unwrap();
    let late = samples[samples.len() / 2..].iter().copied().max().unwrap();
    println!(
        "{:.0} s session, {:.0} MB file, {} samples: RSS {} kB in the first quarter, at most {} kB in the second half",
        r.wall_s * r.speed_x,
        size as f64 / 1e6,
        samples.len(),
        early,
        late
    );
    assert_eq!(r.shots, 380);
    // Flat: per-shot results are a few hundred bytes a shot. Measured
    // 17,860 -> 18,164 kB (+304 kB, 380 shots); the bound is +2 MB.
    assert!(late < early + 2 * 1024, "{early} -> {late} kB");
}

/// Runs `cmd`, true when it succeeded.
fn sh(args: &[&str]) -> bool {
    Command::new(args[0])
        .args(&args[1..])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

struct Netns(String, String);
impl Drop for Netns {
    fn drop(&mut self) {
        sh(&["ip", "netns", "del", &self.0]);
        sh(&["ip", "link", "del", &self.1]);
    }
}

#[test]
#[ignore = "needs root, iproute2 and veth; .ci/run runs it where they are"]
fn a_service_in_a_network_namespace_behind_a_veth_sees_the_1ms() {
    let _one = serial();
    let id = std::process::id() % 10_000;
    let (ns, host, trk) = (format!("brg{id}"), format!("brh{id}"), format!("brt{id}"));
    assert!(
        sh(&["ip", "netns", "add", &ns]),
        "cannot create a network namespace here (needs root and iproute2)"
    );
    let _guard = Netns(ns.clone(), host.clone());
    let subnet = 80 + (id % 100);
    let (ha, ta) = (
        format!("10.{subnet}.77.1/24"),
        format!("10.{subnet}.77.2/24"),
    );
    let ok = sh(&[
        "ip", "link", "add", &host, "type", "veth", "peer", "name", &trk,
    ]) && sh(&["ip", "link", "set", &trk, "netns", &ns])
        && sh(&["ip", "addr", "add", &ha, "dev", &host])
        && sh(&["ip", "link", "set", &host, "up"])
        && sh(&[
            "ip", "netns", "exec", &ns, "ip", "addr", "add", &ta, "dev", &trk,
        ])
        && sh(&["ip", "netns", "exec", &ns, "ip", "link", "set", &trk, "up"]);
    assert!(ok, "no veth here: the namespace test cannot run");
    // netem delays the host's egress where the kernel has it; where it does
    // not (this VM's kernel has no sch_netem), the replay injects the 1 ms
    // at the sender and the datagrams still cross the veth.
    let netem = sh(&[
        "tc", "qdisc", "add", "dev", &host, "root", "netem", "delay", "1ms",
    ]);
    let latency = if netem { "0" } else { "1ms" };
    eprintln!(
        "netem {}",
        if netem {
            "on the veth"
        } else {
            "unavailable: 1 ms injected by the replay"
        }
    );
    let addr = format!("10.{subnet}.77.2:9870");
    let json = tmp("netns-serve.json");
    let (mut serve, listen) = listening(
        Command::new("ip")
            .args([
                "netns",
                "exec",
                &ns,
                bin(),
                "serve",
                "--session-time",
                "--listen",
                &addr,
                "--json",
            ])
            .arg(&json)
            .arg("--calibration")
            .arg(short()),
    );
    assert_eq!(listen, addr);
    let out = Command::new(bin())
        .args([
            "replay",
            "--quiet",
            "--transport",
            "udp",
            "--latency",
            latency,
            "--serve-addr",
            &addr,
        ])
        .arg(short())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    std::thread::sleep(Duration::from_millis(200));
    unsafe { libc::kill(serve.id() as i32, libc::SIGTERM) };
    let status = serve.wait().unwrap();
    assert!(status.success(), "serve: {status:?}");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let fast = run_fast(&opts(short()), |_| {}).unwrap();
    assert_eq!(
        r["detections"]["received"].as_u64().unwrap(),
        fast.detections.received,
        "every detection datagram arrived: {r}"
    );
    assert_eq!(
        r["counters"]["valid"].as_u64().unwrap(),
        r["counters"]["datagrams"].as_u64().unwrap(),
        "nothing damaged (detections, 2 shot events, pose frames): {r}"
    );
    let p50 = r["latency_us"]["end_to_end"]["p50"].as_f64().unwrap();
    println!(
        "through the namespace's veth, 1 ms delay: end-to-end p50 {p50} us, p99 {}",
        r["latency_us"]["end_to_end"]["p99"]
    );
    assert!(
        (1000.0..2000.0).contains(&p50),
        "the 1 ms is in the end-to-end latency: {p50} us"
    );
}

#[test]
fn a_tracker_stall_of_50ms_is_reported_as_deadline_misses_and_recovered_from() {
    let _one = serial();
    let o = opts(short());
    let mut fast = Trace::new();
    let clean = run_fast(&o, |e| collect(e, &mut fast)).unwrap();
    let ro = RealtimeOptions {
        rate: 1.0,
        cores: Some((0, 1)),
        budget: ballrig_timing::time::Budget::DEFAULT,
        stall: Some((SessionTime(3_000_000_000), 50_000_000)),
        ..RealtimeOptions::new(Arc::new(AtomicBool::new(false)))
    };
    // The landing statements equal the clean run's when nothing reached the
    // tracker out of order; a delivery the machine's own stall made late
    // from the replayer changes the order (and so, legitimately, the
    // estimates): such a run is repeated, up to three times, never
    // compared loosely.
    let mut tries = 0;
    let (r, m) = loop {
        tries += 1;
        let (r, m) = run_realtime(&o, &ro, Transport::Inproc, |_| {}, |_| {}).unwrap();
        if m.out_of_order == 0 || tries == 3 {
            break (r, m);
        }
        println!(
            "try {tries}: {} deliveries out of order: repeated",
            m.out_of_order
        );
    };
    println!(
        "stall: {} deadline misses, max queue depth {}, e2e max {:?}",
        r.deadline_misses,
        m.queue_depth_max,
        r.latency_us.end_to_end.map(|p| p.max)
    );
    // ~40 detections arrive during the stall: each misses its 5 ms deadline.
    assert!(r.deadline_misses >= 20, "{}", r.deadline_misses);
    assert!(r.latency_us.end_to_end.unwrap().max > 45_000.0);
    assert!(m.queue_depth_max >= 20);
    // Recovered: same shots, nothing lost, the same landing statements (the
    // stall delays processing, it does not reorder it).
    assert_eq!(r.shots, clean.shots);
    assert_eq!(r.detections.received, clean.detections.received);
    assert!(r.track_resets.is_empty());
    assert_eq!(
        m.out_of_order, 0,
        "out of order in 3 tries: the machine is not idle"
    );
    assert_eq!(r.landing_rmse_m, clean.landing_rmse_m);
}

/// The results JSON is claimed padded to 1 MiB while the run goes (so a
/// kill or a full disk leaves one that reads), and once the run has ended
/// it is as large as its content.
#[test]
fn a_finished_results_json_is_as_large_as_its_content() {
    let json = tmp("sized.json");
    let o = Command::new(bin())
        .args(["replay", "--fast", "--quiet", "--json"])
        .arg(&json)
        .arg(short())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&json).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["complete"], true);
    // No padding: the content and its one newline.
    assert_eq!(text.len(), text.trim_end().len() + 1);
    assert!(text.len() < 64 << 10, "{} bytes", text.len());
}

/// `serve --spin-prior tcn` fed by `replay --transport udp`: the service
/// runs the network on the pose frames it is sent and gives each shot its
/// prior, as the in-process fast replay does on the same session; with
/// `--spin-prior none` it runs no network.
#[test]
fn serve_runs_the_tcn_on_the_pose_frames_it_is_sent() {
    let _one = serial();
    let mut fast_opts = opts(short());
    fast_opts.spin_prior = SpinPriorMode::Tcn;
    let fast = run_fast(&fast_opts, |_| {}).unwrap();
    let fast_tcn = fast.tcn.as_ref().unwrap();
    assert_eq!(fast_tcn.priors, 2, "{fast_tcn:?}");
    for prior in ["tcn", "none"] {
        let json = tmp(&format!("serve-{prior}.json"));
        let (mut serve, addr) = listening(
            Command::new(bin())
                .args(["serve", "--listen", "127.0.0.1:0", "--session-time"])
                .args(["--spin-prior", prior, "--json"])
                .arg(&json)
                .arg("--calibration")
                .arg(short()),
        );
        let out = Command::new(bin())
            .args(["replay", "--quiet", "--rate", "4", "--transport", "udp"])
            .args(["--serve-addr", &addr])
            .arg(short())
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        std::thread::sleep(Duration::from_millis(200));
        unsafe { libc::kill(serve.id() as i32, libc::SIGTERM) };
        assert!(serve.wait().unwrap().success());
        let r: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        assert_eq!(r["spin_prior"], prior);
        if prior == "none" {
            assert!(r["tcn"].is_null(), "{r}");
            continue;
        }
        let t = &r["tcn"];
        println!("serve's tcn: {t}; the fast replay's: {fast_tcn:?}");
        assert_eq!(t["priors"], 2, "{t}");
        assert_eq!(t["failures"], serde_json::json!([]), "{t}");
        assert_eq!(
            t["pose_frames"], fast_tcn.pose_frames,
            "every pose frame arrived: {t}"
        );
        assert!(t["inference_us_p50"].as_f64().unwrap() > 0.0);
    }
}

/// How many times `args` (a ballrig command) opens `session`, by strace.
fn opens_of(session: &Path, args: &[&std::ffi::OsStr]) -> usize {
    let log = tmp(&format!(
        "strace-{}.log",
        session.file_stem().unwrap().to_string_lossy()
    ));
    let status = Command::new("strace")
        .args(["-f", "-qq", "-e", "trace=open,openat,openat2", "-o"])
        .arg(&log)
        .arg(bin())
        .args(args)
        .stdout(Stdio::null())
        .status()
        .expect("strace runs");
    assert!(status.success(), "{args:?}: {status:?}");
    let name = format!("\"{}\"", session.display());
    std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .filter(|l| l.contains(&name))
        .count()
}

/// A replay reads its cameras, truth, shots and hindsight truth from one
/// open of the session (strace counts the opens): a real-time replay with
/// every output and the TCN, and a fast one of a field recording, whose
/// hindsight truth takes a replay of its own.
#[test]
#[ignore = "needs strace (.ci/run installs it and runs this test)"]
fn a_replay_opens_its_session_file_once() {
    let _one = serial();
    let s = short();
    let o = |name: &str| tmp(name).into_os_string();
    let realtime = opens_of(
        s,
        &[
            "replay".as_ref(),
            s.as_os_str(),
            "--rate".as_ref(),
            "4".as_ref(),
            "--quiet".as_ref(),
            "--spin-prior".as_ref(),
            "tcn".as_ref(),
            "--json".as_ref(),
            &o("opens.json"),
            "--out".as_ref(),
            &o("opens.mcap"),
            "--trace".as_ref(),
            &o("opens.jsonl"),
            "--export-tracks".as_ref(),
            &o("opens-tracks.json"),
        ],
    );
    assert_eq!(realtime, 1, "real-time replay with every output");
    let slice = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/mcf4ball-slice");
    let field = tmp("opens-field.mcap");
    let ok = Command::new(bin())
        .args(["import", "csv"])
        .arg(slice.join("detections.csv"))
        .arg("--calibration")
        .arg(slice.join("calibration"))
        .args(["--format", "mcf4ball", "--out"])
        .arg(&field)
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(ok.success());
    let fast = opens_of(
        &field,
        &[
            "replay".as_ref(),
            field.as_os_str(),
            "--fast".as_ref(),
            "--truth".as_ref(),
            "hindsight".as_ref(),
            "--json".as_ref(),
            &o("opens-field.json"),
            "--out".as_ref(),
            &o("opens-field-estimates.mcap"),
        ],
    );
    assert_eq!(
        fast, 1,
        "fast replay of a field recording (hindsight truth)"
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tmp("opens-field.json")).unwrap()).unwrap();
    assert_eq!(r["truth"], "hindsight");
}

/// Observed truth, graded where the truth is known: the simulated default
/// fixture's bounces found from its detections alone (`observed`: its own
/// projection, arcs through the rays, no ball model) against the
/// simulator's `/truth/bounce`. Measured: 20 of 20 first bounces fixed,
/// 0.3-4.5 cm and at most 2.8 ms from the truth (limits 6 cm, 5 ms); 10 of
/// 20 second bounces fixed (the far end, where the near wall's rays are
/// all but parallel), 1.2-28.9 cm and at most 11.7 ms off (limits 35 cm,
/// 20 ms), the other ten unscored with the arcs' disagreement.
#[test]
fn observed_truth_finds_the_simulated_bounces_from_the_detections_alone() {
    use rig::results::{TruthChoice, TruthKind};
    let s = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/default.mcap");
    let (truth, kind) = rig::replay::truth_for(&ReplayOptions::new(&s)).unwrap();
    assert_eq!(kind, TruthKind::Session);
    let o = ReplayOptions {
        truth: TruthChoice::Observed,
        ..ReplayOptions::new(&s)
    };
    let (seen, kind) = rig::replay::truth_for(&o).unwrap();
    assert_eq!(kind, TruthKind::Observed);
    assert_eq!(
        seen.order, truth.order,
        "the session's /shots cut the points"
    );
    let mut fixed = [0, 0];
    for id in &truth.order {
        for (k, limit, limit_s) in [(0, 0.06, 0.005), (1, 0.35, 0.02)] {
            let (Some(t), Some(b)) = (truth.shots[id].bounces[k], seen.shots[id].bounces[k]) else {
                continue;
            };
            fixed[k] += 1;
            let d = (t.xy() - b.xy()).norm();
            assert!(
                d < limit,
                "shot {id} bounce {}: {d:.3} m from the truth",
                k + 1
            );
            let dt = seen.shots[id].bounce_at[k].unwrap().secs()
                - truth.shots[id].bounce_at[k].unwrap().secs();
            println!("shot {id} bounce {}: {d:.3} m, {dt:.4} s", k + 1);
            assert!(
                dt.abs() < limit_s,
                "shot {id} bounce {}: {dt:.4} s from the truth",
                k + 1
            );
        }
    }
    assert!(fixed[0] >= 18 && fixed[1] >= 8, "fixed {fixed:?} of 20");
}
