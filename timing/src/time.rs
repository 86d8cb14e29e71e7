//! Time as types. A session's time and the machine's monotonic time are
//! different axes; each is a type here, and seconds and nanoseconds are
//! converted in this file only.
//!
//! - [`SessionTime`]: ns from a session's epoch (its first log time). The
//!   replay's schedule, the driver, the truth and the scoring share it; the
//!   tracker's `f64` seconds are this axis in seconds.
//! - [`MonoTime`]: a reading of a [`crate::clock::Clock`] (CLOCK_MONOTONIC
//!   for the rig: the same axis in every process on the machine, so a
//!   reading sent in a datagram means the same to its receiver).
//! - Durations are `i64` ns, the unit histograms record; [`secs`] and
//!   [`ns`] convert them.

use std::ops::{Add, Sub};

/// Nanoseconds in a second.
pub const NS_PER_S: i64 = 1_000_000_000;

/// A duration in ns, in seconds.
pub fn secs(ns: i64) -> f64 {
    ns as f64 * 1e-9
}

/// A duration in seconds, in ns (rounded to the nearest).
pub fn ns(secs: f64) -> i64 {
    (secs * 1e9).round() as i64
}

/// A time on a session's axis, ns from its epoch.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct SessionTime(pub i64);

impl SessionTime {
    /// A recorded stamp (ns since the Unix epoch, as log times and header
    /// stamps are) on the axis of a session whose epoch is `epoch_ns`.
    pub fn of_stamp(stamp_ns: i64, epoch_ns: i64) -> Self {
        SessionTime(stamp_ns.saturating_sub(epoch_ns))
    }
    /// Back to a recorded stamp.
    pub fn stamp(self, epoch_ns: i64) -> i64 {
        epoch_ns + self.0
    }
    /// Seconds from the epoch: the tracker's time.
    pub fn secs(self) -> f64 {
        secs(self.0)
    }
    /// The tracker's seconds on this axis (rounded to the nearest ns).
    pub fn from_secs(s: f64) -> Self {
        SessionTime(ns(s))
    }
    pub fn ns(self) -> i64 {
        self.0
    }
}

impl Add<i64> for SessionTime {
    type Output = SessionTime;
    fn add(self, ns: i64) -> SessionTime {
        SessionTime(self.0 + ns)
    }
}

impl Sub for SessionTime {
    type Output = i64;
    fn sub(self, o: SessionTime) -> i64 {
        self.0 - o.0
    }
}

/// The time a tracker has from a detection's send to its answer
/// (`--budget`, 5 ms by default): answered later, or never, is a deadline
/// miss. One rule for the in-process runners, `serve` and a tracker under
/// test.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct Budget(i64);

impl Budget {
    pub const DEFAULT: Budget = Budget(5_000_000);

    pub fn from_ns(ns: i64) -> Self {
        Budget(ns)
    }

    pub fn ns(self) -> i64 {
        self.0
    }

    /// Whether an answer `elapsed_ns` after its detection's send missed it.
    pub fn missed(self, elapsed_ns: i64) -> bool {
        elapsed_ns > self.0
    }

    /// The deadline of a detection sent at `sent`.
    pub fn deadline(self, sent: MonoTime) -> MonoTime {
        sent + self.0
    }
}

impl Default for Budget {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// A reading of a monotonic clock, ns.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct MonoTime(pub i64);

impl Add<i64> for MonoTime {
    type Output = MonoTime;
    fn add(self, ns: i64) -> MonoTime {
        MonoTime(self.0 + ns)
    }
}

impl Sub for MonoTime {
    type Output = i64;
    fn sub(self, o: MonoTime) -> i64 {
        self.0 - o.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stamps_and_seconds_go_there_and_back() {
        let epoch = 1_767_225_600_000_000_000;
        let t = SessionTime::of_stamp(epoch + 2_500_000_001, epoch);
        assert_eq!(t, SessionTime(2_500_000_001));
        assert_eq!(t.stamp(epoch), epoch + 2_500_000_001);
        assert_eq!(SessionTime::from_secs(t.secs()), t);
        assert_eq!(
            SessionTime::from_secs(2.9999999996),
            SessionTime(3_000_000_000)
        );
        assert_eq!(MonoTime(5) + 3 - MonoTime(2), 6);
    }
}
