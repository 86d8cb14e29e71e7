//! The tracker side of a replay: takes deliveries in arrival order, drops
//! network duplicates, feeds the tracker, and scores what it states.
//! `ballrig serve` runs the same engine on datagrams.

use super::schedule::{Delivery, Kind};
use crate::results::DetectionCounts;
use crate::scoring::{ShotScore, ShotStages, Stated};
use crate::truth::SessionTruth;
use ballrig_estimator::physics::{Vec3, HZ};
use ballrig_estimator::tcn::{PoseHistory, SpinTcn};
use ballrig_estimator::tracker::{Detection, Estimate, Outcome, Refusal, SpinPrior, Tracker};
use std::sync::Arc;

/// How long after the contact the TCN waits for the pose window to
/// complete (the pose frame after the contact) before it runs on what it
/// has, s.
const POSE_WAIT_S: f64 = 0.1;

/// Where the spin prior of each shot comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SpinPriorMode {
    /// The TCN on the hitter's pose.
    Tcn,
    /// Zero mean, 30 Hz.
    None,
    /// The session's /truth/spin, 3 Hz.
    Label,
}

impl SpinPriorMode {
    pub fn name(self) -> &'static str {
        match self {
            SpinPriorMode::Tcn => "tcn",
            SpinPriorMode::None => "none",
            SpinPriorMode::Label => "label",
        }
    }
}

/// Remembers recent frames per camera to drop duplicated datagrams.
struct Dedup {
    recent: Vec<[u64; 8]>,
    next: Vec<usize>,
}

impl Dedup {
    fn new() -> Self {
        Self {
            recent: vec![[u64::MAX; 8]; 256],
            next: vec![0; 256],
        }
    }
    /// A datagram seen before: same camera, frame, stamp and pixel (a frame
    /// may carry several candidates, which are not duplicates).
    fn seen(&mut self, camera: u8, frame: u32, stamp_ns: i64, u: f64, v: f64) -> bool {
        let key = ((frame as u64) << 32)
            ^ (stamp_ns as u64).rotate_left(17)
            ^ u.to_bits()
            ^ v.to_bits().rotate_left(29);
        let c = camera as usize;
        if self.recent[c].contains(&key) {
            return true;
        }
        self.recent[c][self.next[c]] = key;
        self.next[c] = (self.next[c] + 1) % 8;
        false
    }
}

pub struct Engine {
    pub tracker: Box<dyn Tracker + Send>,
    truth: SessionTruth,
    spin_mode: SpinPriorMode,
    pub label_sigma_hz: f64,
    pub none_sigma_hz: f64,
    pub counts: DetectionCounts,
    dedup: Dedup,
    /// Per shot, what the tracker stated after each of its detections.
    open: std::collections::BTreeMap<u32, ShotScore>,
    pub scores: Vec<ShotStages>,
    pub spin_errors_hz: Vec<f64>,
    pub resets: Vec<String>,
    excluded_cams: [bool; 256],
    pub excluded: u64,
    /// Per camera: detections received and used by the tracker.
    pub per_camera: Vec<(u64, u64)>,
    /// Recent pose frames, for the TCN's windows.
    pose: PoseHistory,
    tcn: Option<Arc<SpinTcn>>,
    /// The shot (id, contact s) whose TCN prior is still to come.
    pending_tcn: Option<(u32, f64)>,
    /// The hitter's AlphaPose track id, if known.
    pub hitter_track: Option<i32>,
    /// Per shot: why the TCN gave no prior (the shot kept `none`).
    pub tcn_failures: Vec<String>,
    /// TCN window and inference time per shot, ns.
    pub tcn_ns: Vec<i64>,
    pub pose_frames: u64,
}

/// What one delivery produced.
pub struct Processed {
    pub outcome: Option<Outcome>,
    pub estimate: Option<Estimate>,
}

impl Engine {
    pub fn new(
        tracker: Box<dyn Tracker + Send>,
        truth: SessionTruth,
        spin_mode: SpinPriorMode,
    ) -> Self {
        Self {
            tracker,
            truth,
            spin_mode,
            label_sigma_hz: 3.0,
            none_sigma_hz: 30.0,
            counts: DetectionCounts::default(),
            dedup: Dedup::new(),
            open: std::collections::BTreeMap::new(),
            scores: Vec::new(),
            spin_errors_hz: Vec::new(),
            resets: Vec::new(),
            excluded_cams: [false; 256],
            excluded: 0,
            per_camera: vec![(0, 0); 256],
            pose: PoseHistory::new(),
            tcn: None,
            pending_tcn: None,
            hitter_track: None,
            tcn_failures: Vec::new(),
            tcn_ns: Vec::new(),
            pose_frames: 0,
        }
    }

    /// The network for `--spin-prior tcn`.
    pub fn with_tcn(mut self, tcn: Arc<SpinTcn>) -> Self {
        self.tcn = Some(tcn);
        self
    }

    /// Runs the TCN for the pending shot once its window is complete (a
    /// pose frame after the contact has arrived) and a track gives the
    /// ball's heading, or once the wait is over.
    fn run_tcn_if_due(&mut self, now: f64) {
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
        let t0 = std::time::Instant::now();
        let prior = self
            .pose
            .window(contact, self.hitter_track)
            .map_err(|e| e.to_string())
            .and_then(|w| tcn.prior(&w, heading).map_err(|e| e.to_string()));
        self.tcn_ns.push(t0.elapsed().as_nanos() as i64);
        let truth = self.truth.shots.get(&shot).and_then(|s| s.spin);
        let used = match prior {
            Ok(p) => {
                self.tracker.update_spin_prior(p);
                p.mean
            }
            Err(why) => {
                self.tcn_failures.push(format!("shot {shot}: {why}"));
                Vec3::zeros()
            }
        };
        if let Some(w) = truth {
            self.spin_errors_hz.push((used - w).norm() / HZ);
        }
    }

    /// Drops these cameras' detections before the tracker (counted).
    pub fn exclude(&mut self, cams: &[u8]) {
        for &c in cams {
            self.excluded_cams[c as usize] = true;
        }
    }

    pub fn truth(&self) -> &SessionTruth {
        &self.truth
    }

    fn prior_for(&mut self, shot: u32) -> SpinPrior {
        let truth = self.truth.shots.get(&shot).and_then(|s| s.spin);
        let prior = match self.spin_mode {
            SpinPriorMode::Label => match truth {
                Some(w) => SpinPrior {
                    mean: w,
                    sigma: self.label_sigma_hz * HZ,
                },
                None => SpinPrior {
                    mean: Vec3::zeros(),
                    sigma: self.none_sigma_hz * HZ,
                },
            },
            // The TCN's prior replaces this once the pose window is in.
            SpinPriorMode::None | SpinPriorMode::Tcn => SpinPrior {
                mean: Vec3::zeros(),
                sigma: self.none_sigma_hz * HZ,
            },
        };
        if self.spin_mode == SpinPriorMode::Label {
            if let Some(w) = truth {
                self.spin_errors_hz.push((prior.mean - w).norm() / HZ);
            }
        }
        prior
    }

    /// The tracker's deferred work ([`Tracker::idle`]), for after the
    /// statement of the last detection has gone out.
    pub fn idle(&mut self) {
        self.tracker.idle();
    }

    /// Handles one delivery.
    pub fn handle(&mut self, d: &Delivery) -> Processed {
        match d.kind {
            Kind::Shot { id, contact_ns } => {
                let prior = self.prior_for(id);
                let contact = contact_ns as f64 * 1e-9;
                self.tracker.start_shot(contact, prior);
                if self.spin_mode == SpinPriorMode::Tcn {
                    self.pending_tcn = Some((id, contact));
                }
                Processed {
                    outcome: None,
                    estimate: None,
                }
            }
            Kind::Pose { sample, .. } => {
                self.pose_frames += 1;
                self.pose.push(sample);
                Processed {
                    outcome: None,
                    estimate: None,
                }
            }
            Kind::Detection {
                camera,
                stamp_ns,
                frame,
                u,
                v,
            } => {
                self.counts.received += 1;
                if self.excluded_cams[camera as usize] {
                    self.excluded += 1;
                    return Processed {
                        outcome: None,
                        estimate: None,
                    };
                }
                if self.dedup.seen(camera, frame, stamp_ns, u, v) {
                    self.counts.duplicates += 1;
                    return Processed {
                        outcome: None,
                        estimate: None,
                    };
                }
                let det = Detection {
                    camera,
                    t: stamp_ns as f64 * 1e-9,
                    px: [u, v],
                };
                // The TCN's time counts in this detection's latency.
                self.run_tcn_if_due(det.t);
                let outcome = self.tracker.feed(&det);
                let pc = &mut self.per_camera[camera as usize];
                pc.0 += 1;
                if outcome == Outcome::Used {
                    pc.1 += 1;
                }
                match outcome {
                    Outcome::Used => self.counts.used += 1,
                    Outcome::Buffered => self.counts.buffered += 1,
                    Outcome::Late => self.counts.late += 1,
                    Outcome::Refused(Refusal::Gated) => self.counts.gated += 1,
                    Outcome::Refused(_) => self.counts.rejected += 1,
                }
                if let Some(reason) = self.tracker.take_reset_reason() {
                    self.resets.push(format!("t={:.3}s: {reason}", det.t));
                }
                let estimate = self.tracker.estimate();
                self.score(stamp_ns, &estimate);
                Processed {
                    outcome: Some(outcome),
                    estimate,
                }
            }
        }
    }

    fn score(&mut self, stamp_ns: i64, est: &Option<Estimate>) {
        let abs = stamp_ns + self.truth.epoch_ns;
        let Some((id, bounces)) = self.truth.shot_at(abs).map(|s| (s.id, s.bounces)) else {
            return;
        };
        let want_path = self.scores.len() + self.open.len() < 6;
        let st = Stated {
            first: est.and_then(|e| e.first.map(|l| l.p)),
            second: est.and_then(|e| e.second.map(|l| l.p)),
        };
        if !self.open.contains_key(&id) {
            // A shot two before this one gets no more detections: close it.
            while let Some((&old, _)) = self.open.first_key_value() {
                if old + 1 >= id {
                    break;
                }
                let s = self.open.remove(&old).expect("present");
                self.scores.push(s.close(self.scores.len() < 4));
            }
        }
        let score = self.open.entry(id).or_insert_with(|| ShotScore {
            errs: Vec::with_capacity(2048),
            pos: Vec::with_capacity(2048),
            truth: bounces,
            id,
            track: Vec::new(),
            true_path: Vec::new(),
        });
        if want_path && score.true_path.is_empty() {
            if let Some(t) = self.truth.shots.get(&id) {
                score.true_path = t.path.clone();
            }
        }
        if want_path {
            score.push_position(est.map(|e| e.state.p));
        }
        score.push(&st);
    }

    /// Ends the replay: the shots' scores, in shot order.
    pub fn finish(&mut self) {
        let open = std::mem::take(&mut self.open);
        for s in open.into_values() {
            let series = self.scores.len() < 4;
            self.scores.push(s.close(series));
        }
    }

    pub fn spin_prior_rmse_hz(&self) -> Option<f64> {
        if self.spin_errors_hz.is_empty() {
            return None;
        }
        let n = self.spin_errors_hz.len() as f64;
        Some((self.spin_errors_hz.iter().map(|e| e * e).sum::<f64>() / n).sqrt())
    }
}
