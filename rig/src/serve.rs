//! The tracker as the field service: datagrams in (`crate::datagram`),
//! landing predictions out. `ballrig serve` runs it on a socket; the
//! replay's `udp` transport drives exactly this code.

use crate::datagram::{
    encode_no_track, encode_prediction, Datagram, DatagramError, Hello, Payload,
};
use crate::drive::timing::Timing;
use crate::drive::{Consumer, Delivery, Driver, Event, Kind};
pub use crate::results::ServeCounters;
use ballrig_timing::clock::Clock;
use ballrig_timing::time::{MonoTime, SessionTime, NS_PER_S};
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Senders the service greets at most (one per camera host; a flood of
/// spoofed sources costs no more than this).
const GREETED: usize = 64;

/// Where the service sends its landing predictions.
pub enum Predictions {
    None,
    /// To this address, one per statement.
    To(UdpSocket, SocketAddr),
    /// Back to each detection's sender, from this socket (the one the
    /// service listens on), one per detection fed to the tracker: its
    /// estimate, or no track. A new sender first gets the hello.
    ToSender(UdpSocket),
}

pub struct Service {
    pub driver: Driver,
    /// CLOCK_MONOTONIC or a clock on the same axis: datagrams carry the
    /// sender's reading of it (`wire_ns`).
    clock: Arc<dyn Clock>,
    known: [bool; 256],
    predictions: Predictions,
    /// Senders greeted with the hello (at most [`GREETED`]).
    greeted: Vec<SocketAddr>,
    /// Subtracted from stamps to get the tracker's time axis (0 when the
    /// sender already uses session time).
    epoch_ns: Option<i64>,
    pub counters: ServeCounters,
    /// Compute, end-to-end and deadline misses, from its event stream.
    pub timing: Timing,
    /// Shed detections older than this when read (ns since they entered
    /// the network); `None` processes everything (the rig's replays do, to
    /// measure).
    pub shed_after_ns: Option<i64>,
}

impl Service {
    /// `epoch_ns`: `Some(e)` to subtract e from stamps, `None` to take the
    /// first datagram's stamp (to the second) as the origin.
    pub fn new(
        driver: Driver,
        clock: Arc<dyn Clock>,
        cameras: &[u8],
        predictions: Predictions,
        epoch_ns: Option<i64>,
    ) -> Self {
        let mut known = [false; 256];
        for &c in cameras {
            known[c as usize] = true;
        }
        Self {
            driver,
            clock,
            known,
            predictions,
            greeted: Vec::with_capacity(16),
            epoch_ns,
            counters: ServeCounters::default(),
            timing: Timing::default(),
            shed_after_ns: None,
        }
    }

    /// What is subtracted from stamps (once the first datagram set it).
    pub fn epoch_ns(&self) -> Option<i64> {
        self.epoch_ns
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

    /// Handles one datagram from `from`; malformed ones are counted and
    /// dropped. `emit` sees the driver's events for it.
    pub fn handle(&mut self, bytes: &[u8], from: Option<SocketAddr>, emit: &mut impl FnMut(Event)) {
        self.counters.datagrams += 1;
        if let (Predictions::ToSender(sock), Some(to)) = (&self.predictions, from) {
            if !self.greeted.contains(&to) && self.greeted.len() < GREETED {
                self.greeted.push(to);
                let hello = Hello {
                    name: "ballrig serve".into(),
                    version: env!("CARGO_PKG_VERSION").into(),
                };
                // A hello that cannot be sent costs only the hello.
                sock.send_to(&hello.encode(), to).ok();
            }
        }
        let d = match Datagram::decode(bytes) {
            Ok(d) => d,
            Err(e) => {
                self.count(e);
                return;
            }
        };
        let stamp = match d.payload {
            Payload::Detection { stamp_ns, .. } | Payload::Pose { stamp_ns, .. } => stamp_ns,
            Payload::Shot { contact_ns, .. } => contact_ns,
        };
        let epoch = *self
            .epoch_ns
            .get_or_insert(stamp.div_euclid(NS_PER_S) * NS_PER_S);
        // A detection from an unknown camera is counted as that before any
        // shedding, so the counts by kind hold when the service is behind.
        if let Payload::Detection { camera, .. } = d.payload {
            if !self.known[camera as usize] {
                self.counters.unknown_camera += 1;
                return;
            }
        }
        if let (Some(limit), Payload::Detection { .. }) = (self.shed_after_ns, d.payload) {
            if d.wire_ns > 0 && self.clock.now() - MonoTime(d.wire_ns) > limit {
                self.counters.valid += 1;
                self.counters.shed_stale += 1;
                return;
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
                stamp: SessionTime::of_stamp(stamp_ns, epoch),
                frame,
                u,
                v,
            },
            Payload::Shot { id, contact_ns } => Kind::Shot {
                id,
                contact: SessionTime::of_stamp(contact_ns, epoch),
            },
            Payload::Pose {
                camera,
                stamp_ns,
                track,
                kp,
            } => Kind::Pose {
                camera,
                sample: ballrig_estimator::tcn::PoseSample {
                    t: SessionTime::of_stamp(stamp_ns, epoch).secs(),
                    track,
                    kp,
                },
            },
        };
        self.counters.valid += 1;
        let delivery = Delivery {
            seq: d.seq,
            send: SessionTime(0),
            arrival: SessionTime(0),
            copy: d.copy,
            kind,
        };
        let Self {
            driver,
            predictions,
            counters,
            timing,
            ..
        } = self;
        // The datagram's wire time is its send, on the service's clock.
        let sent_at = (d.wire_ns > 0).then_some(MonoTime(d.wire_ns));
        driver.handle_sent(&delivery, sent_at, &mut |e| {
            timing.on_event(&e);
            if let Some(p) = e.fed() {
                let sent = match (&*predictions, p.estimate, from) {
                    (Predictions::To(sock, to), Some(est), _) => {
                        Some(sock.send_to(&encode_prediction(d.seq, &est), to))
                    }
                    (Predictions::ToSender(sock), Some(est), Some(to)) => {
                        Some(sock.send_to(&encode_prediction(d.seq, &est), to))
                    }
                    (Predictions::ToSender(sock), None, Some(to)) => {
                        Some(sock.send_to(&encode_no_track(d.seq), to))
                    }
                    _ => None,
                };
                if sent.is_some_and(|r| r.is_ok()) {
                    counters.predictions_sent += 1;
                }
            }
            emit(e)
        });
    }
}

/// Receives until `stop` (or until `idle_end` passes with nothing after
/// `done` is set); `on_processed` sees each handled datagram.
pub fn run(
    socket: &UdpSocket,
    service: &mut Service,
    stop: &AtomicBool,
    done: &AtomicBool,
    mut on_event: impl FnMut(Event),
) -> std::io::Result<()> {
    socket.set_read_timeout(Some(Duration::from_millis(2)))?;
    let mut buf = [0u8; 2048];
    let mut idle_since: Option<MonoTime> = None;
    while !stop.load(Ordering::Relaxed) {
        match socket.recv_from(&mut buf) {
            Ok((n, from)) => {
                idle_since = None;
                service.handle(&buf[..n], Some(from), &mut on_event);
                // Deferred work, once the prediction is sent.
                service.driver.idle();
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
                    let now = service.clock.now();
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drive::{SpinPriorMode, SpinPriors};
    use ballrig_timing::clock::Manual;

    fn service(clock: Arc<Manual>) -> Service {
        let f = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/default.mcap");
        let cams = crate::session::calibration::read_cameras(&f).unwrap();
        let ids: Vec<u8> = cams.iter().map(|c| c.id).collect();
        let tracker: Box<dyn ballrig_estimator::tracker::Tracker + Send> = Box::new(
            ballrig_estimator::baseline::ekf(&cams, Default::default(), Default::default()),
        );
        let driver = Driver::new(
            tracker,
            SpinPriors::new(SpinPriorMode::None, Default::default()),
            clock.clone(),
        );
        Service::new(driver, clock, &ids, Predictions::None, Some(0))
    }

    fn detection(seq: u64, wire_ns: i64) -> crate::datagram::Encoded {
        Datagram {
            seq,
            wire_ns,
            copy: 0,
            payload: Payload::Detection {
                camera: 1,
                stamp_ns: seq as i64 * 7_000_000,
                frame: seq as u32,
                u: 700.0,
                v: 400.0,
                radius: 0.0,
                confidence: 1.0,
            },
        }
        .encode()
    }

    #[test]
    fn shedding_and_latency_go_by_the_services_clock() {
        let clock = Arc::new(Manual::default());
        clock.set(10_000_000_000);
        let mut s = service(clock.clone());
        s.shed_after_ns = Some(50_000_000);
        let mut fed = 0;
        let mut count = |e: Event| fed += e.fed().is_some() as u32;
        // 60 ms old by the service's clock: shed; 40 ms: processed, its
        // end-to-end time what that clock says.
        s.handle(&detection(1, 9_940_000_000), None, &mut count);
        s.handle(&detection(2, 9_960_000_000), None, &mut count);
        assert_eq!((s.counters.valid, s.counters.shed_stale, fed), (2, 1, 1));
        let e2e = s.timing.end_to_end.percentiles().expect("one recorded");
        assert!((e2e.max - 40_000.0).abs() < 40.0, "{e2e:?} us");
        assert_eq!(
            s.timing.deadline_misses, 1,
            "40 ms is beyond the 5 ms budget"
        );
    }
}
