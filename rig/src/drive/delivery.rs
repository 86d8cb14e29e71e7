//! What reaches the tracker: a detection, a shot event from the rig or a
//! pose frame, with when it was sent and when it arrives.

use ballrig_estimator::tcn::PoseSample;
use ballrig_timing::time::SessionTime;

/// What is delivered to the tracker.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Kind {
    Detection {
        camera: u8,
        /// The frame's exposure.
        stamp: SessionTime,
        frame: u32,
        u: f64,
        v: f64,
    },
    Shot {
        id: u32,
        contact: SessionTime,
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
    /// Scheduled send time.
    pub send: SessionTime,
    /// Scheduled arrival at the tracker.
    pub arrival: SessionTime,
    /// 0 for the original, 1 for a duplicate.
    pub copy: u8,
    pub kind: Kind,
}

/// An item ordered by its key alone (a heap of deliveries by arrival, or by
/// send time, with the sequence number and copy breaking ties).
#[derive(Clone, Copy, Debug)]
pub struct ByKey<K, T>(pub K, pub T);

impl<K: Ord, T> PartialEq for ByKey<K, T> {
    fn eq(&self, o: &Self) -> bool {
        self.0 == o.0
    }
}
impl<K: Ord, T> Eq for ByKey<K, T> {}
impl<K: Ord, T> PartialOrd for ByKey<K, T> {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl<K: Ord, T> Ord for ByKey<K, T> {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        self.0.cmp(&o.0)
    }
}

/// A delivery's place in arrival order.
pub type ArrivalKey = (SessionTime, u64, u8);

impl Delivery {
    /// By arrival, then sequence number, then copy.
    pub fn arrival_key(&self) -> ArrivalKey {
        (self.arrival, self.seq, self.copy)
    }
    /// By send time, then sequence number, then copy.
    pub fn send_key(&self) -> ArrivalKey {
        (self.send, self.seq, self.copy)
    }
}
