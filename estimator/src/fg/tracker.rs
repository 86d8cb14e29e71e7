//! The factor-graph tracker: validates and gates each detection, starts
//! tracks by RANSAC, runs the fixed-lag smoother, predicts the landings.

use super::init::{try_start, InitConfig};
use super::smoother::{propagate, Refold, Smoother};
use super::system::{Border, CourtPrior, Model, Node};
use crate::camera::Camera;
use crate::physics::{predict_landings, BallState, PredictOptions, Vec3};
use crate::tracker::{Detection, Estimate, Outcome, Refusal, SpinPrior, Tracker};
use nalgebra::{Matrix2, Matrix3};

#[derive(Clone, Copy, Debug)]
pub struct FgConfig {
    pub model: Model,
    /// States kept in the smoother (N).
    pub window: usize,
    /// When marginalised states are folded again at the current spins.
    pub refold: Refold,
    /// Gauss-Newton iterations per detection (one: the next detection's
    /// solve goes on from where this one stopped, and a second changed no
    /// landing figure by more than 0.3 mm; its time goes to the re-folds).
    pub iterations: usize,
    /// Iterations when a track starts.
    pub init_iterations: usize,
    /// How far behind the newest state a detection may be placed, s.
    pub reorder_window: f64,
    /// A gap in detections longer than this ends the track, s.
    pub gap_end: f64,
    /// Mahalanobis gate (chi-square, 2 dof) once a track stands.
    pub gate_chi2: f64,
    /// Consecutive gated detections that end a track.
    pub max_gated_run: usize,
    pub init: InitConfig,
    /// Detections kept for starting a track, s.
    pub init_buffer: f64,
    pub predict: PredictOptions,
    /// A track ends once the ball is this far from the net along the court
    /// (m): past the receiver's baseline, close to the back wall's cameras,
    /// where nothing is left to predict and false positives gate in easily.
    pub end_x: f64,
    /// Keep every state of every track (for the batch smoother and
    /// hindsight truth; allocates, so off in the real-time path).
    pub record_history: bool,
}

impl Default for FgConfig {
    fn default() -> Self {
        Self {
            model: Model::default(),
            window: 10,
            refold: Refold::default(),
            iterations: 1,
            init_iterations: 8,
            reorder_window: 0.010,
            gap_end: 0.15,
            gate_chi2: 30.0,
            max_gated_run: 30,
            init: InitConfig::default(),
            init_buffer: 0.08,
            predict: PredictOptions::default(),
            end_x: 15.0,
            record_history: false,
        }
    }
}

/// A finished track's states (with `record_history`).
#[derive(Clone, Debug)]
pub struct TrackRecord {
    pub nodes: Vec<Node>,
    /// The first state as the track started (the track-start fit): the
    /// centre of the prior on it, which a cross-check must use too, not
    /// the state's later, better estimate in `nodes`.
    pub start: super::arrow::Vec6,
    pub spins: Border,
    pub spin_mean: Vec3,
    pub spin_sigma: f64,
    /// The prior on the court's constants the track started with.
    pub court: CourtPrior,
}

pub struct FgTracker {
    pub cfg: FgConfig,
    cams: Vec<Option<Camera>>,
    sm: Smoother,
    tracking: bool,
    /// The last update's re-fold step is still to do (`refold_step`).
    refold_due: bool,
    /// Re-folds completed, all tracks (diagnostics).
    refolds: usize,
    buf: Vec<Detection>,
    inliers: Vec<usize>,
    init_nodes: Vec<Node>,
    prior: SpinPrior,
    /// The prior on the court's constants for the next track: the model's,
    /// then, where the graph learns them, the posterior of the session's
    /// last flight that bounced (each flight's detections counted once).
    court: CourtPrior,
    /// Flights whose posterior the court prior is.
    court_flights: u32,
    shot_start: f64,
    gated_run: usize,
    est: Option<Estimate>,
    reason: Option<&'static str>,
    seed: u64,
    since_try: u32,
    /// After a flight ended normally: time of the last detection, while the
    /// rest of that flight (and clutter) is ignored until a gap or a shot.
    quiet_since: Option<f64>,
    current: Vec<Node>,
    start: super::arrow::Vec6,
    pub finished: Vec<TrackRecord>,
    residuals: Vec<crate::tracker::ResidualHistogram>,
}

const BUF_CAP: usize = 96;

impl FgTracker {
    pub fn new(cameras: &[Camera], cfg: FgConfig) -> Self {
        let cams = crate::camera::by_id(cameras);
        Self {
            sm: Smoother::new(cfg.window).with_refold(cfg.refold),
            cfg,
            cams,
            tracking: false,
            refold_due: false,
            refolds: 0,
            buf: Vec::with_capacity(BUF_CAP),
            inliers: Vec::with_capacity(BUF_CAP),
            init_nodes: Vec::with_capacity(BUF_CAP),
            prior: SpinPrior::none(),
            court: cfg.model.court_prior(),
            court_flights: 0,
            shot_start: f64::NEG_INFINITY,
            gated_run: 0,
            est: None,
            reason: None,
            seed: 0x9E37_79B9_7F4A_7C15,
            since_try: 0,
            quiet_since: None,
            current: Vec::new(),
            start: super::arrow::Vec6::zeros(),
            finished: Vec::new(),
            residuals: vec![crate::tracker::ResidualHistogram::new(); 256],
        }
    }

    /// Re-folds completed since the tracker was made (all tracks).
    pub fn refolds(&self) -> usize {
        self.refolds
    }

    /// Whether a track currently stands.
    pub fn tracking(&self) -> bool {
        self.tracking
    }

    fn end_track(&mut self, reason: Option<&'static str>) {
        self.refold_due = false;
        if self.tracking && self.cfg.model.learns_court() && self.sm.bounces[0].is_some() {
            if let Some(p) = self.sm.court_posterior() {
                self.court = p;
                self.court_flights += 1;
            }
        }
        if self.tracking && self.cfg.record_history {
            self.current.extend_from_slice(&self.sm.nodes);
            self.finished.push(TrackRecord {
                nodes: std::mem::take(&mut self.current),
                start: self.start,
                spins: self.sm.spins,
                spin_mean: self.sm.spin_mean,
                spin_sigma: self.sm.spin_sigma,
                court: self.sm.court,
            });
        }
        self.current.clear();
        if reason.is_some() {
            self.reason = reason;
        }
        self.tracking = false;
        self.gated_run = 0;
        self.buf.clear();
    }

    fn validate(&self, d: &Detection) -> Result<&Camera, Refusal> {
        if !(d.px[0].is_finite() && d.px[1].is_finite() && d.t.is_finite()) {
            return Err(Refusal::NonFinite);
        }
        let cam = self
            .cams
            .get(d.camera as usize)
            .and_then(|c| c.as_ref())
            .ok_or(Refusal::UnknownCamera)?;
        if !cam.in_image(&d.px) {
            return Err(Refusal::OutsideImage);
        }
        Ok(cam)
    }

    /// Squared Mahalanobis distance of a detection from the track's
    /// prediction, from the newest state's marginal covariance.
    fn gate(&self, d: &Detection, cam: &Camera) -> f64 {
        let at = self.sm.position(d.t).max(1);
        let prev = &self.sm.nodes[at - 1];
        let dt = d.t - prev.t;
        let (x, _) = propagate(
            &prev.x,
            &self.sm.spins[prev.seg as usize],
            dt,
            &self.cfg.model.params_at(&self.sm.spins),
        );
        let l = x.fixed_rows::<3>(0).into_owned();
        let Some((px, j)) = cam.project_with_jacobian(&l) else {
            return f64::INFINITY;
        };
        let p = self.sm.newest_cov();
        let pll = p.fixed_view::<3, 3>(0, 0);
        let plv = p.fixed_view::<3, 3>(0, 3);
        let pvv = p.fixed_view::<3, 3>(3, 3);
        let q = 0.5 * self.cfg.model.accel_sigma * dt * dt;
        let pl =
            pll + (plv + plv.transpose()) * dt + pvv * (dt * dt) + Matrix3::identity() * (q * q);
        let s = j * pl * j.transpose() + Matrix2::identity() * self.cfg.model.pixel_sigma.powi(2);
        let r = nalgebra::Vector2::new(d.px[0] - px[0], d.px[1] - px[1]);
        match s.try_inverse() {
            Some(si) => r.dot(&(si * r)),
            None => f64::INFINITY,
        }
    }

    fn refresh_estimate(&mut self) {
        let n = *self.sm.newest();
        let s = n.seg as usize;
        let state = BallState {
            p: n.l(),
            v: n.v(),
            w: self.sm.spins[s],
        };
        let params = self.cfg.model.params_at(&self.sm.spins);
        let pred = predict_landings(&state, n.t, &params, &self.cfg.predict);
        let (first, second) = crate::tracker::landing_statement(s, &self.sm.bounces, &pred);
        self.est = Some(Estimate {
            t: n.t,
            state,
            bounces: s as u8,
            first,
            second,
        });
    }

    fn search(&mut self, d: &Detection) -> Outcome {
        let horizon = d.t - self.cfg.init_buffer;
        self.buf.retain(|b| b.t >= horizon);
        if self.buf.len() == BUF_CAP {
            self.buf.remove(0);
        }
        self.buf.push(*d);
        self.since_try += 1;
        if self.buf.len() < self.cfg.init.min_inliers || self.since_try < 2 {
            return Outcome::Buffered;
        }
        self.since_try = 0;
        let g = self.cfg.model.params.gravity;
        let Some(fit) = try_start(
            &self.buf,
            &self.cams,
            g,
            &self.cfg.init,
            &mut self.inliers,
            &mut self.seed,
        ) else {
            return Outcome::Buffered;
        };
        self.init_nodes.clear();
        for &i in &self.inliers {
            let b = &self.buf[i];
            let (p, v) = fit.at(b.t);
            let mut x = super::arrow::Vec6::zeros();
            x.fixed_rows_mut::<3>(0).copy_from(&p);
            x.fixed_rows_mut::<3>(3).copy_from(&v);
            self.init_nodes.push(Node {
                t: b.t,
                cam: b.camera,
                px: b.px,
                seg: 0,
                x,
            });
        }
        self.init_nodes.sort_unstable_by(|a, b| a.t.total_cmp(&b.t));
        let spins = [
            self.prior.mean,
            Vec3::zeros(),
            Vec3::zeros(),
            self.court.mean,
        ];
        self.start = self.init_nodes[0].x;
        self.sm.start(
            &self.init_nodes,
            spins,
            0.5,
            5.0,
            self.prior.mean,
            self.prior.sigma,
            self.court,
        );
        self.tracking = true;
        self.gated_run = 0;
        self.buf.clear();
        self.update(self.cfg.init_iterations);
        Outcome::Used
    }

    /// Solve, fold the window, refresh the statement; a failure ends the
    /// track with its reason. Returns whether the track still stands.
    fn update(&mut self, iterations: usize) -> bool {
        let res = self
            .sm
            .solve(&self.cams, &self.cfg.model, iterations)
            .map_err(|e| e.reason())
            .and_then(|_| self.fold());
        match res {
            Ok(()) => {
                self.refold_due = true;
                self.refresh_estimate();
                true
            }
            Err(reason) => {
                self.end_track(Some(reason));
                false
            }
        }
    }

    /// The re-fold step this update owes (see [`Refold`]), done after the
    /// statement: by `idle`, or first thing in the next `feed`, before
    /// anything there can change the spins, so the estimates are the same
    /// whichever does it. A failed re-fold ends the track.
    fn refold_step(&mut self) {
        if !std::mem::take(&mut self.refold_due) || !self.tracking {
            return;
        }
        match self.sm.maybe_refold(&self.cams, &self.cfg.model) {
            Ok(done) => self.refolds += usize::from(done),
            Err(e) => self.end_track(Some(e.reason())),
        }
    }

    /// Marginalises down to the window.
    fn fold(&mut self) -> Result<(), &'static str> {
        while self.sm.nodes.len() > self.sm.window {
            match self.sm.marginalize(&self.cams, &self.cfg.model) {
                Ok(Some(n)) => {
                    // The state leaves the window with its best estimate:
                    // its residual is the post-fit one.
                    if let Some(cam) = self.cams[n.cam as usize].as_ref() {
                        if let Some(px) = cam.project(&n.l()) {
                            let r = ((px[0] - n.px[0]).powi(2) + (px[1] - n.px[1]).powi(2)).sqrt();
                            self.residuals[n.cam as usize].record(r);
                        }
                    }
                    if self.cfg.record_history {
                        self.current.push(n);
                    }
                }
                Ok(None) => break,
                Err(e) => return Err(e.reason()),
            }
        }
        Ok(())
    }
}

impl Tracker for FgTracker {
    fn start_shot(&mut self, t: f64, prior: SpinPrior) {
        self.end_track(None);
        self.shot_start = t;
        self.prior = prior;
        self.est = None;
        self.quiet_since = None;
    }

    fn update_spin_prior(&mut self, prior: SpinPrior) {
        // The spin prior is a unary factor on W_0 that marginalisation never
        // folds in (system.rs builds it anew each solve), so replacing it is
        // exact; the next update's solve takes it.
        self.prior = prior;
        if self.tracking {
            self.sm.spin_mean = prior.mean;
            self.sm.spin_sigma = prior.sigma;
        }
    }

    fn feed(&mut self, d: &Detection) -> Outcome {
        self.refold_step();
        let cam = match self.validate(d) {
            Ok(c) => *c,
            Err(r) => return Outcome::Refused(r),
        };
        if d.t < self.shot_start {
            return Outcome::Late;
        }
        if let Some(last) = self.quiet_since {
            if d.t - last <= self.cfg.gap_end {
                self.quiet_since = Some(d.t.max(last));
                return Outcome::Buffered;
            }
            self.quiet_since = None;
        }
        if self.tracking {
            let newest = self.sm.newest().t;
            if d.t - newest > self.cfg.gap_end {
                self.end_track(None);
                return self.search(d);
            }
            if d.t < newest - self.cfg.reorder_window || d.t <= self.sm.nodes[0].t {
                return Outcome::Late;
            }
            if self.gate(d, &cam) > self.cfg.gate_chi2 {
                self.gated_run += 1;
                if self.gated_run > self.cfg.max_gated_run {
                    self.end_track(Some("lost: detections inconsistent with the track"));
                }
                return Outcome::Refused(Refusal::Gated);
            }
            self.gated_run = 0;
            let params = self.cfg.model.params_at(&self.sm.spins);
            if !self.sm.insert(d.t, d.camera, d.px, &params) {
                self.end_track(None);
                return Outcome::Used;
            }
            if !self.update(self.cfg.iterations) {
                return Outcome::Used;
            }
            // Past the second bounce and well on, or at the back wall: this
            // flight is done.
            let past_bounces = self.sm.bounces[1].is_some_and(|(tb, _)| d.t > tb + 0.3);
            if past_bounces || self.sm.newest().l().x.abs() > self.cfg.end_x {
                self.end_track(None);
                self.quiet_since = Some(d.t);
            }
            return Outcome::Used;
        }
        self.search(d)
    }

    fn estimate(&self) -> Option<Estimate> {
        self.est
    }

    fn idle(&mut self) {
        self.refold_step();
    }

    fn reset(&mut self) {
        self.end_track(None);
        self.court = self.cfg.model.court_prior();
        self.court_flights = 0;
        self.quiet_since = None;
        self.est = None;
        self.shot_start = f64::NEG_INFINITY;
        self.reason = None;
    }

    fn take_reset_reason(&mut self) -> Option<&'static str> {
        self.reason.take()
    }

    fn camera_residuals(&self) -> &[crate::tracker::ResidualHistogram] {
        &self.residuals
    }

    fn learned_court(&self) -> Option<crate::tracker::LearnedCourt> {
        if !self.cfg.model.learns_court() {
            return None;
        }
        let cov = self.court.info.try_inverse()?;
        Some(crate::tracker::LearnedCourt {
            mean: self.court.mean,
            sigma: cov.diagonal().map(f64::sqrt),
            flights: self.court_flights,
        })
    }
}
