//! Starting a track: a ballistic fit to the first detections of a shot,
//! found by RANSAC among the recent detections so that false positives
//! cannot seed it, then refined by the full graph.
//!
//! Each detection's ray gives two linear equations in (p0, v0) of
//! p(t) = p0 + v0 (t - t0) - g (t - t0)^2 / 2: (p(t) - C) x d = 0. Three
//! detections from two cameras determine the fit; drag is ignored over the
//! ~50 ms involved (8 mm at 30 m/s), the graph restores it.

use crate::camera::Camera;
use crate::physics::Vec3;
use crate::tracker::Detection;
use nalgebra::{Matrix6, Vector6};

/// A ballistic fit.
#[derive(Clone, Copy, Debug)]
pub struct Ballistic {
    pub t0: f64,
    pub p0: Vec3,
    pub v0: Vec3,
    pub g: f64,
}

impl Ballistic {
    pub fn at(&self, t: f64) -> (Vec3, Vec3) {
        let dt = t - self.t0;
        let gv = Vec3::new(0.0, 0.0, -self.g);
        (
            self.p0 + self.v0 * dt + gv * (0.5 * dt * dt),
            self.v0 + gv * dt,
        )
    }
}

#[derive(Clone, Copy, Debug)]
pub struct InitConfig {
    /// Inlier threshold, px.
    pub inlier_px: f64,
    pub min_inliers: usize,
    pub trials: usize,
    pub min_speed: f64,
    pub max_speed: f64,
}

impl Default for InitConfig {
    fn default() -> Self {
        Self {
            inlier_px: 6.0,
            min_inliers: 8,
            trials: 24,
            min_speed: 3.0,
            max_speed: 80.0,
        }
    }
}

fn cam_of(cams: &[Option<Camera>], id: u8) -> Option<&Camera> {
    cams.get(id as usize).and_then(|c| c.as_ref())
}

/// Least squares over the detections `idx` (weights 1/depth^2 from a
/// previous fit, when given).
fn fit(
    dets: &[Detection],
    idx: impl Iterator<Item = usize> + Clone,
    cams: &[Option<Camera>],
    t0: f64,
    g: f64,
    prev: Option<&Ballistic>,
) -> Option<Ballistic> {
    let mut ata = Matrix6::<f64>::zeros();
    let mut atb = Vector6::<f64>::zeros();
    for i in idx {
        let d = &dets[i];
        let cam = cam_of(cams, d.camera)?;
        let ray = cam.ray(&d.px);
        let tau = d.t - t0;
        let w = match prev {
            Some(b) => 1.0 / (b.at(d.t).0 - cam.center).norm_squared().max(1.0),
            None => 1.0,
        };
        // [d]x (p0 + tau v0) = [d]x (C + g tau^2/2 z)
        let s = crate::physics::skew(&ray);
        let rhs = s * (cam.center + Vec3::new(0.0, 0.0, 0.5 * g * tau * tau));
        for r in 0..3 {
            let mut row = Vector6::zeros();
            for c in 0..3 {
                row[c] = s[(r, c)];
                row[c + 3] = s[(r, c)] * tau;
            }
            ata += row * row.transpose() * w;
            atb += row * rhs[r] * w;
        }
    }
    let x = ata.cholesky()?.solve(&atb);
    Some(Ballistic {
        t0,
        p0: Vec3::new(x[0], x[1], x[2]),
        v0: Vec3::new(x[3], x[4], x[5]),
        g,
    })
}

fn reprojection(b: &Ballistic, d: &Detection, cams: &[Option<Camera>]) -> f64 {
    let Some(cam) = cam_of(cams, d.camera) else {
        return f64::INFINITY;
    };
    match cam.project(&b.at(d.t).0) {
        Some(px) => ((px[0] - d.px[0]).powi(2) + (px[1] - d.px[1]).powi(2)).sqrt(),
        None => f64::INFINITY,
    }
}

/// A tiny deterministic generator (the same session always starts the same
/// tracks).
fn next(state: &mut u64) -> u64 {
    *state ^= *state << 13;
    *state ^= *state >> 7;
    *state ^= *state << 17;
    *state
}

/// Tries to start a track from `dets`; on success the inliers' indices are
/// written to `inliers` (capacity is kept; nothing is allocated once it is
/// large enough).
pub fn try_start(
    dets: &[Detection],
    cams: &[Option<Camera>],
    g: f64,
    cfg: &InitConfig,
    inliers: &mut Vec<usize>,
    seed: &mut u64,
) -> Option<Ballistic> {
    let n = dets.len();
    if n < cfg.min_inliers {
        return None;
    }
    let distinct = |set: &[usize]| set.iter().any(|&i| dets[i].camera != dets[set[0]].camera);
    if !dets.iter().any(|d| d.camera != dets[0].camera) {
        return None;
    }
    let t0 = dets[n - 1].t;
    let mut best: Option<(usize, Ballistic)> = None;
    for _ in 0..cfg.trials {
        let a = (next(seed) % n as u64) as usize;
        let b = (next(seed) % n as u64) as usize;
        let c = (next(seed) % n as u64) as usize;
        if a == b || b == c || a == c {
            continue;
        }
        let cams_in = [dets[a].camera, dets[b].camera, dets[c].camera];
        if cams_in[0] == cams_in[1] && cams_in[1] == cams_in[2] {
            continue;
        }
        let Some(fitted) = fit(dets, [a, b, c].into_iter(), cams, t0, g, None) else {
            continue;
        };
        let count = dets
            .iter()
            .filter(|d| reprojection(&fitted, d, cams) < cfg.inlier_px)
            .count();
        if best.as_ref().is_none_or(|(k, _)| count > *k) {
            best = Some((count, fitted));
        }
    }
    let (_, mut fitted) = best?;
    // Refit on the inliers, twice (the second with depth weights).
    for _ in 0..2 {
        inliers.clear();
        inliers.extend((0..n).filter(|&i| reprojection(&fitted, &dets[i], cams) < cfg.inlier_px));
        if inliers.len() < cfg.min_inliers || !distinct(inliers) {
            return None;
        }
        fitted = fit(dets, inliers.iter().copied(), cams, t0, g, Some(&fitted))?;
    }
    inliers.retain(|&i| reprojection(&fitted, &dets[i], cams) < cfg.inlier_px);
    let speed = fitted.v0.norm();
    // Any court frame: within 40 m of its origin, above the floor.
    let plausible = (cfg.min_speed..cfg.max_speed).contains(&speed)
        && fitted.p0.norm() < 40.0
        && (-0.5..12.0).contains(&fitted.p0.z);
    (plausible && inliers.len() >= cfg.min_inliers && distinct(inliers)).then_some(fitted)
}
