//! The truth of a session, read in a first pass: shots, their spin labels
//! and bounces, and when each flight ends. Small (a few records per shot),
//! so it is held in memory while the replay streams the detections.

use crate::session::{Payload, SessionReader};
use ballrig_estimator::physics::Vec3;
use ballrig_timing::time::SessionTime;
use std::collections::BTreeMap;
use std::path::Path;

/// The metadata key naming where a session's own `/truth` comes from:
/// `reference` for a trajectory from other code (an import's published
/// triangulation); absent for a simulator's.
pub const TRUTH_SOURCE_KEY: &str = "truth_source";

/// The metadata key holding, as JSON, the landings a reference's import
/// could not fix (read back into a replay's `unscored`).
pub const UNSCORED_KEY: &str = "reference_unscored";

#[derive(Clone, Debug, Default)]
pub struct ShotTruth {
    pub id: u32,
    /// Contact time.
    pub contact: SessionTime,
    pub hitter: String,
    pub spin: Option<Vec3>,
    /// First and second bounce (ball centre at contact).
    pub bounces: [Option<Vec3>; 2],
    /// When each bounce happened (the horizons before it are scored).
    pub bounce_at: [Option<SessionTime>; 2],
    /// Last /truth/ball stamp of the shot.
    pub end: Option<SessionTime>,
    /// The true path, one point per 20 ms (for the report's side view).
    pub path: Vec<[f64; 3]>,
}

#[derive(Clone, Debug, Default)]
pub struct SessionTruth {
    pub shots: BTreeMap<u32, ShotTruth>,
    /// Shot ids in contact order.
    pub order: Vec<u32>,
    /// The session's time origin, ns: its first log time.
    pub epoch_ns: i64,
}

impl SessionTruth {
    pub fn read(path: &Path) -> Result<Self, crate::session::reader::OpenError> {
        let mut r = SessionReader::open(path)?;
        Ok(Self::collect(&mut r, |_| {}))
    }

    /// Reads `r` to its end; `at_first_detection` sees the reader once the
    /// first detection is read (the calibration is in by then).
    pub fn collect(
        r: &mut SessionReader,
        mut at_first_detection: impl FnMut(&SessionReader),
    ) -> Self {
        let mut t = SessionTruth {
            epoch_ns: i64::MAX,
            ..Default::default()
        };
        let mut first = true;
        // Stamps as recorded until the epoch (the first log time) is known.
        let mut contact: BTreeMap<u32, i64> = BTreeMap::new();
        let mut end: BTreeMap<u32, i64> = BTreeMap::new();
        let mut bounce_at: BTreeMap<(u32, usize), i64> = BTreeMap::new();
        while let Some(rec) = r.next() {
            if first && matches!(rec.payload, Payload::Detection { .. }) {
                first = false;
                at_first_detection(r);
            }
            t.epoch_ns = t
                .epoch_ns
                .min(i64::try_from(rec.log_time).unwrap_or(i64::MAX));
            match rec.payload {
                Payload::Shot(s) => {
                    let e = t.shots.entry(s.shot_id).or_default();
                    e.id = s.shot_id;
                    contact.insert(s.shot_id, s.header.stamp_ns);
                    e.hitter = s.hitter;
                }
                Payload::TruthSpin(s) => {
                    let e = t.shots.entry(s.shot_id).or_default();
                    e.id = s.shot_id;
                    contact.entry(s.shot_id).or_insert(s.header.stamp_ns);
                    e.spin = Some(Vec3::from(s.spin));
                }
                Payload::TruthBounce(b) => {
                    let e = t.shots.entry(b.shot_id).or_default();
                    if (1..=2).contains(&b.index) {
                        e.bounces[b.index as usize - 1] = Some(Vec3::from(b.position));
                        bounce_at.insert((b.shot_id, b.index as usize - 1), b.header.stamp_ns);
                    }
                }
                Payload::TruthBall(b) => {
                    let e = t.shots.entry(b.shot_id).or_default();
                    let c = contact.get(&b.shot_id).copied().unwrap_or(0);
                    let due = (b.header.stamp_ns - c) / 20_000_000 >= e.path.len() as i64;
                    if due && e.path.len() < 400 {
                        e.path.push(b.position);
                    }
                    let last = end.entry(b.shot_id).or_insert(b.header.stamp_ns);
                    *last = (*last).max(b.header.stamp_ns);
                }
                _ => {}
            }
        }
        if t.epoch_ns == i64::MAX {
            t.epoch_ns = 0;
        }
        for (id, s) in t.shots.iter_mut() {
            let at = |ns: i64| SessionTime::of_stamp(ns, t.epoch_ns);
            s.contact = at(contact.get(id).copied().unwrap_or(0));
            s.end = end.get(id).map(|&ns| at(ns));
            for (k, t) in s.bounce_at.iter_mut().enumerate() {
                *t = bounce_at.get(&(*id, k)).map(|&ns| at(ns));
            }
        }
        let mut order: Vec<(SessionTime, u32)> =
            t.shots.values().map(|s| (s.contact, s.id)).collect();
        order.sort();
        t.order = order.into_iter().map(|(_, id)| id).collect();
        t
    }

    /// Whether the session has bounce truth to score against.
    pub fn has_bounces(&self) -> bool {
        self.shots
            .values()
            .any(|s| s.bounces.iter().any(|b| b.is_some()))
    }

    /// The shot whose flight contains time `t` (contact to last truth).
    pub fn shot_at(&self, t: SessionTime) -> Option<&ShotTruth> {
        // The last shot with contact <= t.
        let id = self
            .order
            .iter()
            .rev()
            .find(|id| self.shots[id].contact <= t)?;
        let s = &self.shots[id];
        match s.end {
            Some(end) if t > end => None,
            _ => Some(s),
        }
    }
}
