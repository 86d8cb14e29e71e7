//! The driver, beneath the replay and the field service: it takes
//! deliveries in arrival order, drops excluded cameras and network
//! duplicates, gives each shot its spin prior (the label, or the TCN on the
//! hitter's pose once the window is in), feeds the tracker, and tells what
//! happened as one stream of [`Event`]s. It scores nothing and writes
//! nothing: the consumers of the stream do.

pub mod dedup;
pub mod delivery;
pub mod event;
pub mod spin;
pub mod timing;

pub use delivery::{Delivery, Kind};
pub use event::{Answer, Consumer, Event, Fate, Processed};
pub use spin::{SpinPriorMode, SpinPriors};

/// Which tracker.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum EstimatorKind {
    Fg,
    Ekf,
    Aekf,
}

impl EstimatorKind {
    pub fn name(self) -> &'static str {
        match self {
            EstimatorKind::Fg => "fg",
            EstimatorKind::Ekf => "ekf",
            EstimatorKind::Aekf => "aekf",
        }
    }
}

impl std::fmt::Display for EstimatorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

use ballrig_estimator::camera::Camera;
use ballrig_estimator::tcn::{PoseHistory, SpinTcn};
use ballrig_estimator::tracker::{Detection, Tracker};
use ballrig_timing::clock::Clock;
use ballrig_timing::time::MonoTime;
use dedup::Dedup;
use std::sync::Arc;

/// How long after the contact the TCN waits for the pose window to
/// complete (the pose frame after the contact) before it runs on what it
/// has, s.
const POSE_WAIT_S: f64 = 0.1;

pub struct Driver<T: Tracker + ?Sized = dyn Tracker + Send> {
    tracker: Box<T>,
    clock: Arc<dyn Clock>,
    priors: SpinPriors,
    dedup: Dedup,
    excluded: [bool; 256],
    /// Recent pose frames, for the TCN's windows.
    pose: PoseHistory,
    tcn: Option<Arc<SpinTcn>>,
    /// The shot (id, contact s) whose TCN prior is still to come.
    pending_tcn: Option<(u32, f64)>,
    /// The hitter's AlphaPose track id, if known.
    pub hitter_track: Option<i32>,
}

impl<T: Tracker + ?Sized> Driver<T> {
    pub fn new(tracker: Box<T>, priors: SpinPriors, clock: Arc<dyn Clock>) -> Self {
        Self {
            tracker,
            clock,
            priors,
            dedup: Dedup::default(),
            excluded: [false; 256],
            pose: PoseHistory::new(),
            tcn: None,
            pending_tcn: None,
            hitter_track: None,
        }
    }

    /// The network for `--spin-prior tcn`.
    pub fn with_tcn(mut self, tcn: Arc<SpinTcn>) -> Self {
        self.tcn = Some(tcn);
        self
    }

    /// Drops these cameras' detections before the tracker.
    pub fn exclude(mut self, cams: &[u8]) -> Self {
        for &c in cams {
            self.excluded[c as usize] = true;
        }
        self
    }

    pub fn tracker(&self) -> &T {
        &self.tracker
    }

    pub fn into_tracker(self) -> Box<T> {
        self.tracker
    }

    /// The tracker's deferred work ([`Tracker::idle`]), for after the
    /// statement of the last detection has gone out.
    pub fn idle(&mut self) {
        self.tracker.idle();
    }

    /// Handles one delivery; `emit` sees what it did, in order.
    pub fn handle(&mut self, d: &Delivery, emit: &mut impl FnMut(Event)) {
        self.handle_sent(d, None, emit)
    }

    /// [`Self::handle`] of a delivery sent at `sent_at` (by the driver's
    /// clock): each statement says how long after its send it came.
    pub fn handle_sent(
        &mut self,
        d: &Delivery,
        sent_at: Option<MonoTime>,
        emit: &mut impl FnMut(Event),
    ) {
        let answer = |now: MonoTime| sent_at.map_or(Answer::Untimed, |s| Answer::After(now - s));
        match d.kind {
            Kind::Shot { id, contact } => {
                let (prior, from_label) = self.priors.at_start(id);
                let contact = contact.secs();
                self.tracker.start_shot(contact, prior);
                if self.priors.mode == SpinPriorMode::Tcn {
                    self.pending_tcn = Some((id, contact));
                }
                emit(Event::ShotStarted {
                    delivery: *d,
                    shot: id,
                    prior,
                    from_label,
                });
            }
            Kind::Pose { sample, .. } => {
                self.pose.push(sample);
                emit(Event::PoseFrame { delivery: *d });
            }
            Kind::Detection {
                camera,
                stamp,
                frame,
                u,
                v,
            } => {
                let t0 = self.clock.now();
                let fate = if self.excluded[camera as usize] {
                    Some(Fate::Excluded)
                } else if self.dedup.seen(camera, frame, stamp, u, v) {
                    Some(Fate::Duplicate)
                } else {
                    None
                };
                if let Some(fate) = fate {
                    let now = self.clock.now();
                    emit(Event::Detection(Processed {
                        delivery: *d,
                        fate,
                        estimate: None,
                        compute_ns: now - t0,
                        answer: answer(now),
                    }));
                    return;
                }
                let det = Detection {
                    camera,
                    t: stamp.secs(),
                    px: [u, v],
                };
                // The TCN's time counts in this detection's latency.
                self.run_tcn_if_due(det.t, emit);
                let outcome = self.tracker.feed(&det);
                let reset = self.tracker.take_reset_reason();
                let estimate = self.tracker.estimate();
                let now = self.clock.now();
                emit(Event::Detection(Processed {
                    delivery: *d,
                    fate: Fate::Fed(outcome),
                    estimate,
                    compute_ns: now - t0,
                    answer: answer(now),
                }));
                if let Some(reason) = reset {
                    emit(Event::TrackReset { t: det.t, reason });
                }
            }
        }
    }

    /// Runs the TCN for the pending shot once its window is complete (a
    /// pose frame after the contact has arrived) and a track gives the
    /// ball's heading, or once the wait is over.
    fn run_tcn_if_due(&mut self, now: f64, emit: &mut impl FnMut(Event)) {
        let Some((shot, contact)) = self.pending_tcn else {
            return;
        };
        let est = self.tracker.estimate();
        if !(self.pose.newest > contact && est.is_some()) && now <= contact + POSE_WAIT_S {
            return;
        }
        let heading = est.map(|e| e.state.v.y.atan2(e.state.v.x));
        self.pending_tcn = None;
        let Some(tcn) = self.tcn.clone() else {
            return;
        };
        let t0 = self.clock.now();
        let prior = self
            .pose
            .window(contact, self.hitter_track)
            .map_err(|e| e.to_string())
            .and_then(|w| tcn.prior(&w, heading).map_err(|e| e.to_string()));
        let compute_ns = self.clock.now() - t0;
        if let Ok(p) = prior {
            self.tracker.update_spin_prior(p);
        }
        emit(Event::PriorSet {
            shot,
            prior,
            compute_ns,
        });
    }

    /// Ends the run.
    pub fn finish(&mut self, emit: &mut impl FnMut(Event)) {
        emit(Event::Finished {
            camera_residuals: self.tracker.camera_residuals().to_vec(),
            court: self.tracker.learned_court(),
        });
    }
}

/// Builds the tracker for a session's cameras: the factor graph with `fg`,
/// the baselines with `baseline` and the graph's ball.
pub fn make_tracker(
    kind: EstimatorKind,
    cams: &[Camera],
    fg: ballrig_estimator::fg::FgConfig,
    baseline: ballrig_estimator::baseline::filter::FilterConfig,
) -> Box<dyn Tracker + Send> {
    use ballrig_estimator::baseline;
    match kind {
        EstimatorKind::Fg => Box::new(ballrig_estimator::fg::FgTracker::new(cams, fg)),
        EstimatorKind::Ekf => Box::new(baseline::ekf(cams, baseline, fg.model.params)),
        EstimatorKind::Aekf => Box::new(baseline::aekf(cams, baseline, fg.model.params)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ballrig_estimator::baseline;
    use ballrig_estimator::physics::HZ;
    use ballrig_estimator::tracker::Outcome;
    use ballrig_timing::clock::Manual;
    use ballrig_timing::time::SessionTime;

    fn cameras() -> Vec<ballrig_estimator::camera::Camera> {
        let f = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/default.mcap");
        crate::session::calibration::read_cameras(&f).unwrap()
    }

    fn delivery(seq: u64, kind: Kind) -> Delivery {
        Delivery {
            seq,
            send: SessionTime(0),
            arrival: SessionTime(0),
            copy: 0,
            kind,
        }
    }

    fn detection(camera: u8, stamp_ns: i64) -> Kind {
        Kind::Detection {
            camera,
            stamp: SessionTime(stamp_ns),
            frame: 7,
            u: 700.0,
            v: 400.0,
        }
    }

    #[test]
    fn the_driver_tells_each_delivery_by_its_fate_and_times_it_by_its_clock() {
        let clock = Arc::new(Manual::default());
        clock.set(5_000_000);
        let labels = [(
            3u32,
            ballrig_estimator::physics::Vec3::new(0.0, 20.0 * HZ, 0.0),
        )];
        let tracker = Box::new(baseline::ekf(
            &cameras(),
            Default::default(),
            Default::default(),
        ));
        let mut d = Driver::new(
            tracker as Box<dyn Tracker + Send>,
            SpinPriors::new(SpinPriorMode::Label, labels.into_iter().collect()),
            clock.clone(),
        )
        .exclude(&[4]);
        let mut events = Vec::new();
        let mut emit = |e: Event| events.push(e);
        d.handle(
            &delivery(
                0,
                Kind::Shot {
                    id: 3,
                    contact: SessionTime(1_000),
                },
            ),
            &mut emit,
        );
        d.handle(&delivery(1, detection(1, 2_000)), &mut emit);
        d.handle(&delivery(1, detection(1, 2_000)), &mut emit);
        d.handle(&delivery(2, detection(4, 3_000)), &mut emit);
        d.finish(&mut emit);
        let fates: Vec<_> = events
            .iter()
            .filter_map(|e| match e {
                Event::Detection(p) => Some((p.delivery.seq, p.fate, p.compute_ns)),
                _ => None,
            })
            .collect();
        // The clock did not move: every compute time is exactly 0, which a
        // read of any other clock would not give.
        assert_eq!(
            fates,
            [
                (1, Fate::Fed(Outcome::Buffered), 0),
                (1, Fate::Duplicate, 0),
                (2, Fate::Excluded, 0)
            ]
        );
        match &events[0] {
            Event::ShotStarted {
                shot: 3,
                prior,
                from_label: true,
                ..
            } => assert_eq!((prior.mean.y, prior.sigma), (20.0 * HZ, 3.0 * HZ)),
            e => panic!("first event {e:?}"),
        }
        assert!(matches!(events.last(), Some(Event::Finished { .. })));
    }
}
