//! Latency and deadlines, read from the event stream like every other
//! output: each statement's compute time, and where its detection's send
//! is known, how long after it the statement came against the budget. The
//! in-process runners, `serve` and the tracker under test count their
//! deadline misses here and nowhere else.

use super::event::{Answer, Consumer, Event};
use ballrig_timing::histogram::Latency;
use ballrig_timing::time::Budget;

#[derive(Default)]
pub struct Timing {
    pub budget: Budget,
    /// The driver's time on each detection fed.
    pub compute: Latency,
    /// Send to statement, where the send is known.
    pub end_to_end: Latency,
    /// Statements later than the budget, and detections never answered.
    pub deadline_misses: u64,
}

impl Timing {
    pub fn new(budget: Budget) -> Self {
        Self {
            budget,
            ..Self::default()
        }
    }
}

impl Consumer for Timing {
    fn on_event(&mut self, e: &Event) {
        let Some(p) = e.fed() else {
            return;
        };
        self.compute.record(p.compute_ns);
        match p.answer {
            Answer::Untimed => {}
            Answer::After(ns) => {
                self.end_to_end.record(ns);
                if self.budget.missed(ns) {
                    self.deadline_misses += 1;
                }
            }
            Answer::Never => self.deadline_misses += 1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drive::{Delivery, Fate, Kind, Processed};
    use ballrig_estimator::tracker::Outcome;
    use ballrig_timing::time::SessionTime;

    fn fed(answer: Answer, fate: Fate) -> Event {
        Event::Detection(Processed {
            delivery: Delivery {
                seq: 0,
                send: SessionTime(0),
                arrival: SessionTime(0),
                copy: 0,
                kind: Kind::Detection {
                    camera: 0,
                    stamp: SessionTime(0),
                    frame: 0,
                    u: 0.0,
                    v: 0.0,
                },
            },
            fate,
            estimate: None,
            compute_ns: 20_000,
            answer,
        })
    }

    /// Late and never are misses, in time and untimed are not; only what
    /// reached the tracker is timed.
    #[test]
    fn misses_are_late_or_never_answered_statements() {
        let mut t = Timing::new(Budget::from_ns(5_000_000));
        let used = Fate::Fed(Outcome::Used);
        for a in [
            Answer::Untimed,
            Answer::After(4_000_000),
            Answer::After(5_000_000),
            Answer::After(5_000_001),
            Answer::Never,
        ] {
            t.on_event(&fed(a, used));
        }
        t.on_event(&fed(Answer::After(9_000_000), Fate::Duplicate));
        assert_eq!(t.deadline_misses, 2);
        assert_eq!(t.compute.len(), 5);
        assert_eq!(t.end_to_end.len(), 3);
    }
}
