//! The replayer's schedule: the session's detections and shot events, each
//! with its send time (the recorded publish time, relative to the session's
//! start) and its arrival time at the tracker (send + injected network), in
//! arrival order.
//!
//! The session streams in log-time order, which differs from arrival order
//! by at most the recorded transport and clock offsets; a small look-ahead
//! heap restores arrival order without reading the session ahead further.

use super::network::{fate, NetworkOptions};
use crate::session::{Payload, SessionReader};
use ballrig_estimator::tcn::{Layout, PoseSample};
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// What is delivered to the tracker.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Kind {
    Detection {
        camera: u8,
        stamp_ns: i64,
        frame: u32,
        u: f64,
        v: f64,
    },
    Shot {
        id: u32,
        contact_ns: i64,
    },
    /// One person in one pose frame (the keypoints the TCN reads); `t` of
    /// the sample is s from the session epoch.
    Pose {
        camera: u8,
        sample: PoseSample,
    },
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Delivery {
    /// Position in the session's stream (the network's sequence number).
    pub seq: u64,
    /// Scheduled send time, ns from the session epoch.
    pub send_ns: i64,
    /// Scheduled arrival at the tracker, ns from the session epoch.
    pub arrival_ns: i64,
    /// 0 for the original, 1 for a duplicate.
    pub copy: u8,
    pub kind: Kind,
}

#[derive(PartialEq)]
struct Keyed(i64, u64, u8, Delivery);
impl Eq for Keyed {}
impl PartialOrd for Keyed {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Keyed {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        (self.0, self.1, self.2).cmp(&(o.0, o.1, o.2))
    }
}

/// Counts of what the network did.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct NetworkCounts {
    pub sent: u64,
    pub lost: u64,
    pub duplicated: u64,
}

pub struct Schedule {
    reader: SessionReader,
    epoch_ns: i64,
    net: NetworkOptions,
    heap: BinaryHeap<Reverse<Keyed>>,
    seq: u64,
    done: bool,
    /// Latest log time read, ns from epoch (after `shift_ns`).
    horizon_ns: i64,
    /// Subtracted from every time after a gap of more than an hour in log
    /// time, which closes to [`CLOSED_GAP_NS`]: a clock that jumped must
    /// not make a real-time replay wait for years (the reader names the
    /// gap as a problem).
    shift_ns: i64,
    pub counts: NetworkCounts,
}

/// How far beyond the earliest pending arrival the session is read, ns: more
/// than any recorded transport delay, clock offset and injected reordering.
const LOOKAHEAD_NS: i64 = 50_000_000;

/// What a gap of more than an hour in log time closes to, ns.
pub const CLOSED_GAP_NS: i64 = 1_000_000_000;

impl Schedule {
    pub fn new(reader: SessionReader, epoch_ns: i64, net: NetworkOptions) -> Self {
        Self {
            reader,
            epoch_ns,
            net,
            heap: BinaryHeap::new(),
            seq: 0,
            done: false,
            horizon_ns: i64::MIN,
            shift_ns: 0,
            counts: NetworkCounts::default(),
        }
    }

    pub fn reader(&self) -> &SessionReader {
        &self.reader
    }

    fn pull(&mut self) {
        let Some(rec) = self.reader.next() else {
            self.done = true;
            return;
        };
        // Log times past i64 are past the year 2262: saturate, the gap
        // below closes them.
        let raw = i64::try_from(rec.log_time).unwrap_or(i64::MAX) - self.epoch_ns;
        if self.horizon_ns != i64::MIN
            && raw.saturating_sub(self.shift_ns) - self.horizon_ns
                > crate::session::reader::MAX_GAP_NS as i64
        {
            self.shift_ns = raw - self.horizon_ns - CLOSED_GAP_NS;
        }
        let log = raw - self.shift_ns;
        self.horizon_ns = log;
        let publish = i64::try_from(rec.publish_time).unwrap_or(i64::MAX);
        let publish = publish
            .saturating_sub(self.epoch_ns)
            .saturating_sub(self.shift_ns);
        // A publish time far from its log time is not a send time.
        let publish = if (publish - log).abs() > CLOSED_GAP_NS {
            log
        } else {
            publish
        };
        let kind = match rec.payload {
            Payload::Detection { camera, det } => Kind::Detection {
                camera,
                stamp_ns: det.header.stamp_ns.saturating_sub(self.epoch_ns),
                frame: det.frame,
                u: det.u,
                v: det.v,
            },
            Payload::Shot(s) => {
                // Shot events come from the rig itself, not over the camera
                // network: delivered at their log time.
                let d = Delivery {
                    seq: self.seq,
                    send_ns: log,
                    arrival_ns: log,
                    copy: 0,
                    kind: Kind::Shot {
                        id: s.shot_id,
                        contact_ns: s.header.stamp_ns.saturating_sub(self.epoch_ns),
                    },
                };
                self.seq += 1;
                self.heap.push(Reverse(Keyed(d.arrival_ns, d.seq, 0, d)));
                return;
            }
            Payload::Pose(p) => {
                // Pose frames cross the same Ethernet, with its latency but
                // outside the detections' sequence (their loss, jitter and
                // duplication stay what they were without poses).
                let Some(layout) = Layout::parse(&p.layout) else {
                    return;
                };
                let t = (p.header.stamp_ns - self.epoch_ns) as f64 * 1e-9;
                let Some(sample) =
                    PoseSample::from_keypoints(t, p.track_id, layout, &p.x, &p.y, &p.score)
                else {
                    return;
                };
                let camera = p
                    .header
                    .frame_id
                    .strip_prefix("camera_")
                    .and_then(|n| n.parse().ok())
                    .unwrap_or(255);
                let send = publish;
                let d = Delivery {
                    seq: self.seq,
                    send_ns: send,
                    arrival_ns: send + self.net.latency_ns,
                    copy: 0,
                    kind: Kind::Pose { camera, sample },
                };
                self.heap.push(Reverse(Keyed(d.arrival_ns, d.seq, 2, d)));
                return;
            }
            _ => return,
        };
        let seq = self.seq;
        self.seq += 1;
        self.counts.sent += 1;
        let send = publish;
        match fate(&self.net, seq) {
            None => self.counts.lost += 1,
            Some((d0, dup)) => {
                let d = Delivery {
                    seq,
                    send_ns: send,
                    arrival_ns: send + d0,
                    copy: 0,
                    kind,
                };
                self.heap.push(Reverse(Keyed(d.arrival_ns, seq, 0, d)));
                if let Some(d1) = dup {
                    self.counts.duplicated += 1;
                    let d = Delivery {
                        arrival_ns: send + d1,
                        copy: 1,
                        ..d
                    };
                    self.heap.push(Reverse(Keyed(d.arrival_ns, seq, 1, d)));
                }
            }
        }
    }

    /// The next delivery in arrival order.
    #[allow(clippy::should_implement_trait)]
    pub fn next(&mut self) -> Option<Delivery> {
        loop {
            let ready = match self.heap.peek() {
                Some(Reverse(k)) => self.done || self.horizon_ns > k.0 + LOOKAHEAD_NS,
                None => self.done,
            };
            if ready {
                return self.heap.pop().map(|Reverse(k)| k.3);
            }
            self.pull();
        }
    }
}
