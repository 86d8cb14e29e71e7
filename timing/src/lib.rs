//! Time for the rig: session and monotonic time as types (`time`), clocks
//! (real and injected), pacing against absolute deadlines, a lock-free queue between the replayer's core and the
//! tracker's, core pinning, and latency histograms.
//!
//! Logic never reads the clock itself: it is handed a [`clock::Clock`] (and
//! the pacer a [`pacing::Sleeper`]), so tests of timing logic run on a
//! manual clock.

pub mod clock;
pub mod histogram;
pub mod pacing;
pub mod pinning;
pub mod spsc;
pub mod time;
