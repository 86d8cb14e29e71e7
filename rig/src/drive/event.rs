//! The driver's one event stream: what happened to each delivery, in the
//! order it happened. Scoring, the results, the estimates MCAP, the trace,
//! the provisional results and the progress bar all read it.

use super::delivery::{Delivery, Kind};
use ballrig_estimator::tracker::{Estimate, Outcome, ResidualHistogram, SpinPrior};
use ballrig_timing::time::SessionTime;

/// What became of one detection.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fate {
    /// Dropped before the tracker (`--exclude-camera`).
    Excluded,
    /// A network duplicate of one already fed.
    Duplicate,
    /// Fed to the tracker, which said this.
    Fed(Outcome),
}

/// When the statement about a detection came, against when the detection
/// was sent (what its deadline counts from).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Answer {
    /// The send time is not known (a fast replay): compute time only.
    Untimed,
    /// This many ns after the detection was sent.
    After(i64),
    /// Never: a tracker under test that did not answer it.
    Never,
}

/// One detection, processed.
#[derive(Clone, Copy, Debug)]
pub struct Processed {
    pub delivery: Delivery,
    pub fate: Fate,
    /// The tracker's estimate after it (`None` unless fed and a track stands).
    pub estimate: Option<Estimate>,
    /// The driver's time on it, ns (by the driver's clock).
    pub compute_ns: i64,
    /// When the statement came after the detection's send.
    pub answer: Answer,
}

impl Processed {
    /// The tracker's outcome, when it was fed.
    pub fn outcome(&self) -> Option<Outcome> {
        match self.fate {
            Fate::Fed(o) => Some(o),
            _ => None,
        }
    }
    /// Camera and stamp of the detection.
    pub fn detection(&self) -> (u8, SessionTime) {
        match self.delivery.kind {
            Kind::Detection { camera, stamp, .. } => (camera, stamp),
            _ => unreachable!("a Processed is a detection's"),
        }
    }
}

#[derive(Clone, Debug)]
pub enum Event {
    /// A shot event: the tracker starts the shot with this prior, taken
    /// from the session's spin label when `from_label`.
    ShotStarted {
        delivery: Delivery,
        shot: u32,
        prior: SpinPrior,
        from_label: bool,
    },
    /// The TCN ran for a shot: the prior it gave (now the tracker's) or why
    /// it gave none (the shot keeps its first prior), and its time.
    PriorSet {
        shot: u32,
        prior: Result<SpinPrior, String>,
        compute_ns: i64,
    },
    PoseFrame {
        delivery: Delivery,
    },
    Detection(Processed),
    /// The tracker ended a track early (after the detection at `t`, s).
    TrackReset {
        t: f64,
        reason: &'static str,
    },
    /// The run is over; the tracker's per-camera residuals and what it
    /// learned of the court, if it learns it.
    Finished {
        camera_residuals: Vec<ResidualHistogram>,
        court: Option<ballrig_estimator::tracker::LearnedCourt>,
    },
}

impl Event {
    /// The delivery this event is about, if it is about one.
    pub fn delivery(&self) -> Option<&Delivery> {
        match self {
            Event::ShotStarted { delivery, .. } | Event::PoseFrame { delivery } => Some(delivery),
            Event::Detection(p) => Some(&p.delivery),
            _ => None,
        }
    }
    pub fn delivery_mut(&mut self) -> Option<&mut Delivery> {
        match self {
            Event::ShotStarted { delivery, .. } | Event::PoseFrame { delivery } => Some(delivery),
            Event::Detection(p) => Some(&mut p.delivery),
            _ => None,
        }
    }
    /// The processed detection, if this is one that reached the tracker.
    pub fn fed(&self) -> Option<&Processed> {
        match self {
            Event::Detection(p) if matches!(p.fate, Fate::Fed(_)) => Some(p),
            _ => None,
        }
    }
}

/// A reader of the event stream: scoring, the counts, timing, the
/// estimates MCAP each see every event, in order.
pub trait Consumer {
    fn on_event(&mut self, e: &Event);
}
