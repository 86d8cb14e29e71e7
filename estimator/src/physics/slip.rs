//! The friction-limited bounce: the ball grips when the impulse that stops
//! its contact point's slip is within mu times the normal impulse, and
//! slides through the contact otherwise (the paper's grip-only bounce is
//! its limit mu -> infinity).
//!
//! Per unit mass, with the normal speed vn = -V_z and the contact point's
//! slip s = (V_x - R W_y, V_y + R W_x):
//!   J_n = (1 + e(vn)) vn,           e(vn) = e_0 - e_1 vn
//!   J_t = -f s,                     f = a min(1, mu J_n / (a |s|)),  a = alpha / (1 + alpha)
//!   V' = (V_x + J_tx, V_y + J_ty, e(vn) vn)
//!   W' = W + (J_ty, -J_tx, 0) / (alpha R)
//! with I = alpha m R^2. Gripping (f = a) the contact point leaves at rest:
//! the paper's bounce with k = 1 / alpha. The min is smoothed,
//! min(1, u) ~ (1 + u - sqrt((u - 1)^2 + delta^2)) / 2, so Gauss-Newton sees
//! a map with continuous Jacobians across the switch; delta
//! ([`SlipBounce::smooth`]) is the width of the blend in units of the grip
//! impulse.

use super::{BallParams, Mat3, Vec3};

/// The court's and the ball's bounce constants (the radius R and the
/// moment-of-inertia ratio alpha = 1 / k, the paper's grip constant, come
/// from [`BallParams`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SlipBounce {
    /// Normal restitution at zero normal speed, e_0.
    pub e0: f64,
    /// Its fall with normal speed, e_1 (per m/s).
    pub e1: f64,
    /// Court friction mu.
    pub mu: f64,
    /// Width of the grip/slide blend, as a fraction of the grip impulse.
    pub smooth: f64,
}

/// The blend's width: 2 % of the grip impulse (the switch blurred over
/// a few cm/s of slip on a 20 m/s ball).
pub const SLIP_SMOOTH: f64 = 0.02;

/// d(V', W') / d(V, W), as [`super::BounceJacobians`].
pub use super::BounceJacobians as SlipJacobians;

impl SlipBounce {
    /// The constants a factor graph can learn, c = (e_0, e_1, mu).
    pub fn constants(&self) -> Vec3 {
        Vec3::new(self.e0, self.e1, self.mu)
    }

    /// This bounce with the constants c = (e_0, e_1, mu).
    pub fn with_constants(&self, c: &Vec3) -> Self {
        Self {
            e0: c[0],
            e1: c[1],
            mu: c[2],
            smooth: self.smooth,
        }
    }

    /// Restitution at normal speed vn.
    pub fn e(&self, vn: f64) -> f64 {
        self.e0 - self.e1 * vn
    }

    /// The smoothed min(1, u) and its derivative.
    fn soft_min1(&self, u: f64) -> (f64, f64) {
        let d = u - 1.0;
        let q = (d * d + self.smooth * self.smooth).sqrt();
        // 1 + (d - q) / 2, written without cancellation for large u.
        let m = if d > 0.0 {
            1.0 - self.smooth * self.smooth / (2.0 * (d + q))
        } else {
            1.0 + 0.5 * (d - q)
        };
        (m, 0.5 * (1.0 - d / q))
    }

    /// Velocity and spin just after the bounce, and whether the ball
    /// gripped (its slip impulse within the friction limit).
    pub fn apply(&self, v: &Vec3, w: &Vec3, ball: &BallParams) -> (Vec3, Vec3, bool) {
        let (v2, w2, grips, _) = self.eval(v, w, ball, false);
        (v2, w2, grips)
    }

    /// [`Self::apply`] with its Jacobians.
    pub fn jacobians(&self, v: &Vec3, w: &Vec3, ball: &BallParams) -> SlipJacobians {
        self.eval(v, w, ball, true).3.expect("asked for")
    }

    fn eval(
        &self,
        v: &Vec3,
        w: &Vec3,
        ball: &BallParams,
        jac: bool,
    ) -> (Vec3, Vec3, bool, Option<SlipJacobians>) {
        let r = ball.radius;
        let alpha = 1.0 / ball.grip_k();
        let a = alpha / (1.0 + alpha);
        let vn = -v.z;
        let e = self.e(vn);
        let jn = (1.0 + e) * vn;
        // d jn / d V_z = -(1 + e - e_1 vn).
        let djn_dvz = -(1.0 + e - self.e1 * vn);
        let s = [v.x - r * w.y, v.y + r * w.x];
        let sn = s[0].hypot(s[1]);
        // f = a soft_min(u), u = mu jn / (a |s|); at |s| = 0 the ball grips.
        let (f, df_dsn, df_djn, df_dmu, grips) = if sn < 1e-12 {
            (a, 0.0, 0.0, 0.0, true)
        } else {
            let u = self.mu * jn / (a * sn);
            let (m, dm) = self.soft_min1(u);
            (
                a * m,
                -a * dm * u / sn,
                dm * self.mu / sn,
                dm * jn / sn,
                u >= 1.0,
            )
        };
        let jt = [-f * s[0], -f * s[1]];
        let v2 = Vec3::new(v.x + jt[0], v.y + jt[1], e * vn);
        let k = 1.0 / (alpha * r);
        let w2 = Vec3::new(w.x + k * jt[1], w.y - k * jt[0], w.z);
        if !jac {
            return (v2, w2, grips, None);
        }
        // d J_t / d s (2x2) and d J_t / d jn (2x1).
        let unit = if sn > 0.0 {
            [s[0] / sn, s[1] / sn]
        } else {
            [0.0, 0.0]
        };
        let mut djt_ds = [[0.0; 2]; 2];
        for (i, row) in djt_ds.iter_mut().enumerate() {
            for (j, x) in row.iter_mut().enumerate() {
                let id = if i == j { 1.0 } else { 0.0 };
                *x = -f * id - s[i] * df_dsn * unit[j];
            }
        }
        let djt_djn = [-s[0] * df_djn, -s[1] * df_djn];
        // s = (V_x - R W_y, V_y + R W_x): d s / d V and d s / d W.
        let ds_dv = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let ds_dw = [[0.0, -r, 0.0], [r, 0.0, 0.0]];
        let mut djt_dv = [[0.0; 3]; 2];
        let mut djt_dw = [[0.0; 3]; 2];
        for i in 0..2 {
            for c in 0..3 {
                for j in 0..2 {
                    djt_dv[i][c] += djt_ds[i][j] * ds_dv[j][c];
                    djt_dw[i][c] += djt_ds[i][j] * ds_dw[j][c];
                }
            }
            djt_dv[i][2] += djt_djn[i] * djn_dvz;
        }
        let mut dv_dv = Mat3::zeros();
        let mut dv_dw = Mat3::zeros();
        let mut dw_dv = Mat3::zeros();
        let mut dw_dw = Mat3::identity();
        for c in 0..3 {
            for i in 0..2 {
                dv_dv[(i, c)] = djt_dv[i][c];
                dv_dw[(i, c)] = djt_dw[i][c];
            }
            // W'_x = W_x + k J_ty, W'_y = W_y - k J_tx.
            dw_dv[(0, c)] = k * djt_dv[1][c];
            dw_dv[(1, c)] = -k * djt_dv[0][c];
            dw_dw[(0, c)] += k * djt_dw[1][c];
            dw_dw[(1, c)] -= k * djt_dw[0][c];
        }
        dv_dv[(0, 0)] += 1.0;
        dv_dv[(1, 1)] += 1.0;
        // V'_z = e(vn) vn, vn = -V_z: d/dV_z = -(e - e_1 vn).
        dv_dv[(2, 2)] = -(e - self.e1 * vn);
        // The court's constants c = (e_0, e_1, mu): d e / d c = (1, -vn, 0),
        // so d jn / d c = vn (1, -vn, 0), and f moves with jn and mu.
        let de_dc = [1.0, -vn, 0.0];
        let df_dc = [df_djn * vn * de_dc[0], df_djn * vn * de_dc[1], df_dmu];
        let mut dv_dc = Mat3::zeros();
        let mut dw_dc = Mat3::zeros();
        for c in 0..3 {
            let djt = [-s[0] * df_dc[c], -s[1] * df_dc[c]];
            dv_dc[(0, c)] = djt[0];
            dv_dc[(1, c)] = djt[1];
            dv_dc[(2, c)] = vn * de_dc[c];
            dw_dc[(0, c)] = k * djt[1];
            dw_dc[(1, c)] = -k * djt[0];
        }
        (
            v2,
            w2,
            grips,
            Some(SlipJacobians {
                dv_dv,
                dv_dw,
                dw_dv,
                dw_dw,
                dv_dc,
                dw_dc,
            }),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fd::{assert_close3, jacobian3, SMOOTH};
    use crate::physics::{bounce, BallParams};

    fn court(mu: f64) -> SlipBounce {
        SlipBounce {
            e0: 0.95,
            e1: 0.0175,
            mu,
            smooth: SLIP_SMOOTH,
        }
    }

    #[test]
    fn with_friction_enough_it_is_the_papers_grip_bounce() {
        let p = BallParams::default();
        let c = court(1e6);
        let r = p.radius;
        let v = Vec3::new(18.0, -2.0, -7.0);
        let w = Vec3::new(30.0, 250.0, -40.0);
        let (v2, w2, grips) = c.apply(&v, &w, &p);
        let (pv, pw) = bounce(&v, &w, &p);
        assert!(grips);
        assert!((v2.xy() - pv.xy()).norm() < 1e-9, "{v2:?} vs {pv:?}");
        assert!((w2 - pw).norm() < 1e-6, "{w2:?} vs {pw:?}");
        // It leaves rolling: the contact point at rest.
        assert!((v2.x - r * w2.y).abs() < 1e-9 && (v2.y + r * w2.x).abs() < 1e-9);
        assert!((v2.z - c.e(7.0) * 7.0).abs() < 1e-12);
    }

    #[test]
    fn a_fast_flat_ball_slides_and_keeps_some_slip() {
        // 25 m/s along the court, 4 m/s down, no spin: stopping the slip
        // would take more than mu times the normal impulse.
        let c = court(0.6);
        let p = BallParams::default();
        let (r, alpha) = (p.radius, 1.0 / p.grip_k());
        let (v, w) = (Vec3::new(25.0, 0.0, -4.0), Vec3::zeros());
        let (v2, w2, grips) = c.apply(&v, &w, &p);
        assert!(!grips);
        let jn = (1.0 + c.e(4.0)) * 4.0;
        assert!(
            ((v.x - v2.x) - c.mu * jn).abs() < 0.01 * c.mu * jn,
            "{v2:?}"
        );
        assert!(v2.x - r * w2.y > 1.0, "still slipping: {v2:?} {w2:?}");
        // Angular momentum about the contact point is kept by the friction
        // impulse: m R (V_x) ... per unit mass R V_x + alpha R^2 W_y.
        let l = |v: &Vec3, w: &Vec3| r * v.x + alpha * r * r * w.y;
        assert!((l(&v, &w) - l(&v2, &w2)).abs() < 1e-9);
    }

    #[test]
    fn jacobians_match_finite_differences_in_grip_in_slide_and_at_the_switch() {
        let c = court(0.6);
        let p = BallParams::default();
        let cases = [
            // Grip: topspin nearly rolling already.
            (Vec3::new(12.0, 1.0, -6.0), Vec3::new(-20.0, 330.0, 15.0)),
            // Slide: fast and flat.
            (Vec3::new(25.0, -3.0, -4.0), Vec3::new(10.0, 40.0, -30.0)),
        ];
        // At the switch: scale the slip until mu J_n = a |s|.
        let alpha = 1.0 / p.grip_k();
        let a = alpha / (1.0 + alpha);
        let vz = -5.0;
        let jn = (1.0 + c.e(5.0)) * 5.0;
        let at_switch = (Vec3::new(c.mu * jn / a, 0.0, vz), Vec3::zeros());
        for (v, w) in cases.into_iter().chain([at_switch]) {
            let j = c.jacobians(&v, &w, &p);
            let fv = |f: &dyn Fn(&Vec3, &Vec3) -> Vec3| {
                (jacobian3(|x| f(x, &w), &v), jacobian3(|x| f(&v, x), &w))
            };
            let (vv, vw) = fv(&|v, w| c.apply(v, w, &p).0);
            let (wv, ww) = fv(&|v, w| c.apply(v, w, &p).1);
            assert_close3(&j.dv_dv, &vv, SMOOTH, "dV'/dV");
            assert_close3(&j.dv_dw, &vw, SMOOTH, "dV'/dW");
            assert_close3(&j.dw_dv, &wv, SMOOTH, "dW'/dV");
            assert_close3(&j.dw_dw, &ww, SMOOTH, "dW'/dW");
            let at = |k: &Vec3| c.with_constants(k).apply(&v, &w, &p);
            let cv = jacobian3(|k| at(k).0, &c.constants());
            let cw = jacobian3(|k| at(k).1, &c.constants());
            assert_close3(&j.dv_dc, &cv, SMOOTH, "dV'/dc");
            assert_close3(&j.dw_dc, &cw, SMOOTH, "dW'/dc");
        }
    }
}
