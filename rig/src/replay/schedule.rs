//! The replayer's schedule: the session's detections and shot events, each
//! with its send time (the recorded publish time, relative to the session's
//! start) and its arrival time at the tracker (send + injected network), in
//! arrival order.
//!
//! The session streams in log-time order, which differs from arrival order
//! by at most the recorded transport and clock offsets; a small look-ahead
//! heap restores arrival order without reading the session ahead further.

use super::network::{fate, NetworkOptions};
use crate::drive::delivery::ByKey;
pub use crate::drive::{Delivery, Kind};
use crate::session::calibration::camera_index;
use crate::session::{Payload, SessionReader};
use ballrig_estimator::tcn::{Layout, PoseSample};
use ballrig_timing::time::SessionTime;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// Deliveries in the look-ahead heap by arrival; a pose frame sorts after
/// the detection of its sequence number (tiebreak 2).
type Keyed = ByKey<(SessionTime, u64, u8), Delivery>;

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
pub const CLOSED_GAP_NS: i64 = ballrig_timing::time::NS_PER_S;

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
                stamp: SessionTime::of_stamp(det.header.stamp_ns, self.epoch_ns),
                frame: det.frame,
                u: det.u,
                v: det.v,
            },
            Payload::Shot(s) => {
                // Shot events come from the rig itself, not over the camera
                // network: delivered at their log time.
                let d = Delivery {
                    seq: self.seq,
                    send: SessionTime(log),
                    arrival: SessionTime(log),
                    copy: 0,
                    kind: Kind::Shot {
                        id: s.shot_id,
                        contact: SessionTime::of_stamp(s.header.stamp_ns, self.epoch_ns),
                    },
                };
                self.seq += 1;
                self.heap.push(Reverse(ByKey((d.arrival, d.seq, 0), d)));
                return;
            }
            Payload::Pose(p) => {
                // Pose frames cross the same Ethernet, with its latency but
                // outside the detections' sequence (their loss, jitter and
                // duplication stay what they were without poses).
                let Some(layout) = Layout::parse(&p.layout) else {
                    return;
                };
                let t = SessionTime::of_stamp(p.header.stamp_ns, self.epoch_ns).secs();
                let Some(sample) =
                    PoseSample::from_keypoints(t, p.track_id, layout, &p.x, &p.y, &p.score)
                else {
                    return;
                };
                let camera = camera_index(&p.header.frame_id).unwrap_or(255);
                let send = publish;
                let d = Delivery {
                    seq: self.seq,
                    send: SessionTime(send),
                    arrival: SessionTime(send + self.net.latency_ns),
                    copy: 0,
                    kind: Kind::Pose { camera, sample },
                };
                self.heap.push(Reverse(ByKey((d.arrival, d.seq, 2), d)));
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
                    send: SessionTime(send),
                    arrival: SessionTime(send + d0),
                    copy: 0,
                    kind,
                };
                self.heap.push(Reverse(ByKey((d.arrival, seq, 0), d)));
                if let Some(d1) = dup {
                    self.counts.duplicated += 1;
                    let d = Delivery {
                        arrival: SessionTime(send + d1),
                        copy: 1,
                        ..d
                    };
                    self.heap.push(Reverse(ByKey((d.arrival, seq, 1), d)));
                }
            }
        }
    }

    /// The next delivery in arrival order.
    #[allow(clippy::should_implement_trait)]
    pub fn next(&mut self) -> Option<Delivery> {
        loop {
            let ready = match self.heap.peek() {
                Some(Reverse(k)) => self.done || self.horizon_ns > k.0 .0.ns() + LOOKAHEAD_NS,
                None => self.done,
            };
            if ready {
                return self.heap.pop().map(|Reverse(k)| k.1);
            }
            self.pull();
        }
    }
}
