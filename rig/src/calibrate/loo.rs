//! Leave-one-out: each detection against where the other cameras' views
//! put the ball (for the residuals, and for resection against the others).

use super::geometry;
use super::geometry::{fit_ballistic, ray, Ray};
use super::report::{Loo, Residual};
use ballrig_estimator::camera::{by_id, Camera};
use ballrig_estimator::fg::init::Ballistic;
use ballrig_estimator::fg::system::Node;
use ballrig_estimator::physics::Vec3;
use std::collections::BTreeMap;

/// The ball at `t` from the flight's nearest state (ballistic over the gap).
pub(super) fn ball_at(f: &[Node], t: f64, g: f64) -> Option<(Vec3, Vec3)> {
    let (t0, t1) = (f.first()?.t, f.last()?.t);
    if t < t0 || t > t1 {
        return None;
    }
    let i = f.partition_point(|n| n.t <= t);
    let n = [i.saturating_sub(1), i.min(f.len() - 1)]
        .into_iter()
        .map(|k| &f[k])
        .min_by(|a, b| (a.t - t).abs().total_cmp(&(b.t - t).abs()))?;
    let dt = t - n.t;
    let a = Vec3::new(0.0, 0.0, -g);
    Some((n.l() + n.v() * dt + a * (0.5 * dt * dt), n.v() + a * dt))
}

/// The flight whose span holds `t`.
pub(super) fn flight_of(fl: &[Vec<Node>], t: f64) -> Option<usize> {
    fl.iter().position(|f| t >= f[0].t && t <= f[f.len() - 1].t)
}

/// The rays of cameras other than `cam` within 20 ms of `t`.
pub(super) fn others_near(rays: &[Ray], cam: u8, t: f64) -> Vec<Ray> {
    rays.iter()
        .filter(|r| r.cam != cam && (r.t - t).abs() <= 0.02)
        .copied()
        .collect()
}

pub(super) fn quantile(v: &mut [f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[((v.len() - 1) as f64 * q).round() as usize])
}

/// Leave-one-out residuals: each detection of a camera during a flight,
/// against the ball fitted (ballistic, +-20 ms) to the other cameras' rays
/// of that flight, reprojected into the camera.
pub(super) fn loo(
    cams: &[Camera],
    fl: &[Vec<Node>],
    dets: &[(u8, f64, [f64; 2])],
    g: f64,
    mut rows: Option<&mut Vec<Residual>>,
) -> BTreeMap<u8, Loo> {
    let all = by_id(cams);
    let rays = geometry::flight_rays(&all, fl);
    let mut res: BTreeMap<u8, Vec<f64>> = BTreeMap::new();
    for &(cam, t, px) in dets {
        let Some(c) = all[cam as usize].as_ref() else {
            continue;
        };
        let Some(k) = flight_of(fl, t) else {
            continue;
        };
        let near = others_near(&rays[k], cam, t);
        let Some((l0, v0)) = fit_ballistic(&near, t, g) else {
            continue;
        };
        if let Some(p) = c.project(&l0) {
            if let Some(rows) = rows.as_deref_mut() {
                // NaN where the ball 1 ms on would leave the image model.
                let q = c.project(&(l0 + v0 * 1e-3)).unwrap_or([f64::NAN; 2]);
                rows.push(Residual {
                    cam,
                    t,
                    px,
                    predicted: p,
                    image_velocity: [(q[0] - p[0]) * 1e3, (q[1] - p[1]) * 1e3],
                });
            }
            res.entry(cam)
                .or_default()
                .push((p[0] - px[0]).hypot(p[1] - px[1]));
        }
    }
    cams.iter()
        .map(|c| {
            let mut v = res.remove(&c.id).unwrap_or_default();
            let n = v.len();
            (
                c.id,
                Loo {
                    median: quantile(&mut v, 0.5),
                    p90: quantile(&mut v, 0.9),
                    n,
                },
            )
        })
        .collect()
}

/// Every detection of each flight's span whose ray passes within 1.5 m of
/// the flight's ball, also the ones the tracker gated out: where one group
/// of cameras disagrees with the group that started the track (on the real
/// recording, the three cameras near the launch against the three 27 m
/// away, by up to 300 px), the tracker keeps the first group's view only,
/// and resection against those states could never reconcile the two.
pub(super) fn flight_views(
    cams: &[Camera],
    fl: &[Vec<Node>],
    dets: &[(u8, f64, [f64; 2])],
    g: f64,
) -> Vec<Vec<Ray>> {
    let all = by_id(cams);
    fl.iter()
        .map(|f| {
            dets.iter()
                .filter_map(|&(cam, t, px)| {
                    let c = all[cam as usize].as_ref()?;
                    let (l, _) = ball_at(f, t, g)?;
                    let r = ray(c, &px, t);
                    (r.distance(&l) < 1.5).then_some(r)
                })
                .collect()
        })
        .collect()
}

/// The ball at `t` as the other cameras' views (+-20 ms) put it: a
/// ballistic fit to their rays, rays more than max(3 x median, 2 cm) off
/// dropped three times over. Each camera is resected against where the
/// others see the ball, never against states it helped make, and the
/// views closest to the ball fix its depth: the rays are compared in
/// metres.
pub(super) fn other_views_point(
    fl: &[Vec<Node>],
    views: &[Vec<Ray>],
    cam: u8,
    t: f64,
    g: f64,
) -> Option<Vec3> {
    let mut near = others_near(&views[flight_of(fl, t)?], cam, t);
    let mut fit = fit_ballistic(&near, t, g)?;
    for _ in 0..3 {
        let arc = Ballistic {
            t0: t,
            p0: fit.0,
            v0: fit.1,
            g,
        };
        let d: Vec<f64> = near.iter().map(|r| r.distance(&arc.at(r.t).0)).collect();
        let keep = (3.0 * quantile(&mut d.clone(), 0.5)?).max(0.02);
        near = near
            .into_iter()
            .zip(d)
            .filter_map(|(r, d)| (d <= keep).then_some(r))
            .collect();
        fit = fit_ballistic(&near, t, g)?;
    }
    Some(fit.0)
}
