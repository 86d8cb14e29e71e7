//! `ballrig serve` under load, from a second process on loopback: the
//! default fixture's detections at 10x the rig's rate (8,400/s) for a
//! bounded time, one in ten datagrams malformed, then a burst far over
//! capacity. Within capacity nothing valid is lost and every malformed
//! datagram is counted by kind; over capacity the service sheds with a
//! counter and its memory stays bounded.

use rig::datagram::{Datagram, Payload};
use rig::replay::network::NetworkOptions;
use rig::replay::schedule::{Kind, Schedule};
use rig::session::SessionReader;
use rig::truth::SessionTruth;
use std::io::{BufRead, BufReader};
use std::net::UdpSocket;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn monotonic_ns() -> i64 {
    ballrig_timing::pinning::monotonic_ns()
}

/// The kernel's drop count at the UDP socket bound to this local port.
fn port_drops(port: u16) -> u64 {
    let text = std::fs::read_to_string("/proc/net/udp").unwrap();
    let want = format!(":{port:04X}");
    text.lines()
        .skip(1)
        .map(|l| l.split_whitespace().collect::<Vec<_>>())
        .find(|f| f.len() >= 13 && f[1].ends_with(&want))
        .map(|f| f[12].parse().unwrap())
        .expect("the service's socket in /proc/net/udp")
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
            stamp_ns,
            frame,
            u,
            v,
        } = d.kind
        {
            out.push((camera, stamp_ns, frame, u, v));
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

#[test]
fn serve_keeps_up_at_10x_sheds_with_a_counter_over_capacity_and_stays_bounded() {
    let dets = detections();
    let out = std::env::temp_dir().join(format!("ballrig-load-{}.json", std::process::id()));
    let mut child = Command::new(env!("CARGO_BIN_EXE_ballrig"))
        .args(["serve", "--calibration"])
        .arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/default.mcap"))
        .args([
            "--listen",
            "127.0.0.1:0",
            "--session-time",
            "--shed-after",
            "200ms",
            "--json",
        ])
        .arg(&out)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.as_mut().unwrap())
        .read_line(&mut line)
        .unwrap();
    let addr: std::net::SocketAddr = line
        .trim()
        .strip_prefix("listening on ")
        .unwrap()
        .parse()
        .unwrap();
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();

    // Phase 1: 8,400 datagrams/s for 8 s, every tenth malformed.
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
    std::thread::sleep(Duration::from_millis(300));
    let rss_after_phase1 = rss_kb(child.id());
    let drops_phase1 = port_drops(addr.port());

    // Phase 2: as fast as one sender can, 300,000 valid datagrams.
    let burst = 300_000u64;
    let t2 = Instant::now();
    for i in 0..burst {
        let d = datagram(n as u64 + i, &nth(&dets, next));
        next += 1;
        let _ = sock.send_to(&d.encode(), addr);
    }
    let burst_rate = burst as f64 / t2.elapsed().as_secs_f64();
    std::thread::sleep(Duration::from_millis(1500));
    let rss_after_burst = rss_kb(child.id());
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    assert!(child.wait().unwrap().success());
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let c = &r["counters"];
    let num = |k: &str| c[k].as_u64().unwrap();
    eprintln!(
        "phase 1: {} datagrams in {sent_for:.2} s ({:.0}/s); burst {burst} at {burst_rate:.0}/s; serve: {}",
        n,
        n as f64 / sent_for,
        serde_json::to_string_pretty(&r).unwrap()
    );
    eprintln!("rss: {rss_after_phase1} kB after phase 1, {rss_after_burst} kB after the burst");
    // Every datagram is accounted for: read by the service or dropped by
    // the kernel (loopback loses nothing else).
    assert_eq!(num("datagrams") + num("kernel_drops"), n as u64 + burst);
    for (kind, count) in &expected {
        assert_eq!(num(kind), *count, "{kind}");
    }
    // Over capacity: shed, with a counter.
    let shed = num("kernel_drops") + num("shed_stale");
    assert!(
        shed > 0,
        "a {burst_rate:.0}/s burst must overflow the service"
    );
    // Within capacity nothing valid was lost: phase 1's valid datagrams
    // all reached the tracker (the burst's shedding came after them).
    assert_eq!(drops_phase1, 0, "the kernel dropped datagrams at 8,400/s");
    let received = r["detections"]["received"].as_u64().unwrap();
    assert!(
        received >= valid,
        "received {received} < {valid} sent within capacity"
    );
    assert_eq!(num("valid"), received + num("shed_stale"));
    // Bounded memory: the burst costs at most a few MB of queue.
    assert!(
        rss_after_burst < rss_after_phase1 + 16_384,
        "{rss_after_phase1} kB -> {rss_after_burst} kB"
    );
    let e2e = &r["latency_us"]["end_to_end"];
    assert!(e2e["p50"].as_f64().unwrap() < 5000.0, "{e2e}");
}
