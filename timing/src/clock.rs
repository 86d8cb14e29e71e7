//! Monotonic clocks: the real one, and a manual one for tests.

use crate::time::MonoTime;
use std::sync::atomic::{AtomicI64, Ordering};
use std::time::Instant;

/// A monotonic clock.
pub trait Clock: Send + Sync {
    fn now(&self) -> MonoTime;
}

/// The machine's monotonic clock, from an origin.
pub struct Monotonic {
    origin: Instant,
}

impl Monotonic {
    pub fn new() -> Self {
        Self {
            origin: Instant::now(),
        }
    }
}

impl Default for Monotonic {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for Monotonic {
    fn now(&self) -> MonoTime {
        MonoTime(self.origin.elapsed().as_nanos() as i64)
    }
}

/// A clock that moves only when told to.
#[derive(Default)]
pub struct Manual {
    now: AtomicI64,
}

impl Manual {
    pub fn set(&self, ns: i64) {
        self.now.store(ns, Ordering::SeqCst);
    }
    pub fn advance(&self, ns: i64) {
        self.now.fetch_add(ns, Ordering::SeqCst);
    }
}

impl Clock for Manual {
    fn now(&self) -> MonoTime {
        MonoTime(self.now.load(Ordering::SeqCst))
    }
}

/// CLOCK_MONOTONIC itself: the same axis in every process on the machine,
/// so a reading sent in a datagram means the same to its receiver.
pub struct SystemMonotonic;

impl Clock for SystemMonotonic {
    fn now(&self) -> MonoTime {
        MonoTime(crate::pinning::monotonic_ns())
    }
}
