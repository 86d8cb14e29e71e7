//! Bounces from a track of 3D points alone: each arc next to a low point of
//! the track fitted by a quadratic in time per axis (gravity and drag over
//! a tenth of a second are well inside a quadratic), the contact where the
//! arc before and the arc after meet. No ball model: no drag, spin or
//! bounce law, so what it finds can grade trackers that carry one.

use nalgebra::{Matrix3, Vector3};
use std::ops::AddAssign;

/// A point of a track: time, s, and position, m.
pub type Point = (f64, Vector3<f64>);

/// How the bounces are looked for (the defaults are set from what a ball
/// does, not fitted to any recording: contact lasts ~5 ms, an arc is
/// usable for ~0.12 s either side).
#[derive(Clone, Copy, Debug)]
pub struct ArcConfig {
    /// Time each side of the low point fitted, s.
    pub span_s: f64,
    /// Time each side of the low point left out (contact, squash), s.
    pub gap_s: f64,
    /// Detections an arc needs, after outliers are removed (two cameras
    /// at ~120 Hz give ~30 in a tenth of a second).
    pub min_points: usize,
    /// A low point is a bounce only this close to the court, m.
    pub max_height_m: f64,
    /// ... and with the track this much higher either side within `span_s`.
    pub min_rise_m: f64,
    /// Beyond this, the two arcs' contact points disagree: not seen well.
    pub max_disagreement_m: f64,
}

impl Default for ArcConfig {
    fn default() -> Self {
        ArcConfig {
            span_s: 0.12,
            gap_s: 0.008,
            min_points: 12,
            max_height_m: 0.3,
            min_rise_m: 0.05,
            max_disagreement_m: 0.08,
        }
    }
}

/// A bounce found: contact time and position, and how well it was seen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bounce {
    pub t: f64,
    pub position: Vector3<f64>,
    /// Horizontal distance between the contact points of the arc before
    /// and the arc after, m: the bounce's uncertainty, measured.
    pub disagreement_m: f64,
    /// Detections fitted before and after.
    pub points: (usize, usize),
}

/// What was found near one low point of a track.
#[derive(Clone, Debug, PartialEq)]
pub enum Found {
    Bounce(Bounce),
    /// A low point whose arcs could not fix a bounce, with why.
    NotSeen {
        t: f64,
        why: String,
    },
}

impl Found {
    /// When: the contact, or the low point not fixed.
    pub fn t(&self) -> f64 {
        match self {
            Found::Bounce(b) => b.t,
            Found::NotSeen { t, .. } => *t,
        }
    }
}

/// A quadratic per axis in (t - t0).
#[derive(Clone, Copy, Debug)]
struct Arc {
    t0: f64,
    c: [Vector3<f64>; 3],
    rms: f64,
}

/// A detection's ray: time, s, camera centre and unit direction.
#[derive(Clone, Copy, Debug)]
pub struct Ray {
    pub t: f64,
    pub c: Vector3<f64>,
    pub d: Vector3<f64>,
}

impl Arc {
    fn at(&self, t: f64) -> Vector3<f64> {
        let s = t - self.t0;
        self.c[0] + self.c[1] * s + self.c[2] * s * s
    }

    /// The angle, rad, between a ray and the arc's point at its time.
    fn angle(&self, r: &Ray) -> f64 {
        let q = self.at(r.t) - r.c;
        let along = q.dot(&r.d).max(1e-9);
        (q - r.d * along).norm() / along
    }

    /// The arc through points (a first guess, from the rough track).
    fn through_points(points: &[Point], t0: f64) -> Option<Arc> {
        let mut a = Matrix3::zeros();
        let mut b = [Vector3::zeros(); 3];
        for (t, p) in points {
            let s = t - t0;
            let basis = Vector3::new(1.0, s, s * s);
            a += basis * basis.transpose();
            for (axis, row) in b.iter_mut().enumerate() {
                *row += basis * p[axis];
            }
        }
        let lu = a.lu();
        let mut c = [Vector3::zeros(); 3];
        for (axis, row) in b.iter().enumerate() {
            let k = lu.solve(row)?;
            for (j, cj) in c.iter_mut().enumerate() {
                cj[axis] = k[j];
            }
        }
        Some(Arc { t0, c, rms: 0.0 })
    }

    /// The arc through points again without those more than max(3 rms,
    /// 2 cm) off the first guess.
    fn refit_points(points: &[Point], guess: Arc, min_points: usize) -> Option<(Arc, usize)> {
        let off = |a: &Arc, (t, p): &Point| (a.at(*t) - p).norm();
        let rms = (points.iter().map(|q| off(&guess, q).powi(2)).sum::<f64>()
            / points.len().max(1) as f64)
            .sqrt();
        let kept: Vec<Point> = points
            .iter()
            .filter(|q| off(&guess, q) <= (3.0 * rms).max(0.02))
            .copied()
            .collect();
        if kept.len() < min_points {
            return None;
        }
        Some((Arc::through_points(&kept, guess.t0)?, kept.len()))
    }

    /// The arc through the rays (each detection at its own time, so
    /// unsynchronised cameras need no interpolation): least squares on
    /// each ray's distance from the arc's point, weighted by 1 / range^2
    /// (the angle: what a pixel's error is), starting from `guess` (the
    /// rough track's arc) and keeping, each of three rounds, the rays
    /// within max(3 rms, 10 px at f = 1200) of the arc before (a false
    /// detection's ray, metres off, would otherwise pull it anywhere).
    fn fit(rays: &[&Ray], guess: Arc, min_rays: usize) -> Option<(Arc, usize)> {
        type M9 = nalgebra::SMatrix<f64, 9, 9>;
        type V9 = nalgebra::SVector<f64, 9>;
        let t0 = guess.t0;
        let mut arc = guess;
        let mut limit = 20.0 / 1200.0;
        let mut n = 0;
        for _ in 0..3 {
            let kept: Vec<&Ray> = rays
                .iter()
                .copied()
                .filter(|r| arc.angle(r) <= limit)
                .collect();
            n = kept.len();
            if n < min_rays {
                return None;
            }
            let mut a = M9::zeros();
            let mut b = V9::zeros();
            for r in &kept {
                let s = r.t - t0;
                let m = Matrix3::identity() - r.d * r.d.transpose();
                let w = 1.0 / (arc.at(r.t) - r.c).norm_squared().max(1e-6);
                // p(s) = k0 + s k1 + s^2 k2: blocks of the basis times m.
                let basis = [1.0, s, s * s];
                for i in 0..3 {
                    for j in 0..3 {
                        let blk = m * (w * basis[i] * basis[j]);
                        a.fixed_view_mut::<3, 3>(3 * i, 3 * j).add_assign(&blk);
                    }
                    let rhs = m * r.c * (w * basis[i]);
                    b.fixed_view_mut::<3, 1>(3 * i, 0).add_assign(&rhs);
                }
            }
            let k = a.lu().solve(&b)?;
            arc.c = [
                k.fixed_rows::<3>(0).into_owned(),
                k.fixed_rows::<3>(3).into_owned(),
                k.fixed_rows::<3>(6).into_owned(),
            ];
            let ss: f64 = kept.iter().map(|r| arc.angle(r).powi(2)).sum();
            arc.rms = (ss / n as f64).sqrt();
            limit = (3.0 * arc.rms).max(10.0 / 1200.0);
        }
        Some((arc, n))
    }
}

/// Low points of a track (sorted by time): each the lowest within
/// `span_s` either side, near the court, with the track higher by
/// `min_rise_m` on both sides.
fn low_points(track: &[Point], cfg: &ArcConfig, court_z: f64) -> Vec<usize> {
    let mut out: Vec<usize> = Vec::new();
    for (i, (t, p)) in track.iter().enumerate() {
        if p.z > court_z + cfg.max_height_m {
            continue;
        }
        let near = track
            .iter()
            .filter(|(s, _)| (s - t).abs() <= cfg.span_s / 2.0);
        if near.clone().any(|(_, q)| q.z < p.z) {
            continue;
        }
        let rises = |before: bool| {
            track.iter().any(|(s, q)| {
                let dt = if before { t - s } else { s - t };
                dt > 0.0 && dt <= cfg.span_s && q.z >= p.z + cfg.min_rise_m
            })
        };
        if !(rises(true) && rises(false)) {
            continue;
        }
        if let Some(&last) = out.last() {
            if t - track[last].0 < cfg.span_s / 2.0 {
                continue; // an equal low point just after: one bounce
            }
        }
        out.push(i);
    }
    out
}

/// The bounces of a track (points sorted by time), in time order, with
/// the low points that could not be fixed.
///
/// The low points are looked for in `track`; the arcs are fitted to `rays`
/// (every detection, sorted by time) where given, the track being points
/// triangulated from interpolated views (rough, but enough to say where
/// the ball came down); without rays, to the track's points themselves (a
/// trajectory from other code: a recording's published triangulation),
/// half as many needed.
pub fn bounces(track: &[Point], rays: Option<&[Ray]>, cfg: &ArcConfig, court_z: f64) -> Vec<Found> {
    let lows = low_points(track, cfg, court_z);
    let mut out = Vec::new();
    for (k, &i) in lows.iter().enumerate() {
        let tm = track[i].0;
        // Each arc stops halfway to a neighbouring low point.
        let before = k.checked_sub(1).map_or(cfg.span_s, |j| {
            ((tm - track[lows[j]].0) / 2.0).min(cfg.span_s)
        });
        let after = lows
            .get(k + 1)
            .map_or(cfg.span_s, |&j| ((track[j].0 - tm) / 2.0).min(cfg.span_s));
        let points = |lo: f64, hi: f64| -> Vec<Point> {
            track
                .iter()
                .filter(|(t, _)| *t >= lo && *t <= hi)
                .copied()
                .collect()
        };
        let arc = |lo: f64, hi: f64| -> (usize, Option<(Arc, usize)>) {
            let pts = points(lo, hi);
            let guess = (pts.len() >= 3)
                .then(|| Arc::through_points(&pts, tm))
                .flatten();
            match rays {
                Some(rays) => {
                    let from = rays.partition_point(|r| r.t < lo);
                    let near: Vec<&Ray> = rays[from..].iter().take_while(|r| r.t <= hi).collect();
                    (
                        near.len(),
                        guess.and_then(|g| Arc::fit(&near, g, cfg.min_points)),
                    )
                }
                None => (
                    pts.len(),
                    guess.and_then(|g| Arc::refit_points(&pts, g, cfg.min_points / 2)),
                ),
            }
        };
        let (n_pre, pre) = arc(tm - before, tm - cfg.gap_s);
        let (n_post, post) = arc(tm + cfg.gap_s, tm + after);
        let (Some((a, na)), Some((b, nb))) = (pre, post) else {
            out.push(Found::NotSeen {
                t: tm,
                why: format!(
                    "{n_pre} {what} before and {n_post} after the low point, too few near one arc ({} needed each side)",
                    if rays.is_some() { cfg.min_points } else { cfg.min_points / 2 },
                    what = if rays.is_some() { "detections" } else { "points" },
                ),
            });
            continue;
        };
        match meet(&a, &b, cfg.span_s / 4.0) {
            None => out.push(Found::NotSeen {
                t: tm,
                why: "the arcs before and after do not meet near the low point".into(),
            }),
            Some(t) => {
                let (pa, pb) = (a.at(t), b.at(t));
                let disagreement_m = (pa.xy() - pb.xy()).norm();
                if disagreement_m > cfg.max_disagreement_m {
                    out.push(Found::NotSeen {
                        t,
                        why: format!(
                            "the arcs before and after meet {disagreement_m:.3} m apart (at most {} m)",
                            cfg.max_disagreement_m
                        ),
                    });
                } else {
                    out.push(Found::Bounce(Bounce {
                        t,
                        position: (pa + pb) / 2.0,
                        disagreement_m,
                        points: (na, nb),
                    }));
                }
            }
        }
    }
    out
}

/// Where the two arcs come closest (in all three axes: the ball is
/// continuous at contact while its vertical and along-track speeds both
/// jump, so each axis helps fix the time), within `within` s of their
/// common origin; `None` when the closest is at the edge of that window
/// (they do not meet there).
fn meet(a: &Arc, b: &Arc, within: f64) -> Option<f64> {
    let gap = |s: f64| (a.at(a.t0 + s) - b.at(b.t0 + s)).norm_squared();
    // A grid at 0.5 ms, then golden-section refinement around its best.
    let steps = (within / 0.0005).ceil() as i64;
    let best = (-steps..=steps)
        .map(|k| k as f64 * 0.0005)
        .min_by(|x, y| gap(*x).total_cmp(&gap(*y)))?;
    if best.abs() >= within - 1e-9 {
        return None;
    }
    let (mut lo, mut hi) = (best - 0.0005, best + 0.0005);
    let phi = (5f64.sqrt() - 1.0) / 2.0;
    for _ in 0..40 {
        let (m1, m2) = (hi - phi * (hi - lo), lo + phi * (hi - lo));
        if gap(m1) < gap(m2) {
            hi = m2;
        } else {
            lo = m1;
        }
    }
    Some(a.t0 + (lo + hi) / 2.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A ball thrown along +y that bounces at t = 0.5 s at (0.3, 2.0): arcs
    /// made from the definition (constant acceleration, speed kept in y,
    /// vertical speed reversed at 0.7), sampled at 168 Hz.
    fn thrown() -> Vec<Point> {
        let g = 9.81;
        let (tb, vy, vz_in) = (0.5, 4.0, -3.0);
        (0..170)
            .map(|k| {
                let t = k as f64 / 168.0;
                let s = t - tb;
                let (y, z) = if s < 0.0 {
                    (2.0 + vy * s, vz_in * s - 0.5 * g * s * s)
                } else {
                    (2.0 + 0.8 * vy * s, -0.7 * vz_in * s - 0.5 * g * s * s)
                };
                (t, Vector3::new(0.3, y, z + 0.033))
            })
            .collect()
    }

    /// Two cameras 5.5 m up, each seeing every point, with a deterministic
    /// error of up to `px` pixels at f = 1200.
    fn seen(track: &[Point], px: f64) -> Vec<Ray> {
        let cams = [Vector3::new(-4.0, -3.0, 5.5), Vector3::new(4.0, 6.0, 5.5)];
        let mut out = Vec::new();
        for (k, (t, p)) in track.iter().enumerate() {
            for (j, c) in cams.iter().enumerate() {
                let wobble = px / 1200.0 * ((k * 7919 + j * 31) % 13) as f64 / 6.0 - px / 1200.0;
                let d = (p - c).normalize() + Vector3::new(wobble, -wobble, 0.0);
                out.push(Ray {
                    t: *t,
                    c: *c,
                    d: d.normalize(),
                });
            }
        }
        out.sort_by(|a, b| a.t.total_cmp(&b.t));
        out
    }

    #[test]
    fn a_bounce_is_found_where_the_arcs_through_the_rays_meet() {
        let track = thrown();
        let found = bounces(&track, Some(&seen(&track, 2.0)), &ArcConfig::default(), 0.0);
        let [Found::Bounce(b)] = found.as_slice() else {
            panic!("{found:?}")
        };
        assert!((b.t - 0.5).abs() < 0.003, "{b:?}");
        assert!(
            (b.position.xy() - nalgebra::Vector2::new(0.3, 2.0)).norm() < 0.01,
            "{b:?}"
        );
    }

    #[test]
    fn a_bounce_is_found_in_a_trajectory_of_points_alone() {
        let found = bounces(&thrown(), None, &ArcConfig::default(), 0.0);
        let [Found::Bounce(b)] = found.as_slice() else {
            panic!("{found:?}")
        };
        assert!((b.t - 0.5).abs() < 0.001, "{b:?}");
        assert!(
            (b.position.xy() - nalgebra::Vector2::new(0.3, 2.0)).norm() < 0.005,
            "{b:?}"
        );
    }

    #[test]
    fn a_low_point_too_high_or_too_thinly_seen_is_no_bounce() {
        // Lifted 1 m: a volley, not a bounce.
        let high: Vec<Point> = thrown()
            .into_iter()
            .map(|(t, p)| (t, p + Vector3::new(0.0, 0.0, 1.0)))
            .collect();
        assert!(bounces(&high, Some(&seen(&high, 0.0)), &ArcConfig::default(), 0.0).is_empty());
        // Only every tenth detection after the bounce: seen, not fixed.
        let track = thrown();
        let thin: Vec<Ray> = seen(&track, 0.0)
            .into_iter()
            .enumerate()
            .filter(|(k, r)| r.t < 0.5 || k % 10 == 0)
            .map(|(_, r)| r)
            .collect();
        let found = bounces(&track, Some(&thin), &ArcConfig::default(), 0.0);
        assert!(
            matches!(found.as_slice(), [Found::NotSeen { .. }]),
            "{found:?}"
        );
    }
}
