//! The replay rig: a prepared session -> schedule (send times, injected
//! network) -> the driver (tracker) -> its event stream -> scoring, counts
//! and the caller's consumers -> results. `--fast` runs it as fast as
//! possible, deterministically; real time paces it against the clock.

mod consumers;
pub mod dut;
pub mod estimates;
pub mod export;
mod fast;
mod hindsight;
pub mod network;
mod options;
mod paced;
pub mod play;
pub mod prepared;
pub mod realtime;
pub mod ros2;
pub mod schedule;

pub use crate::drive::{EstimatorKind, Event};
pub use consumers::tcn_block;
pub(crate) use consumers::{results, Consumers};
pub use fast::{collect_tracks, run_fast};
pub use options::ReplayOptions;
pub use paced::{run_realtime, run_realtime_prepared, Transport};
pub use prepared::{load_tcn, Prepared};

use crate::results::TruthKind;
use ballrig_timing::clock::{Clock, Monotonic};
use std::sync::Arc;

/// The machine's monotonic clock, for runs that are not given one.
pub fn machine_clock() -> Arc<dyn Clock> {
    Arc::new(Monotonic::new())
}

/// The truth to score against: the session's, or, when it has no bounce
/// truth (a field recording), hindsight truth.
pub fn truth_for(opts: &ReplayOptions) -> anyhow::Result<(crate::truth::SessionTruth, TruthKind)> {
    let p = Prepared::new(opts, &machine_clock())?;
    Ok((p.truth, p.truth_kind))
}
