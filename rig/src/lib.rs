//! ballrig: sessions, the simulator, replay, scoring, gates and reports.
//!
//! Data flow: session (read / simulated) -> replay (pacer, injected network,
//! tracker) -> events -> scoring -> gates and reports.

pub mod calibrate;
pub mod cli;
pub mod datagram;
pub mod drive;
pub mod gate;
pub mod label;
pub mod replay;
pub mod report;
pub mod results;
pub mod scoring;
pub mod serve;
pub mod session;
pub mod sim;
pub mod tally;
pub mod truth;
