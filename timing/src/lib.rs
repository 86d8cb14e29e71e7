//! Time for the rig: clocks (real and injected), latency histograms, and
//! (as the replay rig lands) pacing and core pinning.
//!
//! Logic never reads the clock itself: it is handed a [`clock::Clock`], so
//! tests of timing logic run on a manual clock.

pub mod clock;
pub mod histogram;
