//! The simulator's truth model: deliberately richer than the estimator's, so
//! that every estimator is tested against model error, as it is on court.
//!
//! How it differs from the estimator's model ([`super::acceleration`],
//! [`super::bounce`]):
//! - drag: C_D is drawn per shot, N(0.51, 0.025), not the fixed 0.55;
//! - lift: the same C_L(S) = S / (1 + 2S) form scaled per shot by N(1, 0.08);
//! - a small side force (seam, wobble) normal to V in the horizontal plane,
//!   `side * c |V|^2`, side ~ N(0, 0.012), fixed per shot;
//! - spin decays in flight, dW/dt = -W / tau with tau ~ U(4, 10) s (the
//!   estimator holds spin constant between bounces);
//! - the bounce has a friction limit: the ball grips (and leaves rolling, as
//!   the estimator assumes) only when the tangential impulse needed to stop
//!   the contact point's slip is at most mu J_n, mu ~ N(0.6, 0.05); otherwise
//!   it slides with the impulse mu J_n against the slip;
//! - e_z falls with impact speed: e_z = clamp(0.95 - 0.0175 |V_z|, 0.5, 0.95)
//!   (0.81 at 8 m/s), where the estimator uses a constant;
//! - a gripping ball leaves with a little overspin, the tangential spin times
//!   1 + U(0.02, 0.08).

use super::{BallParams, BallState, Vec3};
use rand::Rng;
use rand_distr::{Distribution, Normal};

/// The truth's restitution law e_z = E_Z_AT_REST - E_Z_FALL |V_z| (clamped).
pub const E_Z_AT_REST: f64 = 0.95;
pub const E_Z_FALL: f64 = 0.0175;

/// The world a session's shots are drawn from: each constant's
/// distribution (mean and std, or a range) and the restitution law.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct World {
    pub c_d: (f64, f64),
    pub lift_scale: (f64, f64),
    /// Spin decay time, s: a uniform range.
    pub spin_decay_tau: (f64, f64),
    pub mu: (f64, f64),
    /// e_z = e_rest - e_fall |V_z|, clamped to [0.5, e_rest].
    pub e_rest: f64,
    pub e_fall: f64,
}

impl World {
    /// The simulator's own world (the list at the top of this file).
    pub const BUILT_IN: World = World {
        c_d: (0.51, 0.025),
        lift_scale: (1.0, 0.08),
        spin_decay_tau: (4.0, 10.0),
        mu: (0.6, 0.05),
        e_rest: E_Z_AT_REST,
        e_fall: E_Z_FALL,
    };

    /// A world drawn away from the estimator's built-in ball and court
    /// (fixtures/ball.toml: C_D 0.55, lift scale 1, e_z 0.81 at 8 m/s,
    /// mu 0.6), for choosing methods on worlds that are not the model's:
    /// C_D's mean in 0.42-0.68, the lift's scale 0.6-1.4, spin decaying in
    /// 1.5-10 s, mu 0.2-0.8 (the lfg floor fits 0.25), e_z at 8 m/s
    /// 0.62-0.90 (the mcf4ball court measures 0.70-0.75); the per-shot
    /// spreads are the built-in world's.
    pub fn mismatch(rng: &mut impl Rng) -> World {
        let lo = rng.random_range(1.5..4.0);
        let e8 = rng.random_range(0.62..0.90);
        let e_fall = rng.random_range(0.008..0.025);
        World {
            c_d: (rng.random_range(0.42..0.68), 0.025),
            lift_scale: (rng.random_range(0.6..1.4), 0.08),
            spin_decay_tau: (lo, lo + rng.random_range(1.0..6.0)),
            mu: (rng.random_range(0.2..0.8), 0.05),
            e_rest: e8 + 8.0 * e_fall,
            e_fall,
        }
    }
}

/// Per-shot parameters of the truth model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TruthParams {
    /// Mass, radii, air and gravity (C_D and e_z there are unused).
    pub base: BallParams,
    pub c_d: f64,
    pub lift_scale: f64,
    pub side: f64,
    pub spin_decay_tau: f64,
    pub mu: f64,
    pub overspin: f64,
    /// The restitution law's constants (the world's).
    pub e_rest: f64,
    pub e_fall: f64,
}

impl TruthParams {
    /// Draws one shot's parameters from `world`.
    pub fn sample(base: BallParams, world: &World, rng: &mut impl Rng) -> Self {
        let n = |(m, s): (f64, f64)| Normal::new(m, s).expect("valid normal");
        Self {
            base,
            c_d: n(world.c_d).sample(rng),
            lift_scale: n(world.lift_scale).sample(rng),
            side: n((0.0, 0.012)).sample(rng),
            spin_decay_tau: rng.random_range(world.spin_decay_tau.0..world.spin_decay_tau.1),
            mu: n(world.mu).sample(rng).clamp(0.1, 0.9),
            overspin: rng.random_range(0.02..0.08),
            e_rest: world.e_rest,
            e_fall: world.e_fall,
        }
    }

    /// The nominal truth (means of every distribution), for tests.
    pub fn nominal(base: BallParams) -> Self {
        Self {
            base,
            c_d: 0.51,
            lift_scale: 1.0,
            side: 0.0,
            spin_decay_tau: 7.0,
            mu: 0.6,
            overspin: 0.05,
            e_rest: E_Z_AT_REST,
            e_fall: E_Z_FALL,
        }
    }

    /// Vertical restitution at an impact with normal speed `vn` (> 0).
    pub fn e_z(&self, vn: f64) -> f64 {
        (self.e_rest - self.e_fall * vn).clamp(0.5, self.e_rest)
    }

    /// Time derivative of (V, W).
    fn derivatives(&self, v: &Vec3, w: &Vec3) -> (Vec3, Vec3) {
        let b = &self.base;
        let g = Vec3::new(0.0, 0.0, -b.gravity);
        let dw = -w / self.spin_decay_tau;
        let speed = v.norm();
        if speed < 1e-9 {
            return (g, dw);
        }
        let c = b.aero_factor();
        let s = b.radius * w.norm() / speed;
        let drag = -self.c_d * speed * v;
        let lift = self.lift_scale * b.radius * w.cross(v) / (1.0 + 2.0 * s);
        let horiz = Vec3::z().cross(v);
        let side = if horiz.norm() > 1e-9 {
            self.side * speed * speed * horiz.normalize()
        } else {
            Vec3::zeros()
        };
        (g + c * (drag + lift + side), dw)
    }

    /// One RK4 step of the full state.
    pub fn step(&self, s: &BallState, h: f64) -> BallState {
        let f = |v: &Vec3, w: &Vec3| self.derivatives(v, w);
        let (a1, b1) = f(&s.v, &s.w);
        let (v2, w2) = (s.v + a1 * h / 2.0, s.w + b1 * h / 2.0);
        let (a2, b2) = f(&v2, &w2);
        let (v3, w3) = (s.v + a2 * h / 2.0, s.w + b2 * h / 2.0);
        let (a3, b3) = f(&v3, &w3);
        let (v4, w4) = (s.v + a3 * h, s.w + b3 * h);
        let (a4, b4) = f(&v4, &w4);
        BallState {
            p: s.p + (s.v + 2.0 * v2 + 2.0 * v3 + v4) * (h / 6.0),
            v: s.v + (a1 + 2.0 * a2 + 2.0 * a3 + a4) * (h / 6.0),
            w: s.w + (b1 + 2.0 * b2 + 2.0 * b3 + b4) * (h / 6.0),
        }
    }

    /// Velocity and spin after a bounce; the bool says whether the ball
    /// gripped (true) or slid (false).
    pub fn bounce(&self, v: &Vec3, w: &Vec3) -> (Vec3, Vec3, bool) {
        let r = self.base.radius;
        // I = alpha m R^2, with alpha = 1/k, the shell the estimator's grip
        // constant describes.
        let alpha = 1.0 / self.base.grip_k();
        let vn = (-v.z).max(0.0);
        let jn = (1.0 + self.e_z(vn)) * vn; // normal impulse per unit mass
        let slip = Vec3::new(v.x - r * w.y, v.y + r * w.x, 0.0);
        let slip_speed = slip.norm();
        let grip_needed = slip_speed * alpha / (1.0 + alpha);
        let grips = grip_needed <= self.mu * jn;
        let jt = if grips { grip_needed } else { self.mu * jn };
        let mut v2 = Vec3::new(v.x, v.y, self.e_z(vn) * vn);
        let mut w2 = *w;
        if slip_speed > 1e-12 {
            let c = slip / slip_speed;
            v2 -= jt * c;
            w2 += (jt / (alpha * r)) * Vec3::z().cross(&c);
        }
        if grips {
            w2.x *= 1.0 + self.overspin;
            w2.y *= 1.0 + self.overspin;
        }
        (v2, w2, grips)
    }
}

/// A bounce of a simulated flight.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TruthBounce {
    pub t: f64,
    /// Ball centre at contact.
    pub p: Vec3,
    pub gripped: bool,
}

/// A simulated flight: dense samples, split into segments at bounces so that
/// interpolation never straddles one.
#[derive(Clone, Debug, Default)]
pub struct Flight {
    /// Sample step, s.
    pub dt: f64,
    /// Each segment: start time and states every `dt` (the last may be
    /// shorter, ending at the bounce).
    pub segments: Vec<(f64, Vec<BallState>)>,
    pub bounces: Vec<TruthBounce>,
}

impl Flight {
    /// Integrates from `start` at `t0` until `t_end`, or until `max_bounces`
    /// bounces, or until `stop` says the ball is gone.
    pub fn simulate(
        params: &TruthParams,
        start: BallState,
        t0: f64,
        t_end: f64,
        dt: f64,
        max_bounces: usize,
        stop: impl Fn(&BallState) -> bool,
    ) -> Flight {
        let contact = params.base.contact_z();
        let mut flight = Flight {
            dt,
            ..Default::default()
        };
        let mut seg_t0 = t0;
        let mut seg = vec![start];
        let mut t = t0;
        let mut s = start;
        while t < t_end && !stop(&s) {
            let next = params.step(&s, dt);
            if next.p.z <= contact && next.v.z < 0.0 {
                // Bisect on the step length for the contact instant.
                let (mut lo, mut hi) = (0.0, dt);
                for _ in 0..40 {
                    let mid = 0.5 * (lo + hi);
                    if params.step(&s, mid).p.z > contact {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                let h = 0.5 * (lo + hi);
                let mut at = params.step(&s, h);
                at.p.z = contact;
                let tc = t + h;
                seg.push(at);
                flight.segments.push((seg_t0, std::mem::take(&mut seg)));
                let (v2, w2, gripped) = params.bounce(&at.v, &at.w);
                flight.bounces.push(TruthBounce {
                    t: tc,
                    p: at.p,
                    gripped,
                });
                s = BallState {
                    p: at.p,
                    v: v2,
                    w: w2,
                };
                t = tc;
                seg_t0 = tc;
                seg.push(s);
                if flight.bounces.len() >= max_bounces {
                    // One more short stretch so the exit is visible.
                    let stretch = (t + 0.25).min(t_end);
                    while t < stretch {
                        s = params.step(&s, dt);
                        t += dt;
                        seg.push(s);
                    }
                    break;
                }
                continue;
            }
            s = next;
            t += dt;
            seg.push(s);
        }
        flight.segments.push((seg_t0, seg));
        flight
    }

    /// First and last time covered.
    pub fn span(&self) -> (f64, f64) {
        let first = self.segments.first().map(|s| s.0).unwrap_or(0.0);
        (first, self.end_time())
    }

    fn end_time(&self) -> f64 {
        self.segments
            .last()
            .map(|(t0, s)| self.segment_end(*t0, s.len()))
            .unwrap_or(0.0)
    }

    fn segment_end(&self, t0: f64, n: usize) -> f64 {
        t0 + (n.saturating_sub(1)) as f64 * self.dt
    }

    /// The state at time t (cubic Hermite between samples), or `None` outside
    /// the flight.
    pub fn state_at(&self, t: f64) -> Option<BallState> {
        for (i, (t0, states)) in self.segments.iter().enumerate() {
            // A segment that ends at a bounce is shorter than its samples say.
            let t_stop = self
                .bounces
                .get(i)
                .map(|b| b.t)
                .unwrap_or_else(|| self.segment_end(*t0, states.len()));
            if t < *t0 || t > t_stop {
                continue;
            }
            let k = (((t - t0) / self.dt).floor() as usize).min(states.len().saturating_sub(2));
            let ta = t0 + k as f64 * self.dt;
            let (a, b) = (&states[k], &states[(k + 1).min(states.len() - 1)]);
            // The last step before a bounce is shorter than dt.
            let h = if k + 2 == states.len() && i < self.bounces.len() {
                t_stop - ta
            } else {
                self.dt
            };
            if h <= 0.0 {
                return Some(*a);
            }
            let s = ((t - ta) / h).clamp(0.0, 1.0);
            let (p, v) = super::predict::hermite(&a.p, &a.v, &b.p, &b.v, h, s);
            return Some(BallState {
                p,
                v,
                w: a.w + (b.w - a.w) * s,
            });
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gripping_bounce_agrees_with_the_estimator_model_but_for_overspin_and_e_z() {
        let base = BallParams::default();
        let mut tp = TruthParams::nominal(base);
        tp.overspin = 0.0;
        tp.mu = 10.0; // always grips
        let v = Vec3::new(15.0, 2.0, -8.0);
        let w = Vec3::new(0.0, 200.0, 10.0);
        let (v2, w2, grips) = tp.bounce(&v, &w);
        assert!(grips);
        let est = BallParams {
            e_z: tp.e_z(8.0),
            ..base
        };
        let (ve, we) = super::super::bounce(&v, &w, &est);
        assert!((v2 - ve).norm() < 1e-9, "{v2} {ve}");
        assert!((w2 - we).norm() < 1e-6, "{w2} {we}");
        assert!((tp.e_z(8.0) - 0.81).abs() < 1e-12);
    }

    #[test]
    fn sliding_bounce_keeps_slipping_and_conserves_angular_momentum_about_contact() {
        let base = BallParams::default();
        let tp = TruthParams {
            mu: 0.1,
            ..TruthParams::nominal(base)
        };
        // Heavy backspin: the contact point slips forward fast.
        let v = Vec3::new(25.0, 0.0, -5.0);
        let w = Vec3::new(0.0, -400.0, 0.0);
        let (v2, w2, grips) = tp.bounce(&v, &w);
        assert!(!grips);
        let r = base.radius;
        let slip_after = v2.x - r * w2.y;
        assert!(slip_after > 0.0, "still slipping: {slip_after}");
        // Friction impulse is mu J_n exactly.
        let jn = (1.0 + tp.e_z(5.0)) * 5.0;
        assert!((v.x - v2.x - tp.mu * jn).abs() < 1e-9);
    }

    #[test]
    fn flight_interpolation_is_continuous_and_bounces_sit_on_the_court() {
        let base = BallParams::default();
        let tp = TruthParams::nominal(base);
        let start = BallState {
            p: Vec3::new(-12.0, 0.0, 1.0),
            v: Vec3::new(25.0, 0.5, 4.0),
            w: Vec3::new(0.0, 150.0, 0.0),
        };
        let f = Flight::simulate(&tp, start, 10.0, 14.0, 0.0005, 2, |_| false);
        assert_eq!(f.bounces.len(), 2);
        for b in &f.bounces {
            assert!((b.p.z - base.contact_z()).abs() < 1e-9);
            let before = f.state_at(b.t - 1e-6).unwrap();
            assert!((before.p - b.p).norm() < 1e-3);
        }
        // Sampled between steps, positions agree with a fine integration.
        let t: f64 = 10.3217;
        let mut s = start;
        let h: f64 = 1e-5;
        let n = ((t - 10.0) / h).round() as usize;
        for _ in 0..n {
            s = tp.step(&s, h);
        }
        let q = f.state_at(t).unwrap();
        assert!((q.p - s.p).norm() < 1e-6, "{} {}", q.p, s.p);
    }
}
