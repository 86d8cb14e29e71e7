//! The tracker as the field service: datagrams in (`crate::datagram`),
//! landing predictions out. `ballrig serve` runs it on a socket; the
//! replay's `udp` transport drives exactly this code.

use crate::datagram::{encode_prediction, Datagram, DatagramError, Payload};
use crate::replay::engine::{Engine, Processed};
use crate::replay::schedule::{Delivery, Kind};
use ballrig_timing::histogram::Latency;
use ballrig_timing::pinning::monotonic_ns;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// What arrived, by kind of damage.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ServeCounters {
    pub datagrams: u64,
    pub valid: u64,
    pub truncated: u64,
    pub oversized: u64,
    pub wrong_magic: u64,
    pub bad_version: u64,
    pub bad_checksum: u64,
    pub unknown_kind: u64,
    pub unknown_camera: u64,
    pub predictions_sent: u64,
    /// Valid detections dropped unprocessed because they were already
    /// older than the shedding age when read (the service is behind).
    #[serde(default)]
    pub shed_stale: u64,
    /// Datagrams the kernel dropped at this socket (its receive buffer
    /// full), from /proc/net/udp; `None` (null) where that could not be
    /// read, or was not (a replay's own socket), never a 0 that was not
    /// measured.
    #[serde(default)]
    pub kernel_drops: Option<u64>,
}

/// The kernel's drop count for a UDP socket (/proc/net/udp, matched by the
/// socket's inode); `None` where that cannot be read.
pub fn kernel_drops(socket: &UdpSocket) -> Option<u64> {
    use std::os::fd::AsRawFd;
    let link = std::fs::read_link(format!("/proc/self/fd/{}", socket.as_raw_fd())).ok()?;
    let inode = link
        .to_str()?
        .strip_prefix("socket:[")?
        .strip_suffix(']')?
        .to_string();
    for table in ["/proc/net/udp", "/proc/net/udp6"] {
        let Ok(text) = std::fs::read_to_string(table) else {
            continue;
        };
        for line in text.lines().skip(1) {
            let f: Vec<&str> = line.split_whitespace().collect();
            if f.len() >= 13 && f[9] == inode {
                return f[12].parse().ok();
            }
        }
    }
    None
}

pub struct Service {
    pub engine: Engine,
    known: [bool; 256],
    predictions: Option<(UdpSocket, SocketAddr)>,
    /// Subtracted from stamps to get the tracker's time axis (0 when the
    /// sender already uses session time).
    epoch_ns: Option<i64>,
    pub counters: ServeCounters,
    pub compute: Latency,
    pub end_to_end: Latency,
    pub budget_ns: i64,
    pub deadline_misses: u64,
    /// Shed detections older than this when read (ns since they entered
    /// the network); `None` processes everything (the rig's replays do, to
    /// measure).
    pub shed_after_ns: Option<i64>,
}

impl Service {
    /// `epoch_ns`: `Some(e)` to subtract e from stamps, `None` to take the
    /// first datagram's stamp (to the second) as the origin.
    pub fn new(
        engine: Engine,
        cameras: &[u8],
        predictions: Option<(UdpSocket, SocketAddr)>,
        epoch_ns: Option<i64>,
    ) -> Self {
        let mut known = [false; 256];
        for &c in cameras {
            known[c as usize] = true;
        }
        Self {
            engine,
            known,
            predictions,
            epoch_ns,
            counters: ServeCounters::default(),
            compute: Latency::new(),
            end_to_end: Latency::new(),
            budget_ns: 5_000_000,
            deadline_misses: 0,
            shed_after_ns: None,
        }
    }

    fn count(&mut self, e: DatagramError) {
        let c = &mut self.counters;
        match e {
            DatagramError::Truncated { .. } => c.truncated += 1,
            DatagramError::Oversized { .. } => c.oversized += 1,
            DatagramError::WrongMagic(_) => c.wrong_magic += 1,
            DatagramError::Version(_) => c.bad_version += 1,
            DatagramError::Checksum { .. } => c.bad_checksum += 1,
            DatagramError::Kind(_) => c.unknown_kind += 1,
        }
    }

    /// Handles one datagram; malformed ones are counted and dropped.
    pub fn handle(&mut self, bytes: &[u8]) -> Option<(Delivery, Processed, i64)> {
        self.counters.datagrams += 1;
        let d = match Datagram::decode(bytes) {
            Ok(d) => d,
            Err(e) => {
                self.count(e);
                return None;
            }
        };
        let stamp = match d.payload {
            Payload::Detection { stamp_ns, .. } | Payload::Pose { stamp_ns, .. } => stamp_ns,
            Payload::Shot { contact_ns, .. } => contact_ns,
        };
        let epoch = *self
            .epoch_ns
            .get_or_insert(stamp.div_euclid(1_000_000_000) * 1_000_000_000);
        // A detection from an unknown camera is counted as that before any
        // shedding, so the counts by kind hold when the service is behind.
        if let Payload::Detection { camera, .. } = d.payload {
            if !self.known[camera as usize] {
                self.counters.unknown_camera += 1;
                return None;
            }
        }
        if let (Some(limit), Payload::Detection { .. }) = (self.shed_after_ns, d.payload) {
            if d.wire_ns > 0 && monotonic_ns() - d.wire_ns > limit {
                self.counters.valid += 1;
                self.counters.shed_stale += 1;
                return None;
            }
        }
        let kind = match d.payload {
            Payload::Detection {
                camera,
                stamp_ns,
                frame,
                u,
                v,
                ..
            } => Kind::Detection {
                camera,
                stamp_ns: stamp_ns - epoch,
                frame,
                u,
                v,
            },
            Payload::Shot { id, contact_ns } => Kind::Shot {
                id,
                contact_ns: contact_ns - epoch,
            },
            Payload::Pose {
                camera,
                stamp_ns,
                track,
                kp,
            } => Kind::Pose {
                camera,
                sample: ballrig_estimator::tcn::PoseSample {
                    t: (stamp_ns - epoch) as f64 * 1e-9,
                    track,
                    kp,
                },
            },
        };
        self.counters.valid += 1;
        let delivery = Delivery {
            seq: d.seq,
            send_ns: 0,
            arrival_ns: 0,
            copy: d.copy,
            kind,
        };
        let t0 = monotonic_ns();
        let p = self.engine.handle(&delivery);
        let t1 = monotonic_ns();
        if p.outcome.is_some() {
            self.compute.record(t1 - t0);
            if d.wire_ns > 0 {
                let e2e = t1 - d.wire_ns;
                self.end_to_end.record(e2e);
                if e2e > self.budget_ns {
                    self.deadline_misses += 1;
                }
            }
            if let (Some((sock, to)), Some(est)) = (&self.predictions, p.estimate) {
                if sock.send_to(&encode_prediction(d.seq, &est), to).is_ok() {
                    self.counters.predictions_sent += 1;
                }
            }
        }
        Some((delivery, p, t1 - t0))
    }
}

/// Receives until `stop` (or until `idle_end` passes with nothing after
/// `done` is set); `on_processed` sees each handled datagram.
pub fn run(
    socket: &UdpSocket,
    service: &mut Service,
    stop: &AtomicBool,
    done: &AtomicBool,
    mut on_processed: impl FnMut(&Delivery, &Processed, i64),
) -> std::io::Result<()> {
    socket.set_read_timeout(Some(Duration::from_millis(2)))?;
    let mut buf = [0u8; 2048];
    let mut idle_since: Option<i64> = None;
    while !stop.load(Ordering::Relaxed) {
        match socket.recv(&mut buf) {
            Ok(n) => {
                idle_since = None;
                if let Some((d, p, c)) = service.handle(&buf[..n]) {
                    on_processed(&d, &p, c);
                    // Deferred work, once the prediction is sent.
                    service.engine.idle();
                }
            }
            Err(e)
                if matches!(
                    e.kind(),
                    // A signal (the stop) interrupts a blocking receive: look again.
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                if done.load(Ordering::Acquire) {
                    let now = monotonic_ns();
                    let since = *idle_since.get_or_insert(now);
                    if now - since > 50_000_000 {
                        break;
                    }
                }
            }
            Err(e) => return Err(e),
        }
    }
    Ok(())
}
