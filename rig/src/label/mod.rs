//! Spin labels by iteration, and the TCN's dataset.
//!
//! As the paper does: the batch smoother runs over the whole shot with an
//! initial spin prior (`none`: zero, 30 Hz); its final spin becomes the
//! next prior's mean (sigma [`LABEL_SIGMA_HZ`]), until the label moves by
//! less than [`CONVERGED_HZ`]. A prior centred on the last answer pulls
//! less and less: the fixed point is where the data alone put the spin.
//! Each shot's label goes with its pose window (the same window the replay
//! builds online, see `ballrig_estimator::tcn::window`).

pub mod dataset;
pub mod npz;

use crate::drive::{EstimatorKind, SpinPriorMode};
use crate::replay::{collect_tracks, ReplayOptions};
use crate::session::{Payload, SessionReader};
use crate::truth::SessionTruth;
use ballrig_estimator::camera::by_id;
use ballrig_estimator::fg::batch::{self, BatchConfig};
use ballrig_estimator::fg::TrackRecord;
use ballrig_estimator::physics::{Vec3, HZ};
use ballrig_estimator::tcn::window::{PoseHistory, PoseSample, Window, WindowError};
use ballrig_estimator::tcn::Layout;
use ballrig_timing::time::SessionTime;
use std::path::Path;

pub const LABEL_SIGMA_HZ: f64 = 3.0;
pub const CONVERGED_HZ: f64 = 0.5;
pub const MAX_ITERATIONS: usize = 10;

/// One labelled shot.
#[derive(Clone, Debug)]
pub struct Labelled {
    pub shot_id: u32,
    pub hitter: String,
    /// Spin label, Hz, world frame.
    pub label_hz: Vec3,
    /// The session's /truth/spin, Hz, where it has one.
    pub truth_hz: Option<Vec3>,
    pub iterations: usize,
    /// Heading of the ball's horizontal velocity just after the hit, rad
    /// (atan2(vy, vx)): the TCN learns the spin in the shot's frame.
    pub heading: f64,
    pub window: Result<Window, WindowError>,
}

/// What labelling one session gave.
pub struct SessionLabels {
    pub shots: Vec<Labelled>,
    /// Shots with no track to label (too few states, no bounce).
    pub unlabelled: Vec<(u32, String)>,
    pub metadata: std::collections::BTreeMap<String, String>,
}

/// Every pose sample of a session, in the tracker's time (s from epoch).
pub fn read_poses(path: &Path, epoch_ns: i64) -> anyhow::Result<Vec<PoseSample>> {
    let mut r = SessionReader::open(path)?;
    let mut out = Vec::new();
    while let Some(rec) = r.next() {
        if let Payload::Pose(p) = rec.payload {
            let Some(layout) = Layout::parse(&p.layout) else {
                continue; // counted by the reader's validation
            };
            let t = SessionTime::of_stamp(p.header.stamp_ns, epoch_ns).secs();
            if let Some(s) = PoseSample::from_keypoints(t, p.track_id, layout, &p.x, &p.y, &p.score)
            {
                out.push(s);
            }
        }
    }
    Ok(out)
}

/// The window before `contact` (s), as the replay would build it online.
pub fn window_at(
    poses: &[PoseSample],
    contact: f64,
    hitter: Option<i32>,
) -> Result<Window, WindowError> {
    let mut h = PoseHistory::new();
    for s in poses
        .iter()
        .filter(|s| s.t <= contact && s.t > contact - 4.0)
    {
        h.push(*s);
    }
    h.window(contact, hitter)
}

/// Iterates the batch smoother's spin on one track; returns (label rad/s,
/// iterations, heading of the first state's velocity).
pub fn iterate_label(
    track: &TrackRecord,
    cams: &[ballrig_estimator::camera::Camera],
    opts: &ReplayOptions,
) -> Option<(Vec3, usize, f64)> {
    let all = by_id(cams);
    let cfg = BatchConfig::default();
    let none = ballrig_estimator::tracker::SpinPrior::none();
    let (mut mean, mut sigma) = (none.mean, none.sigma);
    let (mut nodes, mut spins) = (track.nodes.clone(), track.spins);
    let mut iterations = 0;
    while iterations < MAX_ITERATIONS {
        iterations += 1;
        let b = batch::solve(&nodes, spins, &all, &opts.fg.model, mean, sigma, &cfg).ok()?;
        let w = b.spins[0];
        let moved = (w - mean).norm() / HZ;
        nodes = b.nodes;
        spins = b.spins;
        mean = w;
        sigma = LABEL_SIGMA_HZ * HZ;
        if iterations > 1 && moved < CONVERGED_HZ {
            break;
        }
    }
    let v = nodes[0].v();
    Some((mean, iterations, v.y.atan2(v.x)))
}

/// Labels every shot of a session that has `/shots` events.
pub fn label_session(path: &Path, hitter: Option<i32>) -> anyhow::Result<SessionLabels> {
    let truth = SessionTruth::read(path)?;
    let opts = ReplayOptions {
        estimator: EstimatorKind::Fg,
        spin_prior: SpinPriorMode::None,
        // The grip bounce the committed TCN's labels were made with.
        ..ReplayOptions::with_bounce(path, crate::ball::BounceKind::Grip)
    };
    let (_, tracks, cams) = collect_tracks(&opts)?;
    let poses = read_poses(path, truth.epoch_ns)?;
    let metadata = SessionReader::open(path)?.metadata.clone();
    let mut shots = Vec::new();
    let mut unlabelled = Vec::new();
    for id in &truth.order {
        let s = &truth.shots[id];
        let contact = s.contact.secs();
        let next = truth
            .order
            .iter()
            .map(|i| truth.shots[i].contact.secs())
            .find(|&t| t > contact)
            .unwrap_or(f64::INFINITY);
        // The shot's track: the longest one starting after its contact and
        // before the next shot.
        let track = tracks
            .iter()
            .filter(|t| {
                let t0 = t.nodes.first().map(|n| n.t).unwrap_or(f64::NAN);
                t0 >= contact - 0.01 && t0 < next && t.nodes.len() >= 100
            })
            .max_by_key(|t| t.nodes.len());
        let Some(track) = track else {
            unlabelled.push((*id, "no track of 100 states or more".into()));
            continue;
        };
        let Some((w, iterations, heading)) = iterate_label(track, &cams, &opts) else {
            unlabelled.push((*id, "the batch smoother failed".into()));
            continue;
        };
        shots.push(Labelled {
            shot_id: *id,
            hitter: s.hitter.clone(),
            label_hz: w / HZ,
            truth_hz: s.spin.map(|w| w / HZ),
            iterations,
            heading,
            window: window_at(&poses, contact, hitter),
        });
    }
    Ok(SessionLabels {
        shots,
        unlabelled,
        metadata,
    })
}
