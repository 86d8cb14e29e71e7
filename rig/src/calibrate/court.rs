//! The court plane from the flights' bounces (two ballistic arcs of rays
//! meeting at the contact) and the levelling it asks for.

use super::geometry;
use super::geometry::{fit_arc_cov, ray, Arc, Ray, Weighed};
use super::plan;
use ballrig_estimator::camera::{by_id, Camera};
use ballrig_estimator::fg::system::Node;
use ballrig_estimator::physics::{acceleration, BallParams, Vec3};
use nalgebra::UnitQuaternion;

/// Bounce points needed to fit and level to the court plane.
pub const MIN_BOUNCES: usize = 5;

/// An arc fitted to the rays of `nodes` within [lo, hi] (s), referred to
/// the middle of that span, with the acceleration (gravity, drag) of the
/// smoothed flight there: over 56 ms the drag of a 20 m/s ball (8 m/s^2)
/// bends the path by a few millimetres, and where the ball meets the court
/// is wanted to the millimetre.
pub(super) fn arc<'a>(
    all: &[Option<Camera>],
    nodes: impl Iterator<Item = &'a Node> + Clone,
    lo: f64,
    hi: f64,
    params: &BallParams,
) -> Option<Arc> {
    let inside = nodes.filter(|n| n.t >= lo && n.t <= hi);
    let rays: Vec<Ray> = inside
        .clone()
        .filter_map(|n| all[n.cam as usize].as_ref().map(|c| ray(c, &n.px, n.t)))
        .collect();
    let t0 = 0.5 * (lo + hi);
    let mid = inside.min_by(|a, b| (a.t - t0).abs().total_cmp(&(b.t - t0).abs()))?;
    let acc = acceleration(&mid.v(), &Vec3::zeros(), params);
    fit_arc_cov(&rays, t0, &acc).map(|(l, v, cov)| Arc { l, v, t0, acc, cov })
}

/// Bounce points from the rays: arcs fitted 4-60 ms before and after each
/// bounce, meeting at the contact. A bounce is a segment change inside a
/// flight, or, where the tracker's ground was wrong and it lost the ball
/// at the bounce, the end of one flight falling and the start of the next
/// rising within 150 ms and a metre of where the first would be.
pub(super) fn bounces(
    cams: &[Camera],
    fl: &[Vec<Node>],
    params: &BallParams,
) -> Vec<(usize, f64, Weighed)> {
    let all = by_id(cams);
    let mut out = Vec::new();
    for (k, f) in fl.iter().enumerate() {
        for w in f.windows(2) {
            if w[1].seg == w[0].seg {
                continue;
            }
            let tb = 0.5 * (w[0].t + w[1].t);
            let (Some(a), Some(b)) = (
                arc(
                    &all,
                    f.iter().filter(|n| n.seg == w[0].seg),
                    tb - 0.06,
                    tb - 0.004,
                    params,
                ),
                arc(
                    &all,
                    f.iter().filter(|n| n.seg == w[1].seg),
                    tb + 0.004,
                    tb + 0.06,
                    params,
                ),
            ) else {
                continue;
            };
            if let Some(p) = geometry::contact(&a, &b) {
                out.push((k, tb, p));
            }
        }
    }
    for (k, pair) in fl.windows(2).enumerate() {
        let (a, b) = (pair[0].last(), pair[1].first());
        let (Some(a), Some(b)) = (a, b) else {
            continue;
        };
        // Where the first flight, carried on horizontally, would be.
        let gap = b.t - a.t;
        let near = ((a.l() + a.v() * gap).xy() - b.l().xy()).norm() < 1.0;
        if !(gap > 0.0 && gap < 0.15 && a.v().z < 0.0 && b.v().z > 0.0 && near) {
            continue;
        }
        let tb = 0.5 * (a.t + b.t);
        let (Some(pa), Some(pb)) = (
            arc(&all, pair[0].iter(), a.t - 0.06, a.t, params),
            arc(&all, pair[1].iter(), b.t, b.t + 0.06, params),
        ) else {
            continue;
        };
        if let Some(p) = geometry::contact(&pa, &pb) {
            out.push((k, tb, p));
        }
    }
    out.sort_by(|x, y| x.1.total_cmp(&y.1));
    out
}

/// The court plane from the bounces of these flights, and the levelling
/// it asks for.
pub(super) struct Court {
    pub(super) bounces: Vec<(usize, f64, Weighed)>,
    pub(super) fitted: Option<geometry::PlaneFit>,
    pub(super) outliers: usize,
    /// The fitted tilt, in standard errors from level.
    pub(super) tilt_sigmas: Option<f64>,
    /// What the world is levelled to: the fitted plane, or, where its tilt
    /// is within `plan::TILT_SIGMAS` of level, the level plane through the
    /// kept bounces.
    pub(super) target: Option<(f64, f64, f64, f64)>,
}

impl Court {
    pub(super) fn find(cams: &[Camera], fl: &[Vec<Node>], params: &BallParams) -> Self {
        let bounces = bounces(cams, fl, params);
        let pts: Vec<Weighed> = bounces.iter().map(|b| b.2).collect();
        // Fewer than five bounces fit any plane too well to be trusted; a
        // bounce more than max(3 sigma, 2 cm) off the others' plane is
        // left out. Each bounce weighs by its height's variance (from its
        // two arcs): a deep bounce seen only from the far wall is known to
        // centimetres, one near the cameras to millimetres.
        let robust = geometry::fit_plane_robust(&pts, 0.5, 0.02, MIN_BOUNCES);
        let (mut tilt_sigmas, mut target) = (None, None);
        if let Some((fit, keep)) = &robust {
            let kept: Vec<Weighed> = pts
                .iter()
                .zip(keep)
                .filter(|(_, k)| **k)
                .map(|(p, _)| *p)
                .collect();
            let sig = geometry::slope_sigmas(&kept, fit.0, fit.1);
            tilt_sigmas = sig;
            target = if sig.is_some_and(|s| s > plan::TILT_SIGMAS) {
                Some(fit.0)
            } else {
                geometry::level_plane(&kept)
            };
        }
        Court {
            fitted: robust.as_ref().map(|r| r.0),
            outliers: robust
                .as_ref()
                .map_or(0, |r| r.1.iter().filter(|k| !**k).count()),
            bounces,
            tilt_sigmas,
            target,
        }
    }

    pub(super) fn plane(&self) -> Option<(f64, f64, f64, f64)> {
        self.target
    }

    /// Whether levelling turns the world (and not only moves its height).
    pub(super) fn turns(&self) -> bool {
        self.tilt_sigmas.is_some_and(|s| s > plan::TILT_SIGMAS)
    }
}

/// The levelled world: the court plane (a, b, c of z = a x + b y + c, the
/// contact plane of the bounces) made z = 0, as a rotation and an origin.
pub(super) fn level(plane: (f64, f64, f64, f64), radius: f64) -> (UnitQuaternion<f64>, Vec3) {
    let (a, b, c, _) = plane;
    let n = Vec3::new(-a, -b, 1.0).normalize();
    let q =
        UnitQuaternion::rotation_between(&n, &Vec3::z()).unwrap_or_else(UnitQuaternion::identity);
    // The court lies R below the contact plane, along its normal.
    let o = Vec3::new(0.0, 0.0, c) - n * radius;
    (q, o)
}
