//! The baseline trackers: one Kalman filter over a motion model
//! ([`super::dynamics`]), fed either triangulated pairs of detections (as in
//! ESTHER: the default) or each pixel directly (asynchronous updates).

use super::dynamics::{propagate, Dynamics};
use super::kalman::{mahalanobis2, positive_definite, update, CovarianceUpdate};
use super::triangulate::triangulate;
use crate::camera::Camera;
use crate::physics::{predict_landings, PredictOptions, Vec3};
use crate::tracker::{Detection, Estimate, Outcome, Refusal, SpinPrior, Tracker};
use nalgebra::{Matrix3, SMatrix, SVector, Vector2, Vector3};

/// What the filter is updated with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Measurement {
    /// 3D points triangulated from two cameras' detections within the
    /// pairing window, stamped at their mean time.
    Pairs,
    /// Each detection's pixel, with the projection Jacobian.
    Pixels,
}

impl Measurement {
    /// Every measurement, by its name.
    pub const ALL: [(&'static str, Measurement); 2] = [
        ("pairs", Measurement::Pairs),
        ("pixels", Measurement::Pixels),
    ];
}

impl std::str::FromStr for Measurement {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .iter()
            .find(|(n, _)| *n == s)
            .map(|(_, m)| *m)
            .ok_or_else(|| format!("`{s}`: pairs or pixels"))
    }
}

#[derive(Clone, Copy, Debug)]
pub struct FilterConfig {
    pub measurement: Measurement,
    /// Two detections pair when their stamps are this close, s.
    pub pairing_window: f64,
    /// Triangulated points wait this long (stamp time) so they are applied
    /// in time order, s.
    pub hold: f64,
    pub pixel_sigma: f64,
    /// Mahalanobis gates (chi-square) for points and pixels.
    pub gate_point: f64,
    pub gate_pixel: f64,
    pub covariance: CovarianceUpdate,
    /// Adaptive noise (Akhlaghi et al. 2017): forgetting factors alpha_R,
    /// alpha_Q.
    pub adaptive: Option<(f64, f64)>,
    pub init_points: usize,
    pub init_span: f64,
    pub gap_end: f64,
    pub end_x: f64,
    pub max_gated_run: usize,
    pub predict: PredictOptions,
}

impl Default for FilterConfig {
    fn default() -> Self {
        Self {
            measurement: Measurement::Pairs,
            pairing_window: 0.004,
            hold: 0.006,
            pixel_sigma: 1.5,
            gate_point: 25.0,
            gate_pixel: 30.0,
            covariance: CovarianceUpdate::Joseph,
            adaptive: None,
            init_points: 4,
            init_span: 0.015,
            gap_end: 0.15,
            end_x: 15.0,
            max_gated_run: 30,
            predict: PredictOptions::default(),
        }
    }
}

#[derive(Clone, Copy)]
struct Point {
    t: f64,
    p: Vec3,
    cov: Matrix3<f64>,
}

const HOLD_CAP: usize = 32;
const INIT_CAP: usize = 32;

pub struct Filter<const N: usize, D: Dynamics<N>> {
    pub d: D,
    pub cfg: FilterConfig,
    cams: Vec<Option<Camera>>,
    x: SVector<f64, N>,
    p: SMatrix<f64, N, N>,
    t: f64,
    tracking: bool,
    last: Vec<Option<Detection>>,
    held: Vec<Point>,
    init: Vec<Point>,
    newest: f64,
    bounces: [Option<(f64, Vec3)>; 2],
    nb: usize,
    est: Option<Estimate>,
    prior: SpinPrior,
    shot_start: f64,
    quiet_since: Option<f64>,
    reason: Option<&'static str>,
    gated_run: usize,
    r_hat: Option<Matrix3<f64>>,
    q_hat: Option<SMatrix<f64, N, N>>,
    /// The estimate needs a new landing prediction (made once per feed).
    dirty: bool,
}

impl<const N: usize, D: Dynamics<N>> Filter<N, D> {
    pub fn new(d: D, cameras: &[Camera], cfg: FilterConfig) -> Self {
        let cams = crate::camera::by_id(cameras);
        Self {
            d,
            cfg,
            cams,
            x: SVector::zeros(),
            p: SMatrix::identity(),
            t: 0.0,
            tracking: false,
            last: vec![None; 256],
            held: Vec::with_capacity(HOLD_CAP),
            init: Vec::with_capacity(INIT_CAP),
            newest: f64::NEG_INFINITY,
            bounces: [None; 2],
            nb: 0,
            est: None,
            prior: SpinPrior::none(),
            shot_start: f64::NEG_INFINITY,
            quiet_since: None,
            reason: None,
            gated_run: 0,
            r_hat: None,
            q_hat: None,
            dirty: false,
        }
    }

    fn end_track(&mut self, reason: Option<&'static str>, quiet_at: Option<f64>) {
        self.tracking = false;
        self.init.clear();
        self.held.clear();
        self.gated_run = 0;
        self.r_hat = None;
        self.q_hat = None;
        if reason.is_some() {
            self.reason = reason;
        }
        self.quiet_since = quiet_at;
    }

    fn validate(&self, d: &Detection) -> Result<Camera, Refusal> {
        if !(d.px[0].is_finite() && d.px[1].is_finite() && d.t.is_finite()) {
            return Err(Refusal::NonFinite);
        }
        let cam = self
            .cams
            .get(d.camera as usize)
            .and_then(|c| *c)
            .ok_or(Refusal::UnknownCamera)?;
        if !cam.in_image(&d.px) {
            return Err(Refusal::OutsideImage);
        }
        Ok(cam)
    }

    /// Predicts the filter to time t (never backwards).
    fn predict_to(&mut self, t: f64) {
        let dt = t - self.t;
        if dt <= 0.0 {
            return;
        }
        let (x, f, bounced) = propagate(&self.d, &self.x, dt);
        let q = match self.q_hat {
            Some(q) => q * (dt / 0.0012).max(0.05),
            None => self.d.process_noise(dt),
        };
        self.p = f * self.p * f.transpose() + q;
        self.x = x;
        if let Some((tau, at)) = bounced {
            if self.nb < 2 {
                self.bounces[self.nb] = Some((self.t + tau, at));
            }
            self.nb += 1;
        }
        self.t = t;
    }

    fn start_from(&mut self) -> bool {
        let n = self.init.len();
        if n < self.cfg.init_points || self.init[n - 1].t - self.init[0].t < self.cfg.init_span {
            return false;
        }
        // Least squares p(t) = p0 + v0 tau - g tau^2 / 2 about the last time.
        let t0 = self.init[n - 1].t;
        let g = self.d.params().gravity;
        let mut ata = SMatrix::<f64, 6, 6>::zeros();
        let mut atb = SVector::<f64, 6>::zeros();
        for pt in &self.init {
            let tau = pt.t - t0;
            let target = pt.p + Vec3::new(0.0, 0.0, 0.5 * g * tau * tau);
            for k in 0..3 {
                let mut row = SVector::<f64, 6>::zeros();
                row[k] = 1.0;
                row[k + 3] = tau;
                ata += row * row.transpose();
                atb += row * target[k];
            }
        }
        let Some(ch) = ata.cholesky() else {
            return false;
        };
        let sol = ch.solve(&atb);
        let speed = sol.fixed_rows::<3>(3).norm();
        if !(3.0..80.0).contains(&speed) {
            self.init.remove(0);
            return false;
        }
        self.x = SVector::zeros();
        self.p = SMatrix::zeros();
        for k in 0..3 {
            self.x[k] = sol[k];
            self.x[k + 3] = sol[k + 3];
            self.p[(k, k)] = 0.2 * 0.2;
            self.p[(k + 3, k + 3)] = 3.0 * 3.0;
        }
        if N == 9 {
            for k in 0..3 {
                self.x[6 + k] = self.prior.mean[k];
                self.p[(6 + k, 6 + k)] = self.prior.sigma * self.prior.sigma;
            }
        }
        self.t = t0;
        self.tracking = true;
        self.bounces = [None; 2];
        self.nb = 0;
        self.gated_run = 0;
        self.init.clear();
        true
    }

    /// Measurement update; false when gated out. A non-PD covariance ends
    /// the track.
    fn apply<const M: usize>(
        &mut self,
        z: SVector<f64, M>,
        zp: SVector<f64, M>,
        h: SMatrix<f64, M, N>,
        r: SMatrix<f64, M, M>,
        gate: f64,
    ) -> bool {
        let s = h * self.p * h.transpose() + r;
        match mahalanobis2(&(z - zp), &s) {
            Some(d2) if d2 <= gate => {}
            _ => return false,
        }
        let Some(u) = update(&self.x, &self.p, &z, &zp, &h, &r, self.cfg.covariance) else {
            self.end_track(Some("innovation covariance singular"), None);
            return true;
        };
        if let Some((_, alpha_q)) = self.cfg.adaptive {
            let kd = u.gain * u.innovation;
            let q_new = kd * kd.transpose();
            let q_prev = self.q_hat.unwrap_or_else(|| self.d.process_noise(0.0012));
            self.q_hat = Some(q_prev * alpha_q + q_new * (1.0 - alpha_q));
        }
        self.x = u.x;
        self.p = u.p;
        if !positive_definite(&self.p) || !self.x.iter().all(|v| v.is_finite()) {
            self.end_track(Some("covariance no longer positive definite"), None);
        }
        true
    }

    fn point_update(&mut self, pt: Point) -> bool {
        self.predict_to(pt.t);
        let mut h = SMatrix::<f64, 3, N>::zeros();
        for k in 0..3 {
            h[(k, k)] = 1.0;
        }
        let zp: Vector3<f64> = self.x.fixed_rows::<3>(0).into_owned();
        let mut r = pt.cov;
        if let Some((alpha_r, _)) = self.cfg.adaptive {
            // Akhlaghi's R from the post-fit residual, blended with this
            // point's own geometry (the pairs' geometry changes point to
            // point, which a single running R cannot follow).
            if let Some(rh) = self.r_hat {
                r = pt.cov * alpha_r + rh * (1.0 - alpha_r);
            }
        }
        let ok = self.apply(pt.p, zp, h, r, self.cfg.gate_point);
        if ok && self.tracking && self.cfg.adaptive.is_some() {
            let eps = pt.p - self.x.fixed_rows::<3>(0);
            self.r_hat = Some(eps * eps.transpose() + h * self.p * h.transpose());
        }
        ok
    }

    fn pixel_update(&mut self, d: &Detection, cam: &Camera) -> bool {
        self.predict_to(d.t);
        let l: Vec3 = self.x.fixed_rows::<3>(0).into_owned();
        let Some((px, j)) = cam.project_with_jacobian(&l) else {
            return false;
        };
        let mut h = SMatrix::<f64, 2, N>::zeros();
        h.fixed_view_mut::<2, 3>(0, 0).copy_from(&j);
        let r = SMatrix::<f64, 2, 2>::identity() * self.cfg.pixel_sigma.powi(2);
        self.apply(
            Vector2::new(d.px[0], d.px[1]),
            Vector2::new(px[0], px[1]),
            h,
            r,
            self.cfg.gate_pixel,
        )
    }

    fn refresh(&mut self) {
        let ball = self.d.ball(&self.x);
        let opts = PredictOptions {
            bounce: self.d.bounce_model(),
            ..self.cfg.predict
        };
        let pred = predict_landings(&ball, self.t, self.d.params(), &opts);
        let (first, second) = crate::tracker::landing_statement(self.nb, &self.bounces, &pred);
        self.est = Some(Estimate {
            t: self.t,
            state: ball,
            bounces: self.nb.min(2) as u8,
            first,
            second,
        });
    }

    fn after_update(&mut self, now: f64) {
        if !self.tracking {
            return;
        }
        self.dirty = true;
        let past = self.nb >= 2 && self.bounces[1].is_some_and(|(tb, _)| now > tb + 0.3);
        if past || self.x[0].abs() > self.cfg.end_x {
            self.end_track(None, Some(now));
        }
    }

    /// Feeds a triangulated point (in time order).
    fn feed_point(&mut self, pt: Point) -> bool {
        if self.tracking {
            if pt.t < self.t {
                return false;
            }
            let ok = self.point_update(pt);
            if ok {
                self.gated_run = 0;
                self.after_update(pt.t);
            } else {
                self.gated_run += 1;
                if self.gated_run > self.cfg.max_gated_run {
                    self.end_track(Some("lost: points inconsistent with the track"), None);
                }
            }
            return ok;
        }
        if self.init.len() == INIT_CAP {
            self.init.remove(0);
        }
        // Only points close in time start a track.
        if self.init.last().is_some_and(|l| pt.t - l.t > 0.05) {
            self.init.clear();
        }
        self.init.push(pt);
        if self.start_from() {
            self.dirty = true;
        }
        true
    }

    fn release_held(&mut self) {
        loop {
            let cut = self.newest - self.cfg.hold;
            let Some((i, _)) = self
                .held
                .iter()
                .enumerate()
                .filter(|(_, p)| p.t <= cut)
                .min_by(|a, b| a.1.t.total_cmp(&b.1.t))
            else {
                break;
            };
            let pt = self.held.swap_remove(i);
            self.feed_point(pt);
        }
    }
}

impl<const N: usize, D: Dynamics<N> + Send + 'static> Tracker for Filter<N, D> {
    fn start_shot(&mut self, t: f64, prior: SpinPrior) {
        self.end_track(None, None);
        self.shot_start = t;
        self.prior = prior;
        self.est = None;
        for l in self.last.iter_mut() {
            *l = None;
        }
    }

    fn feed(&mut self, d: &Detection) -> Outcome {
        let out = self.feed_inner(d);
        if self.dirty {
            self.dirty = false;
            self.refresh();
        }
        out
    }

    fn estimate(&self) -> Option<Estimate> {
        self.est
    }

    fn reset(&mut self) {
        self.end_track(None, None);
        self.est = None;
        self.shot_start = f64::NEG_INFINITY;
        self.reason = None;
        self.newest = f64::NEG_INFINITY;
        for l in self.last.iter_mut() {
            *l = None;
        }
    }

    fn take_reset_reason(&mut self) -> Option<&'static str> {
        self.reason.take()
    }
}

impl<const N: usize, D: Dynamics<N>> Filter<N, D> {
    fn feed_inner(&mut self, d: &Detection) -> Outcome {
        let cam = match self.validate(d) {
            Ok(c) => c,
            Err(r) => return Outcome::Refused(r),
        };
        if d.t < self.shot_start {
            return Outcome::Late;
        }
        if let Some(q) = self.quiet_since {
            if d.t - q <= self.cfg.gap_end {
                self.quiet_since = Some(d.t.max(q));
                return Outcome::Buffered;
            }
            self.quiet_since = None;
        }
        if self.tracking && d.t - self.t > self.cfg.gap_end {
            self.end_track(None, None);
        }
        self.newest = self.newest.max(d.t);
        if self.cfg.measurement == Measurement::Pixels && self.tracking {
            if d.t < self.t {
                return Outcome::Late;
            }
            let ok = self.pixel_update(d, &cam);
            if !ok {
                self.gated_run += 1;
                if self.gated_run > self.cfg.max_gated_run {
                    self.end_track(Some("lost: detections inconsistent with the track"), None);
                }
                return Outcome::Refused(Refusal::Gated);
            }
            self.gated_run = 0;
            self.after_update(d.t);
            return Outcome::Used;
        }
        // Pair with the closest unpaired detection of another camera.
        let mut best: Option<(usize, f64)> = None;
        for (c, slot) in self.last.iter().enumerate() {
            if let Some(o) = slot {
                let dt = (o.t - d.t).abs();
                if c != d.camera as usize
                    && dt <= self.cfg.pairing_window
                    && best.is_none_or(|(_, b)| dt < b)
                {
                    best = Some((c, dt));
                }
            }
        }
        let Some((c, _)) = best else {
            self.last[d.camera as usize] = Some(*d);
            return Outcome::Buffered;
        };
        let other = self.last[c].take().expect("found");
        let ocam = self.cams[other.camera as usize].expect("validated");
        let Some((p, cov)) = triangulate((&cam, &d.px), (&ocam, &other.px), self.cfg.pixel_sigma)
        else {
            self.last[d.camera as usize] = Some(*d);
            return Outcome::Buffered;
        };
        let pt = Point {
            t: 0.5 * (d.t + other.t),
            p,
            cov,
        };
        if self.held.len() == HOLD_CAP {
            let (i, _) = self
                .held
                .iter()
                .enumerate()
                .min_by(|a, b| a.1.t.total_cmp(&b.1.t))
                .expect("full");
            let old = self.held.swap_remove(i);
            self.feed_point(old);
        }
        self.held.push(pt);
        self.release_held();
        Outcome::Used
    }
}
