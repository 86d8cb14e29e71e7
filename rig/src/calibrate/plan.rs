//! What `ballrig calibrate` decides from the data when it is not told:
//! whether the camera groups must be reconciled, how many rounds, and
//! whether to go on in the levelled world. Each rule is stated here and
//! its outcome is in the report.

use super::Loo;
use ballrig_estimator::camera::Camera;
use std::collections::BTreeMap;

/// How many rounds of resection and re-tracking.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rounds {
    /// Each phase until converged (`CONVERGED_REL`, at most `MAX_ROUNDS`),
    /// and another pass in the levelled world while levelling moves it
    /// (at most `MAX_PASSES`).
    Auto,
    /// Exactly this many, in one pass (the first half against the other
    /// cameras' views when reconciling).
    Fixed(usize),
}

/// Whether to resect against the other cameras' views first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Reconcile {
    /// By `RECONCILE_PX`.
    Auto,
    Always,
    Never,
}

/// Reconcile when the typical camera (the median over the cameras of
/// their leave-one-out medians with the recorded calibration) is further
/// than this from where the other cameras put the ball: then groups of
/// cameras disagree, and tracked flights carry one group's view, which
/// resection against them cannot undo. One camera off (a typical camera
/// still near the pixel noise) is what resection against the flights
/// mends. Measured: the real recording 77.5 px typical (57-171 px for
/// every camera with a residual); the default fixture with one camera
/// turned 2 deg and another moved 15 cm, 2.1 px typical (8.1 px for the
/// turned one).
pub const RECONCILE_PX: f64 = 10.0;

/// A phase has converged when a round improves the typical camera's
/// leave-one-out median by less than this fraction. Not the cameras'
/// movement: against the views, the priors alone hold the gauge, and the
/// cameras go on drifting together (0.8 deg and 0.45 m in a fourth round
/// on the real recording) long after the residuals stopped changing.
pub const CONVERGED_REL: f64 = 0.01;

/// At most this many rounds in a phase.
pub const MAX_ROUNDS: usize = 6;

/// Levelling that turned the world by more than this, or moved the court
/// by more than `LEVEL_M`, changes what the tracker sees (its court is z =
/// 0): the flights are tracked again in the levelled world and refined
/// there.
pub const LEVEL_DEG: f64 = 0.1;
pub const LEVEL_M: f64 = 0.01;

/// With `--time-offsets`, the joint adjustment's prior on each camera's
/// clock around the rounds' search (s): clocks are off by milliseconds
/// (the simulator's by 0.2 ms, a camera left unsynchronised by a few);
/// the prior only keeps a camera the flights hardly see from wandering.
pub const BUNDLE_CLOCK_PRIOR_S: f64 = 0.005;

/// With `--time-offsets`, the clocks are settled before any camera moves
/// (`Work::settle_clocks`): searched and the flights tracked again, until
/// no offset moves by more than this (s; the search's fine step is 0.05
/// ms), at most `CLOCK_SWEEPS` times.
pub const CLOCK_SETTLED_S: f64 = 0.0001;
pub const CLOCK_SWEEPS: usize = 4;

/// The world is turned to the court's fitted tilt only when the tilt is
/// more than this many standard errors from level (`geometry::slope_sigmas`,
/// the fit's own residuals as the noise); otherwise the court is taken as
/// level in the world as it stands, and only its height is moved. A tilt
/// the bounces do not resolve turns cameras 15-30 m away by centimetres
/// for nothing: with the true calibration of the default fixture the
/// bounces' plane is tilted 0.06-0.08 deg (1.6 standard errors) where the
/// simulated court is exactly level. The real recording's first pass asks
/// for 2.13 deg.
pub const TILT_SIGMAS: f64 = 3.0;

/// The horizontal position and heading of the whole rig, which neither
/// the ball (its physics is the same anywhere on a level court, in any
/// direction) nor the court plane sees, are taken from the recorded
/// calibration: the refined cameras are shifted and turned about z
/// together onto where the cameras that agree with the record were
/// recorded. A camera agrees when, with the pair of cameras that agree
/// best (least median distance over all), it is within the larger of 3
/// robust standard deviations and this (m) of its recorded centre: a few
/// times what the flights resolve a camera 15-30 m away to (1-3.5 cm on
/// the simulated fixture). A bumped camera does not pull the rig after it;
/// one moved by less than this pulls it by a fraction of that.
pub const GAUGE_AGREE_M: f64 = 0.05;

/// The decision and its reason.
pub fn reconcile(mode: Reconcile, before: &BTreeMap<u8, Loo>) -> (bool, String) {
    let mut medians: Vec<f64> = before.values().filter_map(|l| l.median).collect();
    medians.sort_by(f64::total_cmp);
    let typical = medians.get(medians.len() / 2).copied();
    let measured = match typical {
        Some(t) => format!(
            "the typical camera is {t:.1} px from the others' view with the recorded calibration ({} cameras measured; the rule's threshold {RECONCILE_PX} px)",
            medians.len()
        ),
        None => "no camera's leave-one-out residual could be measured".into(),
    };
    match mode {
        Reconcile::Always => (true, format!("asked for; {measured}")),
        Reconcile::Never => (false, format!("asked not to; {measured}")),
        Reconcile::Auto => (typical.is_some_and(|t| t > RECONCILE_PX), measured),
    }
}

/// How far the cameras moved between two calibrations: the largest
/// rotation (deg) and centre shift (m) over the cameras.
pub fn moved(a: &[Camera], b: &[Camera]) -> (f64, f64) {
    a.iter().zip(b).fold((0.0, 0.0), |(d, m), (x, y)| {
        (
            f64::max(d, x.rotation.angle_to(&y.rotation).to_degrees()),
            f64::max(m, (x.center - y.center).norm()),
        )
    })
}

/// The joint adjustment's prior on each pose, around the rounds' result
/// (std). It finishes the rounds, it does not redo them: with the rounds'
/// weak priors (5 deg, 0.5 m) the real recording's adjustment lowered its
/// cost by 7 % while moving the cameras 1.0-1.5 m and 1.2-1.3 deg together
/// along a direction the data hardly see (every flight in nearly one
/// vertical plane, the bounces along one line), and the leave-one-out got
/// worse (1.155 -> 1.267 px typical). Chosen among three tried there (5 deg
/// / 0.5 m, 0.2 deg / 2 cm, 0.05 deg / 5 mm: typical 1.267, 1.110, 1.135
/// px), so that recording's figure with it is not held-out evidence; the
/// simulated checks (tests/calibrate.rs) are.
pub const BUNDLE_PRIOR_DEG: f64 = 0.2;
pub const BUNDLE_PRIOR_M: f64 = 0.02;

/// The joint adjustment is undone where it made the typical camera worse
/// by more than this fraction: a change the rounds would call converged
/// (`CONVERGED_REL`) says nothing about the poses, and the adjustment is
/// the one estimate of everything at once. Undone at any loss, it was
/// undone for 0.001-0.002 px on sessions where it had found the clocks and
/// the rounds had not (training seed 9: 1.82 ms kept, 2.17 undone; the
/// default fixture's shots seen again, detection seed 17: 0.20 ms kept,
/// 0.91 undone); the real recording's adjustment with the rounds' weak
/// priors, 10 % worse, is still undone.
pub const BUNDLE_WORSE_REL: f64 = CONVERGED_REL;

/// Whether the joint adjustment is undone: it made the typical camera worse
/// by more than `BUNDLE_WORSE_REL` of what it was, or left nothing measured.
pub fn bundle_undone(before_px: f64, after_px: f64) -> bool {
    !matches!(
        after_px.partial_cmp(&(before_px * (1.0 + BUNDLE_WORSE_REL))),
        Some(std::cmp::Ordering::Less | std::cmp::Ordering::Equal)
    )
}

/// The least pixel noise the joint adjustment weighs detections by when it
/// measures theirs (px): a floor for sessions without noise (synthetic
/// ones), where the measured std would make every projection's weight
/// unbounded; detections are not better than a twentieth of a pixel.
pub const MIN_PIXEL_NOISE_PX: f64 = 0.05;

/// At most this many passes.
pub const MAX_PASSES: usize = 3;

#[cfg(test)]
mod tests {
    use super::*;

    fn loo(m: Option<f64>) -> Loo {
        Loo {
            median: m,
            p90: m,
            n: usize::from(m.is_some()),
        }
    }

    #[test]
    fn groups_that_disagree_are_reconciled_one_camera_off_is_not() {
        let of = |v: &[Option<f64>]| -> BTreeMap<u8, Loo> {
            v.iter()
                .enumerate()
                .map(|(i, m)| (i as u8, loo(*m)))
                .collect()
        };
        let real = of(&[
            Some(170.6),
            None,
            Some(57.1),
            Some(76.3),
            Some(77.5),
            Some(90.0),
        ]);
        assert!(reconcile(Reconcile::Auto, &real).0);
        let one_off = of(&[
            Some(1.3),
            Some(2.1),
            Some(1.3),
            Some(8.1),
            Some(1.3),
            Some(1.4),
        ]);
        let (yes, why) = reconcile(Reconcile::Auto, &one_off);
        assert!(!yes, "{why}");
        assert!(why.contains("1.4 px"), "{why}");
        assert!(reconcile(Reconcile::Always, &one_off).0);
        assert!(!reconcile(Reconcile::Never, &real).0);
        assert!(!reconcile(Reconcile::Auto, &of(&[None, None])).0);
    }

    #[test]
    fn the_adjustment_is_undone_only_for_a_loss_the_rounds_would_see() {
        // Seed 9's (1.287 -> 1.289 px) is kept; the real recording's with
        // the rounds' weak priors (1.155 -> 1.267) is not.
        assert!(!bundle_undone(1.287, 1.289));
        assert!(!bundle_undone(1.155, 1.104));
        assert!(bundle_undone(1.155, 1.267));
        assert!(bundle_undone(1.0, 1.0 + 2.0 * BUNDLE_WORSE_REL));
        assert!(bundle_undone(1.0, f64::NAN));
        assert!(!bundle_undone(f64::INFINITY, 1.3));
    }
}
