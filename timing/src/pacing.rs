//! Waiting until absolute deadlines: sleep until close, then spin briefly.
//!
//! Deadlines are absolute (origin + scheduled offset), never "sleep N after
//! the last send", so errors do not accumulate over a session.

use crate::clock::Clock;
use crate::time::MonoTime;

/// How the pacer gives up the CPU.
pub trait Sleeper {
    fn sleep_ns(&self, ns: i64);
    /// One iteration of a busy wait.
    fn spin(&self) {
        std::hint::spin_loop();
    }
}

/// The operating system's sleep.
pub struct OsSleeper;

impl Sleeper for OsSleeper {
    fn sleep_ns(&self, ns: i64) {
        if ns > 0 {
            std::thread::sleep(std::time::Duration::from_nanos(ns as u64));
        }
    }
}

pub struct Pacer<'a, C: Clock + ?Sized, S: Sleeper> {
    pub clock: &'a C,
    pub sleeper: S,
    /// Stop sleeping this long before a deadline and spin the rest (the
    /// kernel's timer slack and wake-up latency: tens of us, with outliers
    /// of several hundred on a shared VM, hence a whole ms).
    pub spin_ns: i64,
}

impl<'a, C: Clock + ?Sized, S: Sleeper> Pacer<'a, C, S> {
    pub fn new(clock: &'a C, sleeper: S) -> Self {
        Self {
            clock,
            sleeper,
            spin_ns: 1000000,
        }
    }

    /// Returns once the clock reads at least `deadline`, with the time it
    /// read then. `stop` is polled while waiting; when it says so the wait
    /// ends early (returns None).
    pub fn wait_until(&self, deadline: MonoTime, stop: &dyn Fn() -> bool) -> Option<MonoTime> {
        loop {
            let now = self.clock.now();
            if now >= deadline {
                return Some(now);
            }
            if stop() {
                return None;
            }
            let left = deadline - now;
            if left > self.spin_ns {
                // Sleep in slices of at most 20 ms so a stop is noticed.
                self.sleeper.sleep_ns((left - self.spin_ns).min(20_000_000));
            } else {
                self.sleeper.spin();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::Manual;
    use std::cell::RefCell;

    /// Advances the manual clock by what it is asked to sleep, and by 1 us
    /// per spin; records the calls.
    struct Fake<'a> {
        clock: &'a Manual,
        calls: RefCell<Vec<(char, i64)>>,
    }
    impl Sleeper for &Fake<'_> {
        fn sleep_ns(&self, ns: i64) {
            self.calls.borrow_mut().push(('s', ns));
            self.clock.advance(ns);
        }
        fn spin(&self) {
            self.calls.borrow_mut().push(('p', 1000));
            self.clock.advance(1000);
        }
    }

    #[test]
    fn sleeps_to_the_spin_margin_then_spins_to_the_deadline() {
        let clock = Manual::default();
        clock.set(1_000_000);
        let fake = Fake {
            clock: &clock,
            calls: RefCell::new(Vec::new()),
        };
        let p = Pacer::new(&clock, &fake);
        let at = p.wait_until(MonoTime(6_000_000), &|| false).unwrap();
        assert_eq!(at, MonoTime(6_000_000));
        let calls = fake.calls.borrow();
        assert_eq!(calls[0], ('s', 5_000_000 - 1_000_000));
        assert!(calls[1..].iter().all(|c| c.0 == 'p'));
        assert_eq!(calls.len(), 1 + 1000);
    }

    #[test]
    fn a_past_deadline_returns_at_once_and_long_waits_are_sliced() {
        let clock = Manual::default();
        clock.set(10);
        let fake = Fake {
            clock: &clock,
            calls: RefCell::new(Vec::new()),
        };
        let p = Pacer::new(&clock, &fake);
        assert_eq!(p.wait_until(MonoTime(5), &|| false), Some(MonoTime(10)));
        assert!(fake.calls.borrow().is_empty());
        p.wait_until(MonoTime(100_000_000), &|| false).unwrap();
        assert!(fake.calls.borrow().iter().all(|c| c.1 <= 20_000_000));
    }

    #[test]
    fn a_stop_ends_the_wait() {
        let clock = Manual::default();
        let fake = Fake {
            clock: &clock,
            calls: RefCell::new(Vec::new()),
        };
        let p = Pacer::new(&clock, &fake);
        assert_eq!(
            p.wait_until(MonoTime(1_000_000_000), &|| clock.now()
                > MonoTime(50_000_000)),
            None
        );
    }
}
