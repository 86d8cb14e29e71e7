//! The truth of a session, read in a first pass: shots, their spin labels
//! and bounces, and when each flight ends. Small (a few records per shot),
//! so it is held in memory while the replay streams the detections.

use crate::session::{Payload, SessionReader};
use ballrig_estimator::physics::Vec3;
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Clone, Debug, Default)]
pub struct ShotTruth {
    pub id: u32,
    /// Contact time, ns (session clock).
    pub contact_ns: i64,
    pub hitter: String,
    pub spin: Option<Vec3>,
    /// First and second bounce (ball centre at contact).
    pub bounces: [Option<Vec3>; 2],
    /// Last /truth/ball stamp of the shot, ns.
    pub end_ns: Option<i64>,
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
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        let mut r = SessionReader::open(path)?;
        let mut t = SessionTruth {
            epoch_ns: i64::MAX,
            ..Default::default()
        };
        while let Some(rec) = r.next() {
            t.epoch_ns = t
                .epoch_ns
                .min(i64::try_from(rec.log_time).unwrap_or(i64::MAX));
            match rec.payload {
                Payload::Shot(s) => {
                    let e = t.shots.entry(s.shot_id).or_default();
                    e.id = s.shot_id;
                    e.contact_ns = s.header.stamp_ns;
                    e.hitter = s.hitter;
                }
                Payload::TruthSpin(s) => {
                    let e = t.shots.entry(s.shot_id).or_default();
                    e.id = s.shot_id;
                    if e.contact_ns == 0 {
                        e.contact_ns = s.header.stamp_ns;
                    }
                    e.spin = Some(Vec3::from(s.spin));
                }
                Payload::TruthBounce(b) => {
                    let e = t.shots.entry(b.shot_id).or_default();
                    if (1..=2).contains(&b.index) {
                        e.bounces[b.index as usize - 1] = Some(Vec3::from(b.position));
                    }
                }
                Payload::TruthBall(b) => {
                    let e = t.shots.entry(b.shot_id).or_default();
                    let due =
                        (b.header.stamp_ns - e.contact_ns) / 20_000_000 >= e.path.len() as i64;
                    if due && e.path.len() < 400 {
                        e.path.push(b.position);
                    }
                    e.end_ns = Some(
                        e.end_ns
                            .map_or(b.header.stamp_ns, |x| x.max(b.header.stamp_ns)),
                    );
                }
                _ => {}
            }
        }
        if t.epoch_ns == i64::MAX {
            t.epoch_ns = 0;
        }
        let mut order: Vec<(i64, u32)> = t.shots.values().map(|s| (s.contact_ns, s.id)).collect();
        order.sort();
        t.order = order.into_iter().map(|(_, id)| id).collect();
        Ok(t)
    }

    /// Whether the session has bounce truth to score against.
    pub fn has_bounces(&self) -> bool {
        self.shots
            .values()
            .any(|s| s.bounces.iter().any(|b| b.is_some()))
    }

    /// Seconds on the replay's time axis.
    pub fn secs(&self, ns: i64) -> f64 {
        (ns - self.epoch_ns) as f64 * 1e-9
    }

    /// The shot whose flight contains time `ns` (contact to last truth).
    pub fn shot_at(&self, ns: i64) -> Option<&ShotTruth> {
        // The last shot with contact <= ns.
        let id = self
            .order
            .iter()
            .rev()
            .find(|id| self.shots[id].contact_ns <= ns)?;
        let s = &self.shots[id];
        match s.end_ns {
            Some(end) if ns > end => None,
            _ => Some(s),
        }
    }
}
