//! Counts a run from its event stream: what became of the detections, per
//! camera; the tracker's resets; what the TCN did; the pose frames.

use crate::drive::{Consumer, Event, Fate};
use crate::results::DetectionCounts;
use ballrig_estimator::tracker::{Outcome, Refusal, ResidualHistogram};

#[derive(Clone, Debug)]
pub struct Tally {
    pub counts: DetectionCounts,
    /// Detections dropped by `--exclude-camera`.
    pub excluded: u64,
    /// Per camera: detections fed to the tracker, and used by it.
    pub per_camera: Vec<(u64, u64)>,
    pub resets: Vec<String>,
    /// Per shot: why the TCN gave no prior (the shot kept `none`).
    pub tcn_failures: Vec<String>,
    /// TCN window and inference time per shot, ns.
    pub tcn_ns: Vec<i64>,
    pub pose_frames: u64,
    /// The tracker's per-camera residuals, once the run finished.
    pub camera_residuals: Vec<ResidualHistogram>,
    /// What the tracker learned of the court, where it learns it.
    pub court: Option<ballrig_estimator::tracker::LearnedCourt>,
}

impl Default for Tally {
    fn default() -> Self {
        Self {
            counts: DetectionCounts::default(),
            excluded: 0,
            per_camera: vec![(0, 0); 256],
            resets: Vec::new(),
            tcn_failures: Vec::new(),
            tcn_ns: Vec::new(),
            pose_frames: 0,
            camera_residuals: Vec::new(),
            court: None,
        }
    }
}

impl Consumer for Tally {
    fn on_event(&mut self, e: &Event) {
        match e {
            Event::Detection(p) => {
                self.counts.received += 1;
                let outcome = match p.fate {
                    Fate::Excluded => {
                        self.excluded += 1;
                        return;
                    }
                    Fate::Duplicate => {
                        self.counts.duplicates += 1;
                        return;
                    }
                    Fate::Fed(o) => o,
                };
                let pc = &mut self.per_camera[p.detection().0 as usize];
                pc.0 += 1;
                if outcome == Outcome::Used {
                    pc.1 += 1;
                }
                let c = &mut self.counts;
                match outcome {
                    Outcome::Used => c.used += 1,
                    Outcome::Buffered => c.buffered += 1,
                    Outcome::Late => c.late += 1,
                    Outcome::Refused(Refusal::Gated) => c.gated += 1,
                    Outcome::Refused(_) => c.rejected += 1,
                }
            }
            Event::TrackReset { t, reason } => self.resets.push(format!("t={t:.3}s: {reason}")),
            Event::PriorSet {
                shot,
                prior,
                compute_ns,
            } => {
                self.tcn_ns.push(*compute_ns);
                if let Err(why) = prior {
                    self.tcn_failures.push(format!("shot {shot}: {why}"));
                }
            }
            Event::PoseFrame { .. } => self.pose_frames += 1,
            Event::Finished {
                camera_residuals,
                court,
            } => {
                self.camera_residuals = camera_residuals.clone();
                self.court = *court;
            }
            Event::ShotStarted { .. } => {}
        }
    }
}
