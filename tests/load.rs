//! `ballrig serve` under load, from a second process on loopback: the
//! default fixture's detections at 10x the rig's rate (8,400/s) for a
//! bounded time, one in ten datagrams malformed, then a burst far over
//! capacity (a second service). Within capacity nothing valid is lost and every malformed
//! datagram is counted by kind; over capacity the service sheds with a
//! counter and its memory stays bounded.

use rig::datagram::{Datagram, Payload, Prediction};
use rig::replay::network::NetworkOptions;
use rig::replay::schedule::{Kind, Schedule};
use rig::session::SessionReader;
use rig::truth::SessionTruth;
use std::io::{BufRead, BufReader};
use std::net::UdpSocket;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The services of these tests share the machine's two cores and the
/// loopback: one at a time, so the steady test's zero drops are its own.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn monotonic_ns() -> i64 {
    ballrig_timing::pinning::monotonic_ns()
}

fn rss_kb(pid: u32) -> u64 {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    s.lines()
        .find(|l| l.starts_with("VmRSS:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
        .unwrap()
}

/// The fixture's detections as (camera, stamp, frame, u, v), in arrival order.
fn detections() -> Vec<(u8, i64, u32, f64, f64)> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/default.mcap");
    let truth = SessionTruth::read(&path).unwrap();
    let mut s = Schedule::new(
        SessionReader::open(&path).unwrap(),
        truth.epoch_ns,
        NetworkOptions::default(),
    );
    let mut out = Vec::new();
    while let Some(d) = s.next() {
        if let Kind::Detection {
            camera,
            stamp,
            frame,
            u,
            v,
        } = d.kind
        {
            out.push((camera, stamp.ns(), frame, u, v));
        }
    }
    out
}

/// The i-th detection of the fixture played round and round, each round
/// later than the last (the tracker sees one long session).
fn nth(dets: &[(u8, i64, u32, f64, f64)], i: usize) -> (u8, i64, u32, f64, f64) {
    let span = dets.last().unwrap().1 + 1_000_000_000;
    let mut d = dets[i % dets.len()];
    d.1 += (i / dets.len()) as i64 * span;
    d
}

fn datagram(seq: u64, d: &(u8, i64, u32, f64, f64)) -> Datagram {
    Datagram {
        seq,
        wire_ns: monotonic_ns(),
        copy: 0,
        payload: Payload::Detection {
            camera: d.0,
            stamp_ns: d.1,
            frame: d.2,
            u: d.3,
            v: d.4,
            radius: 0.0,
            confidence: 1.0,
        },
    }
}

/// The k-th kind of damage, and the counter it must land in.
fn damaged(k: usize, good: &Datagram) -> (Vec<u8>, &'static str) {
    let b = good.encode().to_vec();
    match k % 7 {
        0 => (b[..50].to_vec(), "truncated"),
        1 => {
            let mut x = b;
            x.push(0);
            (x, "oversized")
        }
        2 => {
            let mut x = b;
            x[0] = b'X';
            (x, "wrong_magic")
        }
        3 => {
            let mut x = b;
            x[4] = 9;
            (x, "bad_version")
        }
        4 => {
            let mut x = b;
            x[44] ^= 0x40;
            (x, "bad_checksum")
        }
        5 => {
            let mut x = b;
            x[5] = 77;
            (x, "unknown_kind")
        }
        _ => {
            let mut d = *good;
            if let Payload::Detection { camera, .. } = &mut d.payload {
                *camera = 99;
            }
            (d.encode().to_vec(), "unknown_camera")
        }
    }
}

/// Starts `ballrig serve` on an ephemeral loopback port.
fn serve(name: &str, extra: &[&str]) -> (std::process::Child, std::net::SocketAddr, PathBuf) {
    serve_shedding(name, "200ms", extra)
}

/// Starts `ballrig serve`, shedding what is older than `shed_after`.
fn serve_shedding(
    name: &str,
    shed_after: &str,
    extra: &[&str],
) -> (std::process::Child, std::net::SocketAddr, PathBuf) {
    let out = std::env::temp_dir().join(format!("ballrig-load-{}-{name}.json", std::process::id()));
    let mut child = Command::new(env!("CARGO_BIN_EXE_ballrig"))
        .args(["serve", "--calibration"])
        .arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/default.mcap"))
        .args([
            "--listen",
            "127.0.0.1:0",
            "--session-time",
            "--shed-after",
            shed_after,
            "--json",
        ])
        .arg(&out)
        .args(extra)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.as_mut().unwrap())
        .read_line(&mut line)
        .unwrap();
    let addr = line
        .trim()
        .strip_prefix("listening on ")
        .unwrap()
        .parse()
        .unwrap();
    (child, addr, out)
}

/// Stops the service and reads its report.
fn stop(mut child: std::process::Child, out: &PathBuf) -> serde_json::Value {
    std::thread::sleep(Duration::from_millis(500));
    // SAFETY: a signal to our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    assert!(child.wait().unwrap().success());
    serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap()
}

#[test]
fn serve_keeps_up_at_10x_and_loses_nothing_valid() {
    let _one = serial();
    let dets = detections();
    // Nothing is shed for a delay a loaded machine can cause (the VM's
    // stalls reach 200 ms now and then) and the 4 MiB buffer (some 5,000
    // datagrams, 0.6 s here) holds what queues meanwhile: what this test
    // counts is then exact on a busy machine too. How fast the service
    // is, is the benches' and the gate's to say.
    let (child, addr, out) = serve_shedding("steady", "10s", &[]);
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    // 8,400 datagrams/s for 8 s, every tenth malformed.
    let rate = 8400.0;
    let n = 8 * 8400;
    let mut expected = std::collections::BTreeMap::<&str, u64>::new();
    let mut valid = 0u64;
    let start = Instant::now();
    let mut next = 0usize;
    for i in 0..n {
        let due = start + Duration::from_secs_f64(i as f64 / rate);
        while Instant::now() < due {
            let left = due - Instant::now();
            if left > Duration::from_micros(300) {
                std::thread::sleep(left - Duration::from_micros(200));
            }
        }
        let d = datagram(i as u64, &nth(&dets, next));
        if i % 10 == 9 {
            let (bytes, kind) = damaged(i / 10, &d);
            *expected.entry(kind).or_default() += 1;
            sock.send_to(&bytes, addr).unwrap();
        } else {
            next += 1;
            valid += 1;
            sock.send_to(&d.encode(), addr).unwrap();
        }
    }
    let sent_for = start.elapsed().as_secs_f64();
    let r = stop(child, &out);
    let c = &r["counters"];
    let num = |k: &str| c[k].as_u64().unwrap();
    eprintln!(
        "{n} datagrams in {sent_for:.2} s ({:.0}/s), {valid} valid: {}",
        n as f64 / sent_for,
        serde_json::to_string_pretty(&r).unwrap()
    );
    assert_eq!(num("datagrams"), n as u64);
    for (kind, count) in &expected {
        assert_eq!(num(kind), *count, "{kind}");
    }
    // Read from /proc/net/udp: a null (not readable) fails here.
    assert_eq!(num("kernel_drops"), 0);
    // Every valid detection reached the tracker: none shed, none lost.
    assert_eq!(num("shed_stale"), 0);
    assert_eq!(num("valid"), valid);
    assert_eq!(r["detections"]["received"].as_u64().unwrap(), valid);
    assert!(r["detections"]["used"].as_u64().unwrap() > valid / 2);
}

#[test]
fn over_capacity_serve_sheds_with_a_counter_and_memory_stays_bounded() {
    let _one = serial();
    let dets = detections();
    let (child, addr, out) = serve("burst", &[]);
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let pid = child.id();
    // A first second at the rig's rate, to measure the resident set.
    let mut next = 0usize;
    for i in 0..840 {
        sock.send_to(&datagram(i, &nth(&dets, next)).encode(), addr)
            .unwrap();
        next += 1;
        std::thread::sleep(Duration::from_micros(1190));
    }
    std::thread::sleep(Duration::from_millis(200));
    let rss_before = rss_kb(pid);
    // As fast as one sender can, 300,000 valid datagrams.
    let burst = 300_000u64;
    let t = Instant::now();
    for i in 0..burst {
        let _ = sock.send_to(&datagram(840 + i, &nth(&dets, next)).encode(), addr);
        next += 1;
    }
    let burst_rate = burst as f64 / t.elapsed().as_secs_f64();
    std::thread::sleep(Duration::from_millis(1500));
    let rss_after = rss_kb(pid);
    let r = stop(child, &out);
    let c = &r["counters"];
    let num = |k: &str| c[k].as_u64().unwrap();
    eprintln!(
        "burst of {burst} at {burst_rate:.0}/s; rss {rss_before} kB -> {rss_after} kB: {}",
        serde_json::to_string_pretty(&r).unwrap()
    );
    // Every datagram is accounted for: read by the service or dropped by
    // the kernel (loopback loses nothing else).
    assert_eq!(num("datagrams") + num("kernel_drops"), 840 + burst);
    assert!(
        num("kernel_drops") + num("shed_stale") > 0,
        "a {burst_rate:.0}/s burst must overflow the service"
    );
    assert_eq!(
        num("valid"),
        r["detections"]["received"].as_u64().unwrap() + num("shed_stale")
    );
    // Bounded memory: the queue is the socket's fixed buffer. Measured
    // 10,412 -> 10,540 kB (+128 kB) over the 300,000-datagram burst; the
    // bound is +2 MB.
    assert!(
        rss_after < rss_before + 2_048,
        "{rss_before} kB -> {rss_after} kB"
    );
}

/// Tracks build through the service and every statement comes back: the
/// fixture's first 6 s of detections at the rig's rate, each prediction a
/// 164-byte `BRGP` datagram that decodes, names a detection that was sent,
/// and, once the track stands, states the first landing.
#[test]
fn serve_builds_tracks_and_sends_a_prediction_per_statement() {
    let _one = serial();
    let dets = detections();
    let preds = UdpSocket::bind("127.0.0.1:0").unwrap();
    preds
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    // Sized for what queues while this test's receiver is descheduled; what
    // still overflows is read back from the kernel.
    rig::udp::set_recv_buffer(&preds, 4 << 20);
    let to = preds.local_addr().unwrap().to_string();
    let (child, addr, out) = serve("predictions", &["--predictions-to", &to]);
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let first = dets[0].1;
    let sent: Vec<_> = dets
        .iter()
        .take_while(|d| d.1 - first < 6_000_000_000)
        .collect();
    // Listens until the service has exited and its socket is drained: the
    // gaps between shots, and a loaded machine's, are not an end.
    let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let receiver = std::thread::spawn({
        let done = done.clone();
        move || {
            let mut got = Vec::new();
            let mut buf = [0u8; 2048];
            loop {
                match preds.recv(&mut buf) {
                    Ok(n) => got.push(buf[..n].to_vec()),
                    Err(_) if done.load(std::sync::atomic::Ordering::Relaxed) => break,
                    Err(_) => {}
                }
            }
            (got, rig::udp::kernel_drops(&preds))
        }
    });
    for (i, d) in sent.iter().enumerate() {
        sock.send_to(&datagram(i as u64, d).encode(), addr).unwrap();
        std::thread::sleep(Duration::from_micros(1190));
    }
    let r = stop(child, &out);
    done.store(true, std::sync::atomic::Ordering::Relaxed);
    let (got, dropped) = receiver.join().unwrap();
    assert_eq!(dropped, Some(0), "the receiver's buffer overflowed");
    let c = &r["counters"];
    assert_eq!(c["valid"].as_u64().unwrap(), sent.len() as u64);
    let decoded: Vec<Prediction> = got
        .iter()
        .map(|b| {
            assert_eq!(b.len(), 164);
            Prediction::decode(b).expect("a prediction decodes")
        })
        .collect();
    eprintln!(
        "{} detections sent, {} predictions back, {} sent by the service",
        sent.len(),
        decoded.len(),
        c["predictions_sent"]
    );
    // Loopback loses nothing and the kernel dropped nothing: every
    // prediction the service counts arrives.
    assert_eq!(
        decoded.len() as u64,
        c["predictions_sent"].as_u64().unwrap()
    );
    // Six seconds hold the first shots' tracks: most detections are used.
    assert!(
        decoded.len() > sent.len() / 2,
        "{} predictions for {} detections",
        decoded.len(),
        sent.len()
    );
    assert!(decoded.iter().all(|p| (p.seq as usize) < sent.len()));
    let seqs: Vec<u64> = decoded.iter().map(|p| p.seq).collect();
    assert!(
        seqs.windows(2).all(|w| w[0] < w[1]),
        "one per detection, in order"
    );
    let with_landing = decoded.iter().filter(|p| p.flags & 1 != 0).count();
    assert!(
        with_landing > decoded.len() / 2,
        "{with_landing} state a landing"
    );
    assert!(decoded
        .iter()
        .filter(|p| p.flags & 1 != 0)
        .all(|p| p.first[2].abs() < 0.2 && p.first.iter().all(|x| x.is_finite())));
}

/// `serve --estimator ekf|aekf` tracks with that baseline, and
/// `--recv-buffer` sets the socket's receive buffer (the kernel doubles
/// the request and caps it at net.core.rmem_max): the report says both.
#[test]
fn serve_runs_the_baselines_with_the_receive_buffer_asked_for() {
    let _one = serial();
    let dets = detections();
    let first = dets[0].1;
    let sent: Vec<_> = dets
        .iter()
        .take_while(|d| d.1 - first < 4_000_000_000)
        .collect();
    let rmem_max: u64 = std::fs::read_to_string("/proc/sys/net/core/rmem_max")
        .map(|s| s.trim().parse().unwrap())
        .unwrap_or(u64::MAX / 4);
    for (est, asked) in [("ekf", 262_144u64), ("aekf", 131_072)] {
        let buf = asked.to_string();
        let (child, addr, out) = serve(est, &["--estimator", est, "--recv-buffer", &buf]);
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        for (i, d) in sent.iter().enumerate() {
            sock.send_to(&datagram(i as u64, d).encode(), addr).unwrap();
            std::thread::sleep(Duration::from_micros(1190));
        }
        let r = stop(child, &out);
        eprintln!("{est}: {}", serde_json::to_string(&r).unwrap());
        assert_eq!(r["estimator"], est);
        assert_eq!(
            r["recv_buffer_bytes"].as_u64().unwrap(),
            2 * asked.min(rmem_max)
        );
        // Every datagram read or, where the small buffer asked for
        // overflowed while the service was descheduled, dropped by the
        // kernel and counted.
        let c = &r["counters"];
        assert_eq!(
            c["valid"].as_u64().unwrap() + c["kernel_drops"].as_u64().unwrap(),
            sent.len() as u64
        );
        let used = r["detections"]["used"].as_u64().unwrap();
        assert!(
            used > sent.len() as u64 / 3,
            "{est}: {used} of {} used",
            sent.len()
        );
    }
}
