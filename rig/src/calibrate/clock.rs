//! Per-camera clock offsets from the ball's flights, by search.
//!
//! A camera whose stamps run late by d sees the ball where the others put
//! it d earlier; its leave-one-out residual against the other cameras'
//! rays, as a function of d, has its minimum at the offset. The ball is
//! fitted once per detection (a ballistic arc through the other cameras'
//! rays near it) and the arc evaluated at each candidate, so the search is
//! a coarse grid and a fine one over projections only.
//!
//! Why a search and not a joint least-squares step with the pose: a
//! camera's offset and a shift of its pose along the ball's path explain
//! the same pixels when most flights go one way (the real recording's do),
//! and the joint step wanders along that valley; with the pose held and the
//! other cameras as the reference the residual has one clear minimum.

use super::geometry::{fit_ballistic, flight_rays, Ray};
use super::quantile;
use ballrig_estimator::camera::{by_id, Camera};
use ballrig_estimator::fg::system::Node;
use ballrig_estimator::physics::Vec3;
use std::collections::BTreeMap;

/// Search range and steps, s.
#[derive(Clone, Copy, Debug)]
pub struct Search {
    pub range: f64,
    pub coarse: f64,
    pub fine: f64,
    /// Rays of the other cameras within this of a detection fit its arc.
    pub half_window: f64,
    /// Gauss-Seidel sweeps over the cameras.
    pub sweeps: usize,
    /// Detections with an arc needed to search a camera.
    pub min_samples: usize,
}

impl Default for Search {
    fn default() -> Self {
        Self {
            range: 0.030,
            coarse: 0.0005,
            fine: 0.00005,
            half_window: 0.025,
            sweeps: 3,
            min_samples: 50,
        }
    }
}

/// One detection and the arc of the other cameras around it: the ball at
/// tau (s after `t0`) is l0 + v tau - g tau^2 / 2 z.
struct Sample {
    px: [f64; 2],
    t: f64,
    t0: f64,
    l0: Vec3,
    v: Vec3,
}

/// Median leave-one-out residual (px) of `cam` with offset `d` (its
/// corrected time is stamp - d).
fn median_at(cam: &Camera, samples: &[Sample], d: f64, g: f64, buf: &mut Vec<f64>) -> f64 {
    buf.clear();
    for s in samples {
        let tau = s.t - d - s.t0;
        let l = s.l0 + s.v * tau + Vec3::new(0.0, 0.0, -0.5 * g * tau * tau);
        if let Some(p) = cam.project(&l) {
            buf.push((p[0] - s.px[0]).hypot(p[1] - s.px[1]));
        }
    }
    quantile(buf, 0.5).unwrap_or(f64::INFINITY)
}

/// Each camera's offset (s) with the flights' time frame (`fl`, tracked with
/// `current` applied) as the reference; `reference` keeps its offset (the
/// frame has to be pinned somewhere). Cameras with too few samples keep
/// theirs too.
pub fn search(
    cams: &[Camera],
    fl: &[Vec<Node>],
    dets: &[(u8, f64, [f64; 2])],
    current: &BTreeMap<u8, f64>,
    reference: u8,
    g: f64,
    opts: &Search,
) -> BTreeMap<u8, f64> {
    let all = by_id(cams);
    let mut rays = flight_rays(&all, fl);
    let mut out = current.clone();
    let mut buf = Vec::new();
    // Gauss-Seidel: each camera's new offset moves its rays before the next
    // camera is searched, so a camera is not measured against clocks
    // already known to be off; a few sweeps settle them all.
    for _ in 0..opts.sweeps {
        for cam in cams.iter().filter(|c| c.id != reference) {
            let off = out.get(&cam.id).copied().unwrap_or(0.0);
            let Some(best) = search_one(cam, &rays, dets, off, g, opts, &mut buf) else {
                continue;
            };
            out.insert(cam.id, best);
            for f in &mut rays {
                for r in f.iter_mut().filter(|r| r.cam == cam.id) {
                    r.t -= best - off;
                }
                f.sort_by(|a, b| a.t.total_cmp(&b.t));
            }
        }
    }
    out
}

/// One camera's offset with the others' rays as they stand; None with too
/// few samples to tell.
fn search_one(
    cam: &Camera,
    rays: &[Vec<Ray>],
    dets: &[(u8, f64, [f64; 2])],
    off: f64,
    g: f64,
    opts: &Search,
    buf: &mut Vec<f64>,
) -> Option<f64> {
    let samples: Vec<Sample> = dets
        .iter()
        .filter(|d| d.0 == cam.id)
        .filter_map(|&(_, t, px)| {
            let t0 = t - off;
            let f = rays
                .iter()
                .find(|r| !r.is_empty() && t0 >= r[0].t && t0 <= r[r.len() - 1].t)?;
            let lo = f.partition_point(|r| r.t < t0 - opts.half_window);
            let hi = f.partition_point(|r| r.t <= t0 + opts.half_window);
            let near: Vec<Ray> = f[lo..hi]
                .iter()
                .filter(|r| r.cam != cam.id)
                .copied()
                .collect();
            let (l0, v) = fit_ballistic(&near, t0, g)?;
            Some(Sample { px, t, t0, l0, v })
        })
        .collect();
    if samples.len() < opts.min_samples {
        return None;
    }
    let mut best = (off, median_at(cam, &samples, off, g, buf));
    let mut scan = |centre: f64, half: f64, step: f64, best: &mut (f64, f64)| {
        let n = (half / step).round() as i64;
        for k in -n..=n {
            let d = centre + k as f64 * step;
            let m = median_at(cam, &samples, d, g, buf);
            if m < best.1 {
                *best = (d, m);
            }
        }
    };
    scan(off, opts.range, opts.coarse, &mut best);
    let c = best.0;
    scan(c, opts.coarse, opts.fine, &mut best);
    Some(best.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ballrig_estimator::camera::{Distortion, Intrinsics};
    use ballrig_estimator::fg::arrow::Vec6;

    fn cameras() -> Vec<Camera> {
        let k = Intrinsics {
            width: 1280,
            height: 1024,
            fx: 1200.0,
            fy: 1200.0,
            cx: 640.0,
            cy: 512.0,
            distortion: Distortion::None,
        };
        let at = Vec3::new(0.0, 0.0, 1.0);
        [(-14.0, 5.0), (-14.0, -5.0), (14.0, 5.0), (14.0, -5.0)]
            .iter()
            .enumerate()
            .map(|(i, &(x, y))| Camera::looking_at(i as u8, k, Vec3::new(x, y, 5.5), at))
            .collect()
    }

    #[test]
    fn a_camera_whose_clock_runs_3_ms_late_is_found_and_the_others_left_alone() {
        let cams = cameras();
        let g = 9.81;
        let truth = [0.0, 0.0, 0.003, -0.0015];
        let (l0, v0) = (Vec3::new(-10.0, -1.0, 1.0), Vec3::new(22.0, 1.5, 5.0));
        let ball = |t: f64| l0 + v0 * t + Vec3::new(0.0, 0.0, -0.5 * g * t * t);
        let mut nodes = Vec::new();
        let mut dets = Vec::new();
        for c in &cams {
            // Each camera at 140 Hz with its own phase.
            for k in 0..120 {
                let t = k as f64 / 140.0 + 0.0017 * c.id as f64;
                let px = c.project(&ball(t)).unwrap();
                let stamp = t + truth[c.id as usize];
                let l = ball(t);
                let mut x = Vec6::zeros();
                x.fixed_rows_mut::<3>(0).copy_from(&l);
                nodes.push(Node {
                    t: stamp,
                    cam: c.id,
                    px,
                    seg: 0,
                    x,
                });
                dets.push((c.id, stamp, px));
            }
        }
        nodes.sort_by(|a, b| a.t.total_cmp(&b.t));
        let found = search(
            &cams,
            &[nodes],
            &dets,
            &BTreeMap::new(),
            0,
            g,
            &Search::default(),
        );
        for c in &cams {
            let d = found.get(&c.id).copied().unwrap_or(0.0);
            assert!(
                (d - truth[c.id as usize]).abs() < 2e-4,
                "camera {}: found {:.2} ms, true {:.2} ms",
                c.id,
                d * 1e3,
                truth[c.id as usize] * 1e3
            );
        }
    }
}
