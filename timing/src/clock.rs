//! Monotonic clocks: the real one, and a manual one for tests.

use std::sync::atomic::{AtomicI64, Ordering};
use std::time::Instant;

/// Nanoseconds on a monotonic axis.
pub trait Clock: Send + Sync {
    fn now_ns(&self) -> i64;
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
    fn now_ns(&self) -> i64 {
        self.origin.elapsed().as_nanos() as i64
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
    fn now_ns(&self) -> i64 {
        self.now.load(Ordering::SeqCst)
    }
}
