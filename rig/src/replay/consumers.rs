//! The consumers every run has (scoring, counts, timing) and the results
//! they fill.

use super::schedule::Schedule;
use super::{Prepared, ReplayOptions};
use crate::drive::timing::Timing;
use crate::drive::{Consumer, Event, SpinPriorMode};
use crate::results::{LandingBlock, LatencyBlock, Mode, Results};
use crate::scoring::{landing_rmse, Scorer};
use crate::tally::Tally;
use ballrig_timing::time::Budget;

/// Consumers every run has: scoring, counts and timing.
pub(crate) struct Consumers {
    pub(super) scorer: Scorer,
    pub(super) tally: Tally,
    pub(super) timing: Timing,
}

impl Consumers {
    pub(crate) fn new(p: &Prepared, budget: Budget) -> Self {
        Self {
            scorer: Scorer::new(p.truth.clone()),
            tally: Tally::default(),
            timing: Timing::new(budget),
        }
    }
}

impl Consumer for Consumers {
    fn on_event(&mut self, e: &Event) {
        self.tally.on_event(e);
        self.scorer.on_event(e);
        self.timing.on_event(e);
    }
}

pub(crate) fn results(
    opts: &ReplayOptions,
    run: &Consumers,
    mode: Mode,
    schedule: &Schedule,
    p: &Prepared,
) -> Results {
    let (tally, scorer) = (&run.tally, &run.scorer);
    let mut counts = tally.counts;
    counts.lost_in_network = schedule.counts.lost;
    let landing = landing_rmse(&scorer.scores);
    let timely = scorer.timeliness();
    let (camera_residuals_px, suspect_cameras) =
        crate::results::camera_health(&tally.camera_residuals, &tally.per_camera, 5.0);
    Results {
        ballrig_results: 1,
        session: opts.session.display().to_string(),
        estimator: opts.estimator,
        spin_prior: opts.spin_prior,
        mode,
        shots: scorer.scored().count() as u64,
        detections: counts,
        latency_us: LatencyBlock {
            compute: None,
            end_to_end: None,
            pacing_error: None,
        },
        work_us: None,
        deadline_misses: 0,
        landing_rmse_m: LandingBlock::from(&landing),
        landing_coverage: Some(timely.coverage),
        first_statement_s: Some(timely.first_statement),
        landing_at_horizon_m: Some(timely.horizons),
        landing_before_bounce_m: Some(timely.curve),
        spin_prior_rmse_hz: scorer.spin_prior_rmse_hz(),
        truth: p.truth_kind,
        unscored: p.unscored.clone(),
        complete: true,
        track_resets: tally.resets.clone(),
        session_problems: schedule.reader().problems.counts.clone(),
        wall_s: 0.0,
        speed_x: 0.0,
        serve: None,
        steal_ms: None,
        queue_depth_max: None,
        out_of_order: None,
        camera_residuals_px,
        suspect_cameras,
        excluded: tally.excluded,
        shots_detail: scorer.scored().map(|s| s.detail.clone()).collect(),
        latency_cdf_us: Default::default(),
        incomplete: None,
        tcn: tcn_block(tally, opts),
        dut: None,
        ball: Some(crate::results::BallBlock {
            learned: tally.court.as_ref().map(crate::results::LearnedBlock::of),
            ..crate::results::BallBlock::of(&opts.fg.model.params)
        }),
    }
}

/// What the TCN did in a run with `--spin-prior tcn`: the model, the shots
/// it gave a prior to and those it could not, its time per shot.
pub fn tcn_block(tally: &Tally, opts: &ReplayOptions) -> Option<crate::results::TcnBlock> {
    (opts.spin_prior == SpinPriorMode::Tcn).then(|| {
        let mut ns = tally.tcn_ns.clone();
        ns.sort_unstable();
        crate::results::TcnBlock {
            model: opts
                .tcn_model
                .as_ref()
                .map(|p| p.display().to_string())
                .unwrap_or_else(|| "built-in fixtures/models/spin_tcn.onnx".into()),
            priors: (ns.len() - tally.tcn_failures.len()) as u64,
            failures: tally.tcn_failures.clone(),
            inference_us_p50: ns.get(ns.len() / 2).map(|v| *v as f64 / 1e3),
            inference_us_max: ns.last().map(|v| *v as f64 / 1e3),
            pose_frames: tally.pose_frames,
        }
    })
}
