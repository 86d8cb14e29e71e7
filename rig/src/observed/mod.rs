//! Observed truth: each bounce's position and time from a session's
//! detections alone, for recordings that carry no truth of their own.
//!
//! The detections are triangulated where two or more cameras see the ball
//! (the cameras are unsynchronised: each other camera's ray is
//! interpolated between its two frames around the detection), the points
//! cut into shots (the session's `/shots`, or gaps in the points), and the
//! bounces found where the arcs either side of each low point meet
//! (`arcs`). It uses the calibration and nothing of the trackers: its own
//! projection (`rays`), no ball model, no smoother. A bounce it cannot fix
//! is unscored with the reason, never filled in from elsewhere.

pub mod arcs;
pub mod rays;

use crate::session::{Payload, SessionReader};
use crate::truth::{SessionTruth, ShotTruth};
use ballrig_estimator::camera::Camera;
use ballrig_timing::time::SessionTime;
use rays::View;
use std::collections::BTreeMap;

/// A landing left unscored, with why (results-format.md `unscored`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Unscored {
    pub shot: u32,
    /// 1 or 2.
    pub landing: u8,
    pub why: String,
}

/// How the detections are triangulated.
#[derive(Clone, Copy, Debug)]
pub struct RayConfig {
    /// Another camera's frames around a detection at most this far apart
    /// (a camera at 120 Hz: 8.3 ms; a frame or two missed), ns.
    pub max_bracket_ns: i64,
    /// A point is kept when it reprojects within this of every detection
    /// that made it, px.
    pub max_reprojection_px: f64,
    /// Points this far apart in time start a new shot when the session has
    /// no `/shots`, s.
    pub shot_gap_s: f64,
    /// A shot with fewer points than this is not a flight.
    pub min_shot_points: usize,
}

impl Default for RayConfig {
    fn default() -> Self {
        RayConfig {
            max_bracket_ns: 20_000_000,
            max_reprojection_px: 8.0,
            shot_gap_s: 0.3,
            min_shot_points: 60,
        }
    }
}

/// What the observation gives: the truth and the landings it could not fix.
#[derive(Clone, Debug, Default)]
pub struct Observed {
    pub truth: SessionTruth,
    pub unscored: Vec<Unscored>,
}

/// A camera's detections: stamp on the session's axis, ns, and the
/// undistorted normalised coordinates.
type Seen = Vec<(i64, f64, f64)>;

/// Observes the session `r` reads (from its start), with the cameras of
/// its head, against the shots of `base` (the session's own `/shots`, if
/// any) and a court at height `court_z`.
pub fn observe(
    r: &mut SessionReader,
    cameras: &[Camera],
    base: &SessionTruth,
    court_z: f64,
) -> Observed {
    let views: BTreeMap<u8, View> = cameras.iter().map(|c| (c.id, View::of(c))).collect();
    let mut seen: BTreeMap<u8, Seen> = BTreeMap::new();
    while let Some(rec) = r.next() {
        if let Payload::Detection { camera, det } = rec.payload {
            let Some(view) = views.get(&camera) else {
                continue;
            };
            if let Some((x, y)) = view.normalised(det.u, det.v) {
                let t = SessionTime::of_stamp(det.header.stamp_ns, base.epoch_ns).ns();
                seen.entry(camera).or_default().push((t, x, y));
            }
        }
    }
    for s in seen.values_mut() {
        s.sort_by_key(|d| d.0);
    }
    let points = triangulate(&views, &seen, &RayConfig::default());
    let mut rays: Vec<arcs::Ray> = seen
        .iter()
        .flat_map(|(c, dets)| {
            let v = &views[c];
            dets.iter().map(move |&(t, x, y)| arcs::Ray {
                t: ballrig_timing::time::secs(t),
                c: v.centre(),
                d: v.direction(x, y),
            })
        })
        .collect();
    rays.sort_by(|a, b| a.t.total_cmp(&b.t));
    shots(
        &points,
        &rays,
        base,
        court_z,
        &RayConfig::default(),
        &arcs::ArcConfig::default(),
    )
}

/// A point per detection that another camera brackets in time.
fn triangulate(
    views: &BTreeMap<u8, View>,
    seen: &BTreeMap<u8, Seen>,
    cfg: &RayConfig,
) -> Vec<arcs::Point> {
    let mut out = Vec::new();
    for (a, dets) in seen {
        let va = &views[a];
        for &(t, x, y) in dets {
            let mut used: Vec<(&View, f64, f64)> = vec![(va, x, y)];
            for (b, other) in seen.iter().filter(|(b, _)| *b != a) {
                let k = other.partition_point(|d| d.0 <= t);
                if k == 0 || k == other.len() {
                    continue;
                }
                let (d0, d1) = (other[k - 1], other[k]);
                if d1.0 - d0.0 > cfg.max_bracket_ns || d1.0 == d0.0 {
                    continue;
                }
                let w = (t - d0.0) as f64 / (d1.0 - d0.0) as f64;
                used.push((
                    &views[b],
                    d0.1 + w * (d1.1 - d0.1),
                    d0.2 + w * (d1.2 - d0.2),
                ));
            }
            if used.len() < 2 {
                continue;
            }
            let rays: Vec<_> = used
                .iter()
                .map(|(v, x, y)| (v.centre(), v.direction(*x, *y)))
                .collect();
            let Some(p) = rays::nearest_point(&rays) else {
                continue;
            };
            // Reprojection in normalised coordinates, scaled to pixels by
            // a typical focal length of the view (its own would need the
            // distorted pixel, which interpolation does not give).
            let close = used.iter().all(|(v, x, y)| {
                let d = v.direction(*x, *y);
                let q = p - v.centre();
                let along = q.dot(&d);
                along > 0.0 && (q - d * along).norm() / along * 1200.0 <= cfg.max_reprojection_px
            });
            if close {
                out.push((ballrig_timing::time::secs(t), p));
            }
        }
    }
    out.sort_by(|a, b| a.0.total_cmp(&b.0));
    out
}

/// Cuts the points into shots and finds each shot's first two bounces.
fn shots(
    points: &[arcs::Point],
    rays: &[arcs::Ray],
    base: &SessionTruth,
    court_z: f64,
    cfg: &RayConfig,
    arc: &arcs::ArcConfig,
) -> Observed {
    // (shot id, contact, points)
    let mut cut: Vec<(u32, f64, Vec<arcs::Point>)> = Vec::new();
    if base.order.is_empty() {
        for p in points {
            match cut.last_mut() {
                Some(last) if p.0 - last.2[last.2.len() - 1].0 <= cfg.shot_gap_s => last.2.push(*p),
                _ => cut.push((cut.len() as u32, p.0, vec![*p])),
            }
        }
        cut.retain(|c| c.2.len() >= cfg.min_shot_points);
        for (k, c) in cut.iter_mut().enumerate() {
            c.0 = k as u32;
        }
    } else {
        let starts: Vec<(f64, u32)> = base
            .order
            .iter()
            .map(|id| (base.shots[id].contact.secs(), *id))
            .collect();
        cut = starts.iter().map(|&(t, id)| (id, t, Vec::new())).collect();
        for p in points {
            let k = starts.partition_point(|s| s.0 <= p.0);
            if k > 0 {
                cut[k - 1].2.push(*p);
            }
        }
    }
    let mut o = Observed {
        truth: SessionTruth {
            epoch_ns: base.epoch_ns,
            ..Default::default()
        },
        ..Default::default()
    };
    for (id, contact, track) in cut {
        let mut shot = ShotTruth {
            id,
            contact: SessionTime::from_secs(contact),
            hitter: base
                .shots
                .get(&id)
                .map_or("observed".into(), |s| s.hitter.clone()),
            spin: base.shots.get(&id).and_then(|s| s.spin),
            ..Default::default()
        };
        o.unscored
            .extend(flight(&mut shot, &track, Some(rays), arc, court_z));
        o.truth.order.push(id);
        o.truth.shots.insert(id, shot);
    }
    o
}

/// Fills `shot`'s bounces, their times, its end and its path from the
/// track of one flight (`arcs::bounces` with `rays`, or through the points
/// alone); the landings it could not fix, with why.
pub fn flight(
    shot: &mut ShotTruth,
    track: &[arcs::Point],
    rays: Option<&[arcs::Ray]>,
    arc: &arcs::ArcConfig,
    court_z: f64,
) -> Vec<Unscored> {
    let found = arcs::bounces(track, rays, arc, court_z);
    // The flight scored ends where the ball comes down a third time (what
    // follows is another flight for a tracker), or where it is lost.
    let end = found
        .get(2)
        .map_or(track.last().map(|p| p.0), |f| Some(f.t()));
    shot.end = end.map(SessionTime::from_secs);
    let mut unscored = Vec::new();
    for landing in 0..2 {
        match found.get(landing) {
            Some(arcs::Found::Bounce(b)) => {
                shot.bounces[landing] = Some(b.position);
                shot.bounce_at[landing] = Some(SessionTime::from_secs(b.t));
            }
            Some(arcs::Found::NotSeen { t, why }) => unscored.push(Unscored {
                shot: shot.id,
                landing: landing as u8 + 1,
                why: format!("the low point at {t:.3} s: {why}"),
            }),
            None => unscored.push(Unscored {
                shot: shot.id,
                landing: landing as u8 + 1,
                why: format!(
                    "no {} bounce among the shot's {} points ({} low point{} near the court)",
                    ["first", "second"][landing],
                    track.len(),
                    found.len(),
                    if found.len() == 1 { "" } else { "s" }
                ),
            }),
        }
    }
    let mut next = shot.contact.secs();
    for (t, p) in track {
        if *t >= next && shot.path.len() < 400 {
            shot.path.push([p.x, p.y, p.z]);
            next = t + 0.02;
        }
    }
    unscored
}
