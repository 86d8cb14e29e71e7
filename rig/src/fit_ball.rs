//! `ballrig fit-ball`: the ball's and the court's constants estimated from
//! sessions' own detections (never their truth topics).
//!
//! Each session is tracked (the factor graph, fast), each long flight
//! smoothed again in batch with the bounce factor loosened to nearly
//! nothing ([`LOOSE_BOUNCE_V`], [`LOOSE_BOUNCE_W`]), so that the states
//! after a bounce are the detections' and not the model's; a bounce is
//! used with [`MIN_SIDE_STATES`] on each side. Then:
//! - restitution: per bounce, e = V_z' / -V_z at the contact (gravity
//!   carried over the straddle); least squares of e = e0 - e1 v_n, once
//!   more without residuals beyond [`OUTLIER_SIGMAS`];
//! - friction: per first bounce, the horizontal impulse over the normal
//!   one, r = |dV_xy| / J_n; it slid when it needed over [`MIN_NEEDED`]
//!   J_n to stop its contact point's slip (from the spin before it) and
//!   got less than [`SLID_BELOW`] of that; mu is the mean r of those;
//! - drag: along the velocity the lift and any side force vanish, so
//!   a . V/|V| + g V_z/|V| = -c C_D |V|^2 over the smoothed flights, by
//!   least squares.
//!
//! A value is kept only where its standard error is under the prior's
//! sigma. The lift scale is carried from the prior ball: the spin that
//! would measure it is estimated from the same curvature.

use crate::ball::{Ball, BounceKind, Value};
use crate::replay::{collect_tracks, ReplayOptions};
use ballrig_estimator::camera::by_id;
use ballrig_estimator::fg::batch::{self, BatchConfig};
use ballrig_estimator::physics::{time_to_contact, Vec3};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// The bounce factor's velocity sigma while fitting, m/s: ten times a
/// bounce's typical change of 1-2 m/s in the model's error, so the
/// factor leaves the states after it to the detections.
pub const LOOSE_BOUNCE_V: f64 = 20.0;
/// Its spin sigma while fitting, rad/s.
pub const LOOSE_BOUNCE_W: f64 = 5000.0;
/// A bounce slid when its horizontal impulse is below this fraction of
/// the grip impulse (a gripping one gets all of it, up to the estimate's
/// noise).
pub const SLID_BELOW: f64 = 0.8;
/// Flights shorter than this many states are not used (too short to fix
/// a bounce's states on both sides).
pub const MIN_STATES: usize = 200;
/// Bounces needed for the restitution law.
pub const MIN_BOUNCES: usize = 5;
/// States on each side of a bounce for it to be used: ~60 ms of the
/// ball at six cameras, enough to fix its velocity there.
pub const MIN_SIDE_STATES: usize = 60;
/// A bounce needing less than this tangential impulse, in normal
/// impulses, to grip grips on any court (hard courts' mu is 0.5-0.8,
/// ITF): it says nothing about mu.
pub const MIN_NEEDED: f64 = 0.3;
/// Sliding bounces needed for mu.
pub const MIN_SLID: usize = 3;
/// Residuals beyond this many robust sigmas (1.4826 MAD) are dropped from
/// the restitution fit (a bounce at a track's end, its far side short).
pub const OUTLIER_SIGMAS: f64 = 3.0;

/// One bounce as the detections saw it.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct SeenBounce {
    pub session: usize,
    pub t: f64,
    /// 1 for a flight's first bounce, 2 for its second.
    pub index: u8,
    /// Normal speed before, m/s.
    pub vn: f64,
    pub e: f64,
    /// Horizontal impulse over the normal impulse.
    pub ratio: f64,
    /// Horizontal impulse over the grip impulse.
    pub of_grip: f64,
    pub slid: bool,
    /// Dropped from the restitution fit as an outlier.
    pub outlier: bool,
}

/// What was fitted, with standard errors and residuals.
#[derive(Clone, Debug, Serialize)]
pub struct Fit {
    pub sessions: Vec<String>,
    pub flights: usize,
    pub bounces: Vec<SeenBounce>,
    /// (value, standard error, RMS residual) where determined.
    pub e0_e1: Option<([f64; 2], [f64; 2], f64)>,
    pub mu: Option<(f64, f64, f64)>,
    pub c_d: Option<(f64, f64, f64)>,
    /// What could not be determined, and why.
    pub refused: Vec<(String, String)>,
}

/// Fits the constants from `sessions`; the values it cannot determine keep
/// `prior`'s and are listed in `refused`.
pub fn fit(sessions: &[PathBuf], prior: &Ball) -> anyhow::Result<(Fit, Ball)> {
    let mut bounces = Vec::new();
    let mut drag = (0.0, 0.0, Vec::new());
    let mut flights = 0;
    for (si, s) in sessions.iter().enumerate() {
        flights += observe(si, s, prior, &mut bounces, &mut drag)?;
    }
    let mut refused = Vec::new();
    let e0_e1 = restitution(&mut bounces, &mut refused);
    let mu = friction(&bounces, &mut refused);
    let c_d = (drag.1 > 0.0).then(|| {
        let c = drag.0 / drag.1;
        let n = drag.2.len() as f64;
        let rms = (drag
            .2
            .iter()
            .map(|(y, x): &(f64, f64)| (y - c * x).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        // Residuals of successive states are correlated over the smoother's
        // span; the standard error counts one per flight, not per state.
        let se = rms / drag.1.sqrt() * (n / flights.max(1) as f64).sqrt();
        (c, se, rms)
    });
    if c_d.is_none() {
        refused.push((
            "drag_coefficient".into(),
            "no flight long enough to fit".into(),
        ));
    }
    let names = sessions
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>();
    let fitted = |v: f64, se: f64, what: &str| Value {
        value: round(v),
        sigma: round(se),
        source: Some(format!("ballrig fit-ball {} ({what})", names.join(" "))),
    };
    let mut ball = prior.clone();
    let kept = bounces.iter().filter(|b| !b.outlier).count();
    if let Some(([e0, e1], [s0, s1], _)) = e0_e1 {
        if better_than_prior("restitution_e0", s0, &prior.restitution_e0, &mut refused) {
            ball.restitution_e0 = fitted(e0, s0, &format!("{kept} bounces"));
        }
        if better_than_prior("restitution_e1", s1, &prior.restitution_e1, &mut refused) {
            ball.restitution_e1 = fitted(e1, s1, &format!("{kept} bounces"));
        }
    }
    if let Some((m, se, _)) = mu {
        let n = bounces.iter().filter(|b| b.slid).count();
        if better_than_prior("friction", se, &prior.friction, &mut refused) {
            ball.friction = fitted(m, se, &format!("{n} first bounces that slid"));
        }
    }
    if let Some((c, se, _)) = c_d {
        if better_than_prior(
            "drag_coefficient",
            se,
            &prior.drag_coefficient,
            &mut refused,
        ) {
            ball.drag_coefficient = fitted(c, se, &format!("{flights} flights"));
        }
    }
    // A fitted value outside its constant's physical range (e0 1.049 from
    // a few bounces) is not determined: named, the prior's kept. The
    // restitution law's two constants are fitted together and go together.
    for _ in 0..ball.values().len() {
        let Some((key, why)) = ball.refusal() else {
            break;
        };
        let keys: &[&str] = match key {
            "restitution_e0" | "restitution_e1" => &["restitution_e0", "restitution_e1"],
            k => &[k][..],
        };
        for &k in keys {
            ball.set(k, prior.get(k).clone());
            refused.retain(|(r, _)| r != k);
            refused.push((
                k.into(),
                format!(
                    "the fit is outside the physical range ({key}: {why}); the prior's value kept"
                ),
            ));
        }
    }
    let fit = Fit {
        sessions: names,
        flights,
        bounces,
        e0_e1,
        mu,
        c_d,
        refused,
    };
    Ok((fit, ball))
}

fn round(x: f64) -> f64 {
    (x * 1e5).round() / 1e5
}

/// Tracks one session, smooths its flights loosely, collects its bounces and
/// the drag terms; returns the flights used.
fn observe(
    si: usize,
    session: &Path,
    prior: &Ball,
    bounces: &mut Vec<SeenBounce>,
    drag: &mut (f64, f64, Vec<(f64, f64)>),
) -> anyhow::Result<usize> {
    let opts = ReplayOptions::with_bounce(session, BounceKind::Slip);
    let (_, tracks, cams) = collect_tracks(&opts)?;
    let all = by_id(&cams);
    let mut model = opts.fg.model;
    model.params = prior.params(BounceKind::Slip);
    model.bounce_sigma_v = LOOSE_BOUNCE_V;
    model.bounce_sigma_w = LOOSE_BOUNCE_W;
    let p = model.params;
    let g = p.gravity;
    let c = p.aero_factor();
    let a = {
        let alpha = 1.0 / p.grip_k();
        alpha / (1.0 + alpha)
    };
    let mut used = 0;
    for tr in tracks.iter().filter(|t| t.nodes.len() >= MIN_STATES) {
        let Ok(b) = batch::solve(
            &tr.nodes,
            tr.spins,
            &all,
            &model,
            tr.spin_mean,
            tr.spin_sigma,
            &BatchConfig::default(),
        ) else {
            continue;
        };
        used += 1;
        let mut per_seg = [0usize; 3];
        for n in &b.nodes {
            per_seg[n.seg as usize] += 1;
        }
        for w in b.nodes.windows(2) {
            let (n0, n1) = (&w[0], &w[1]);
            let dt = n1.t - n0.t;
            if dt <= 0.0 {
                continue;
            }
            if n1.seg == n0.seg {
                let v = n0.v().lerp(&n1.v(), 0.5);
                let speed = v.norm();
                if speed < 5.0 {
                    continue;
                }
                let acc = (n1.v() - n0.v()) / dt;
                let y = -(acc.dot(&v) / speed + g * v.z / speed);
                let x = c * speed * speed;
                drag.0 += x * y;
                drag.1 += x * x;
                drag.2.push((y, x));
                continue;
            }
            // A bounce between n0 and n1: carry each side to the contact.
            let (s0, s1) = (n0.seg as usize, n1.seg as usize);
            if per_seg[s0] < MIN_SIDE_STATES || per_seg[s1] < MIN_SIDE_STATES {
                continue;
            }
            let tau1 = time_to_contact(&n0.l(), &n0.v(), dt, &p).clamp(0.0, dt);
            let before = n0.v() - Vec3::new(0.0, 0.0, g * tau1);
            let after = n1.v() + Vec3::new(0.0, 0.0, g * (dt - tau1));
            let vn = -before.z;
            if vn <= 0.5 || after.z <= 0.0 {
                continue;
            }
            let jn = after.z - before.z;
            let dv = (after - before).xy().norm();
            let wb = b.spins[n0.seg as usize];
            let slip = Vec3::new(before.x - p.radius * wb.y, before.y + p.radius * wb.x, 0.0);
            let grip = a * slip.norm();
            let of_grip = if grip > 0.0 { dv / grip } else { f64::INFINITY };
            let need = grip / jn;
            bounces.push(SeenBounce {
                session: si,
                t: n1.t,
                index: n1.seg,
                vn,
                e: after.z / vn,
                ratio: dv / jn,
                of_grip,
                // Only a first bounce: the spin before a second one is
                // the short arc's between them, too loose for its slip.
                slid: n1.seg == 1 && need > MIN_NEEDED && of_grip < SLID_BELOW,
                outlier: false,
            });
        }
    }
    Ok(used)
}

/// e = e0 - e1 v_n by least squares, once more without the outliers of
/// the first: values, standard errors, RMS. Marks the outliers.
fn restitution(
    b: &mut [SeenBounce],
    refused: &mut Vec<(String, String)>,
) -> Option<([f64; 2], [f64; 2], f64)> {
    let line = |b: &[SeenBounce]| -> Option<([f64; 2], [f64; 2], f64)> {
        let k: Vec<&SeenBounce> = b.iter().filter(|b| !b.outlier).collect();
        let nf = k.len() as f64;
        if k.len() < MIN_BOUNCES {
            return None;
        }
        let mx = k.iter().map(|b| b.vn).sum::<f64>() / nf;
        let my = k.iter().map(|b| b.e).sum::<f64>() / nf;
        let sxx = k.iter().map(|b| (b.vn - mx).powi(2)).sum::<f64>();
        let sxy = k.iter().map(|b| (b.vn - mx) * (b.e - my)).sum::<f64>();
        if sxx <= 0.0 {
            return None;
        }
        let slope = sxy / sxx;
        let e0 = my - slope * mx;
        let res: f64 = k.iter().map(|b| (b.e - e0 - slope * b.vn).powi(2)).sum();
        let s2 = res / (nf - 2.0).max(1.0);
        let se = [(s2 * (1.0 / nf + mx * mx / sxx)).sqrt(), (s2 / sxx).sqrt()];
        Some(([e0, -slope], se, (res / nf).sqrt()))
    };
    let Some(([e0, e1], _, _)) = line(b) else {
        for k in ["restitution_e0", "restitution_e1"] {
            refused.push((
                k.into(),
                format!("{} bounces seen, {MIN_BOUNCES} needed", b.len()),
            ));
        }
        return None;
    };
    let mut res: Vec<f64> = b.iter().map(|b| (b.e - (e0 - e1 * b.vn)).abs()).collect();
    res.sort_by(f64::total_cmp);
    let sigma = 1.4826 * res[res.len() / 2];
    for x in b.iter_mut() {
        x.outlier = (x.e - (e0 - e1 * x.vn)).abs() > OUTLIER_SIGMAS * sigma;
    }
    line(b)
}

/// mu from the first bounces that slid: mean, standard error, RMS about it.
fn friction(b: &[SeenBounce], refused: &mut Vec<(String, String)>) -> Option<(f64, f64, f64)> {
    let slid: Vec<f64> = b.iter().filter(|b| b.slid).map(|b| b.ratio).collect();
    let n = slid.len();
    if n < MIN_SLID {
        refused.push((
            "friction".into(),
            format!(
                "{n} of {} first bounces slid (needed over {MIN_NEEDED} J_n to grip and got under {SLID_BELOW} of it), {MIN_SLID} needed: a bounce that grips says only that mu is above its ratio",
                b.iter().filter(|b| b.index == 1).count()
            ),
        ));
        return None;
    }
    let nf = n as f64;
    let m = slid.iter().sum::<f64>() / nf;
    let rms = (slid.iter().map(|r| (r - m).powi(2)).sum::<f64>() / nf).sqrt();
    Some((m, rms / (nf - 1.0).max(1.0).sqrt(), rms))
}

/// Keeps a fitted value only where the data know it better than the prior
/// does (its standard error under the prior's sigma).
fn better_than_prior(
    key: &str,
    se: f64,
    prior: &Value,
    refused: &mut Vec<(String, String)>,
) -> bool {
    if se < prior.sigma {
        return true;
    }
    refused.push((
        key.into(),
        format!(
            "standard error {se:.4} is not under the prior's sigma {}",
            prior.sigma
        ),
    ));
    false
}

/// The ball file's text (the form of fixtures/ball.toml).
pub fn to_toml(ball: &Ball) -> String {
    let mut s = String::from("# A ballrig ball file, written by `ballrig fit-ball`.\n");
    for (key, v) in ball.values() {
        s += &format!("\n[{key}]\nvalue = {:?}\nsigma = {:?}\n", v.value, v.sigma);
        if let Some(src) = &v.source {
            s += &format!(
                "source = {}\n",
                serde_json::to_string(src).expect("a string")
            );
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_written_ball_file_reads_back_as_the_same_ball() {
        let mut b = Ball::built_in();
        b.friction = Value {
            value: 0.5675,
            sigma: 0.0282,
            source: Some("ballrig fit-ball \"a\\b\".mcap".into()),
        };
        assert_eq!(Ball::parse("x.toml", &to_toml(&b)).unwrap(), b);
    }
}
