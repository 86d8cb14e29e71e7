//! Hindsight truth (`--truth hindsight`): the session replayed once more,
//! each flight the factor graph tracked smoothed in batch, its bounces
//! taken as the truth. Built above the fast replay, as it uses one.

use super::{Prepared, ReplayOptions};
use crate::drive::EstimatorKind;
use crate::results::{TruthChoice, TruthKind};
use crate::truth::{SessionTruth, ShotTruth};
use ballrig_estimator::camera::Camera;
use ballrig_estimator::fg::{FgConfig, TrackRecord};
use ballrig_timing::clock::Clock;
use ballrig_timing::time::SessionTime;
use std::sync::Arc;

impl Prepared {
    /// [`Prepared::open`], and hindsight truth where `opts.truth` asks for it.
    pub fn new(opts: &ReplayOptions, clock: &Arc<dyn Clock>) -> anyhow::Result<Self> {
        let mut p = Self::open(opts)?;
        if opts.truth == TruthChoice::Hindsight {
            // Hindsight truth is made with one model (the published grip
            // bounce) whatever the tracker under test uses, so that the
            // tracker's options do not move the truth it is scored against.
            let mut fg_opts = ReplayOptions {
                estimator: EstimatorKind::Fg,
                ..opts.clone()
            };
            fg_opts.fg.model.params =
                crate::ball::Ball::built_in().params(crate::ball::BounceKind::Grip);
            let (_, tracks) = p.tracks(&fg_opts, &p.session_truth, TruthKind::Session, clock)?;
            p.truth = hindsight(&p.session_truth, &tracks, &p.cameras, &fg_opts.fg);
            p.truth_kind = TruthKind::Hindsight;
        }
        Ok(p)
    }
}

fn hindsight(
    base: &SessionTruth,
    tracks: &[TrackRecord],
    cams: &[Camera],
    fg: &FgConfig,
) -> SessionTruth {
    use ballrig_estimator::fg::batch::{self, BatchConfig};
    use ballrig_estimator::physics::time_to_contact;
    let all = ballrig_estimator::camera::by_id(cams);
    let mut t = SessionTruth {
        epoch_ns: base.epoch_ns,
        ..Default::default()
    };
    let params = fg.model.params;
    for tr in tracks.iter().filter(|tr| tr.nodes.len() >= 200) {
        let Ok(b) = batch::solve(
            &tr.nodes,
            tr.spins,
            &all,
            &fg.model,
            tr.spin_mean,
            tr.spin_sigma,
            &BatchConfig::default(),
        ) else {
            continue;
        };
        let mut bounces = [None; 2];
        let mut bounce_at = [None; 2];
        for w in b.nodes.windows(2) {
            if w[1].seg > w[0].seg && (w[0].seg as usize) < 2 {
                let tau = time_to_contact(&w[0].l(), &w[0].v(), w[1].t - w[0].t, &params);
                let mut p = w[0].l() + w[0].v() * tau;
                p.z = params.contact_z();
                bounces[w[0].seg as usize] = Some(p);
                bounce_at[w[0].seg as usize] = Some(SessionTime::from_secs(w[0].t + tau));
            }
        }
        if bounces[0].is_none() {
            continue;
        }
        let id = t.shots.len() as u32;

        t.shots.insert(
            id,
            ShotTruth {
                id,
                contact: SessionTime::from_secs(b.nodes[0].t),
                hitter: "hindsight".into(),
                spin: Some(b.spins[0]),
                bounces,
                bounce_at,
                end: Some(SessionTime::from_secs(b.nodes[b.nodes.len() - 1].t)),
                path: Vec::new(),
            },
        );
        t.order.push(id);
    }
    t
}
