//! The calibration as it stands between rounds (`Work`), and one round of
//! resection.

use super::bundle;
use super::clock;
use super::flights;
use super::gauge;
use super::geometry::Ray;
use super::loo::{ball_at, flight_views, loo, other_views_point, quantile};
use super::plan;
use super::report::{spread, BundleReport, ClockCovariance, GaugeReport, Phase};
use super::resection::{median_residual, ransac, refine, Correspondence};
use super::smoothed;
use super::Options;
use super::CALIBRATION_BOUNCE;
use crate::replay::ReplayOptions;
use crate::session::recalibration::Recalibration;
use ballrig_estimator::camera::{by_id, Camera};
use ballrig_estimator::fg::batch::BatchConfig;
use ballrig_estimator::fg::poses::PosePriors;
use ballrig_estimator::fg::system::{Model, Node};
use ballrig_estimator::physics::{BallParams, Vec3};
use nalgebra::UnitQuaternion;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

/// What one calibration works on, read once.
pub(super) struct Input<'a> {
    pub(super) session: &'a Path,
    /// The session's own calibration.
    pub(super) recorded: Vec<Camera>,
    pub(super) dets: Vec<(u8, f64, [f64; 2])>,
    pub(super) opts: &'a Options,
    /// The clocks' reference: the camera the flights lean on most.
    pub(super) reference: u8,
}

/// The calibration as it stands between rounds.
#[derive(Clone)]
pub(super) struct Work {
    pub(super) cams: Vec<Camera>,
    pub(super) anchors: Vec<Camera>,
    pub(super) reinit: Vec<bool>,
    pub(super) counts: Vec<usize>,
    pub(super) refined: Vec<bool>,
    pub(super) offsets: BTreeMap<u8, f64>,
    pub(super) fl: Vec<Vec<Node>>,
    /// The recorded world to this one.
    pub(super) frame: (UnitQuaternion<f64>, Vec3),
    pub(super) rounds: usize,
}

impl Work {
    /// The session as this calibration reads it; `note` says what made it.
    pub(super) fn recalibration(&self, inp: &Input, note: &str) -> Recalibration {
        Recalibration::new(&inp.recorded, &self.cams, &self.offsets, &self.frame, note)
    }

    /// The flights tracked again with this calibration, the session read
    /// through it in memory.
    pub(super) fn retrack(&mut self, inp: &Input) -> anyhow::Result<()> {
        self.fl = flights(
            inp.session,
            Some(Arc::new(self.recalibration(inp, "round"))),
        )?;
        Ok(())
    }

    /// One round: clock offsets (if asked), resection, re-tracking; how
    /// far the cameras moved.
    pub(super) fn round(&mut self, inp: &Input, views: bool) -> anyhow::Result<(f64, f64)> {
        let g = BallParams::default().gravity;
        if inp.opts.time_offsets {
            self.offsets = self.searched_clocks(inp);
        }
        let views = views.then(|| {
            flight_views(
                &self.cams,
                &self.fl,
                &dets_shifted(&inp.dets, &self.offsets),
                g,
            )
        });
        let before = self.cams.clone();
        resect(
            &mut self.cams,
            &mut Anchors {
                anchors: &mut self.anchors,
                reinit: &mut self.reinit,
                counts: &mut self.counts,
                refined: &mut self.refined,
            },
            &self.fl,
            views.as_ref(),
            &inp.dets,
            &self.offsets,
            self.rounds,
            inp.opts,
        );
        self.rounds += 1;
        self.retrack(inp)?;
        anyhow::ensure!(
            !self.fl.is_empty(),
            "round {}: no flight tracked",
            self.rounds
        );
        Ok(plan::moved(&before, &self.cams))
    }

    /// Each camera's clock searched against the flights as they stand
    /// (`clock::search`), the reference's held.
    pub(super) fn searched_clocks(&self, inp: &Input) -> BTreeMap<u8, f64> {
        clock::search(
            &self.cams,
            &self.fl,
            &inp.dets,
            &self.offsets,
            inp.reference,
            BallParams::default().gravity,
            &clock::Search::default(),
        )
    }

    /// With `--time-offsets`, before any camera moves: the clocks searched
    /// with the poses held and the flights tracked again with them, until
    /// no offset moves by more than `plan::CLOCK_SETTLED_S` (at most
    /// `plan::CLOCK_SWEEPS` times). A camera's clock and a shift of its pose
    /// along the ball's path explain nearly the same pixels; resected first
    /// against flights tracked with clocks off by milliseconds, the poses
    /// take up part of the offsets (centimetres) and keep it.
    pub(super) fn settle_clocks(&mut self, inp: &Input) -> anyhow::Result<()> {
        for _ in 0..plan::CLOCK_SWEEPS {
            let found = self.searched_clocks(inp);
            let moved = found
                .iter()
                .map(|(id, d)| (d - self.offsets.get(id).copied().unwrap_or(0.0)).abs())
                .fold(0.0, f64::max);
            self.offsets = found;
            self.retrack(inp)?;
            anyhow::ensure!(
                !self.fl.is_empty(),
                "no flight tracked with the clocks found"
            );
            if moved < plan::CLOCK_SETTLED_S {
                break;
            }
        }
        Ok(())
    }

    /// The clocks as the joint adjustment takes them with
    /// `--time-offsets` (none without): around the offsets as they stand,
    /// the reference camera's held.
    pub(super) fn bundle_clocks(inp: &Input, n: usize) -> bundle::Clocks {
        if !inp.opts.time_offsets {
            return bundle::Clocks::default();
        }
        bundle::Clocks::adjusted(
            (0..n)
                .map(|id| {
                    if id == inp.reference as usize {
                        0.0
                    } else {
                        plan::BUNDLE_CLOCK_PRIOR_S
                    }
                })
                .collect(),
        )
    }

    /// With `--time-offsets`, each flight's own drag coefficient and lift
    /// scale under the built-in ball's sigmas (held without): the flights'
    /// drag differs from the model's (0.55) by a few hundredths from ball
    /// to ball, and where it is held the clocks take up the difference (a
    /// ball that drags less runs ahead of the model, as a clock running
    /// late would show it). Without clocks they are held (the real
    /// recording's calibration in docs/field.md is that adjustment's).
    pub(super) fn coefficients(inp: &Input) -> bundle::Coefficients {
        let ball = crate::ball::Ball::built_in();
        bundle::Coefficients {
            sigma: inp
                .opts
                .time_offsets
                .then_some([ball.drag_coefficient.sigma, ball.lift_scale.sigma]),
        }
    }

    /// The typical camera's leave-one-out median (px): the median over the
    /// cameras of theirs, in this world.
    pub(super) fn typical(&self, inp: &Input) -> f64 {
        let by_cam = loo(
            &self.cams,
            &self.fl,
            &dets_shifted(&inp.dets, &self.offsets),
            BallParams::default().gravity,
            None,
        );
        let mut m: Vec<f64> = by_cam.values().filter_map(|l| l.median).collect();
        quantile(&mut m, 0.5).unwrap_or(f64::INFINITY)
    }

    /// Rounds against the views or the flights: `max` of them, or (`until`)
    /// until a round improves the typical camera's leave-one-out median by
    /// less than `plan::CONVERGED_REL`; a round that made it worse is
    /// undone.
    pub(super) fn phase(
        &mut self,
        inp: &Input,
        views: bool,
        max: usize,
        until: bool,
    ) -> anyhow::Result<Phase> {
        let mut p = Phase {
            against: if views { "views" } else { "flights" },
            rounds: 0,
            converged: false,
            undone: false,
            moved_deg: 0.0,
            moved_m: 0.0,
            typical_px: None,
        };
        let mut best = if until && max > 0 {
            self.typical(inp)
        } else {
            f64::INFINITY
        };
        for _ in 0..max {
            let before = until.then(|| self.clone());
            (p.moved_deg, p.moved_m) = self.round(inp, views)?;
            p.rounds += 1;
            let Some(before) = before else { continue };
            let now = self.typical(inp);
            if now > best * (1.0 - plan::CONVERGED_REL) {
                p.converged = true;
                if now > best {
                    *self = before;
                    p.undone = true;
                } else {
                    best = now;
                }
                break;
            }
            best = now;
        }
        p.typical_px = best.is_finite().then_some(best);
        Ok(p)
    }

    /// The joint bundle adjustment from this calibration, on its flights
    /// smoothed afresh, each pose held around where the rounds left it
    /// (`plan::BUNDLE_PRIOR_DEG`, `plan::BUNDLE_PRIOR_M`) and around its
    /// anchor as in the rounds; undone where it made the typical camera
    /// worse.
    pub(super) fn bundle(&mut self, inp: &Input) -> anyhow::Result<BundleReport> {
        let fl = smoothed(
            inp.session,
            Some(Arc::new(self.recalibration(inp, "round"))),
        )?;
        let typical_before_px = self.typical(inp);
        let model = ReplayOptions::with_bounce(inp.session, CALIBRATION_BOUNCE)
            .fg
            .model;
        // Around the rounds' result, and (as in the rounds) around the
        // recorded calibration with the asked-for priors.
        let finish = PosePriors {
            rotation_rad: plan::BUNDLE_PRIOR_DEG.to_radians(),
            center_m: plan::BUNDLE_PRIOR_M,
        };
        let asked = PosePriors {
            rotation_rad: inp.opts.priors.rotation_rad,
            center_m: inp.opts.priors.center_m,
        };
        let (now, anchors) = (by_id(&self.cams), by_id(&self.anchors));
        // With `--time-offsets`, the clocks too, around the rounds' search.
        let clocks = Self::bundle_clocks(inp, now.len());
        let coefficients = Self::coefficients(inp);
        let clock = crate::replay::machine_clock();
        let t0 = clock.now();
        let run = |model: &Model| {
            bundle::adjust(
                &fl,
                &now,
                &clocks,
                coefficients,
                &[(&now, finish), (&anchors, asked)],
                model,
                &BatchConfig::default(),
            )
        };
        let mut adj = run(&model)?;
        // With clocks, the detections weighed by their own noise: a clock
        // is found by how the detections fall between the flight's states,
        // and a noise assumed larger than it is gives the flights' process
        // noise and the priors more say than they have.
        let pixel_noise_px = inp
            .opts
            .time_offsets
            .then(|| bundle::pixel_noise(&adj))
            .flatten()
            .map(|s| s.max(plan::MIN_PIXEL_NOISE_PX));
        if let Some(s) = pixel_noise_px {
            adj = run(&Model {
                pixel_sigma: s,
                ..model
            })?;
        }
        let seconds = ballrig_timing::time::secs(clock.now() - t0);
        let before = self.clone();
        // A camera the rounds never refined stays as recorded.
        self.cams = self
            .cams
            .iter()
            .zip(&self.refined)
            .map(|(c, &r)| {
                if r {
                    adj.cameras[c.id as usize].unwrap_or(*c)
                } else {
                    *c
                }
            })
            .collect();
        if let Some(shift) = &adj.clocks {
            for (c, &r) in self.cams.iter().zip(&self.refined) {
                if r {
                    *self.offsets.entry(c.id).or_insert(0.0) += shift[c.id as usize];
                }
            }
        }
        let (moved_deg, moved_m) = plan::moved(&before.cams, &self.cams);
        self.retrack(inp)?;
        let typical_after_px = self.typical(inp);
        let undone = plan::bundle_undone(typical_before_px, typical_after_px);
        if undone {
            *self = before;
        }
        // The refined cameras' clocks but the reference's, by id.
        let clocked: Vec<usize> = (self.cams.iter().zip(&self.refined))
            .filter(|(c, &r)| r && c.id != inp.reference)
            .map(|(c, _)| c.id as usize)
            .collect();
        let cov = |a: usize, b: usize| -> Option<f64> {
            Some(adj.clock_covariance.as_ref()?.get(a)?.get(b)? * 1e6)
        };
        Ok(BundleReport {
            flights: fl.len(),
            states: fl.iter().map(|f| f.nodes.len()).sum(),
            unknowns: adj.unknowns,
            nonzeros: adj.nonzeros,
            iterations: adj.iterations,
            seconds,
            cost_before: adj.cost_before,
            cost_after: adj.cost,
            typical_before_px,
            typical_after_px,
            moved_deg,
            moved_m,
            undone,
            clock_std_ms: clocked
                .iter()
                .filter_map(|&id| Some((format!("camera_{id}"), cov(id, id)?.sqrt())))
                .collect(),
            clock_covariance_ms2: (adj.clock_covariance.is_some())
                .then(|| {
                    (clocked.iter())
                        .map(|&a| clocked.iter().map(|&b| cov(a, b)).collect())
                        .collect::<Option<Vec<Vec<f64>>>>()
                })
                .flatten()
                .map(|ms2| ClockCovariance {
                    cameras: clocked.iter().map(|id| format!("camera_{id}")).collect(),
                    ms2,
                }),
            pixel_noise_px,
            pixel_sigma_px: pixel_noise_px.unwrap_or(model.pixel_sigma),
            drag_coefficient: spread(&adj.coefficients, 0),
            lift_scale: spread(&adj.coefficients, 1),
        })
    }

    /// Puts the rig back where the cameras that agree with the record were
    /// recorded, in the horizontal position and heading nothing else fixes
    /// (`gauge`).
    pub(super) fn hold_gauge(&mut self, recorded: &[Camera]) -> Option<GaugeReport> {
        let (q, o) = self.frame;
        let ids: Vec<usize> = (0..self.cams.len()).filter(|i| self.refined[*i]).collect();
        let a: Vec<_> = ids.iter().map(|i| self.cams[*i].center.xy()).collect();
        let b: Vec<_> = ids
            .iter()
            .map(|i| (q * (recorded[*i].center - o)).xy())
            .collect();
        let (f, agree) = gauge::align(&a, &b)?;
        let off = |k: usize| (f.apply(&a[k]) - b[k]).norm();
        let name = |k: usize| format!("camera_{}", self.cams[ids[k]].id);
        let report = GaugeReport {
            turn_deg: f.theta.to_degrees(),
            shift_m: [f.t.x, f.t.y],
            held_by: (0..ids.len()).filter(|k| agree[*k]).map(name).collect(),
            moved_from_record: (0..ids.len()).filter(|k| !agree[*k]).map(name).collect(),
            agree_within_m: (0..ids.len())
                .filter(|k| agree[*k])
                .map(off)
                .fold(0.0, f64::max),
        };
        let rz = UnitQuaternion::from_axis_angle(&Vec3::z_axis(), f.theta);
        self.level(&(rz, -(rz.inverse() * Vec3::new(f.t.x, f.t.y, 0.0))));
        Some(report)
    }

    /// Moves everything to the world `f` makes of this one.
    pub(super) fn level(&mut self, f: &(UnitQuaternion<f64>, Vec3)) {
        let moved = |c: &Camera| Camera {
            rotation: f.0 * c.rotation,
            center: f.0 * (c.center - f.1),
            ..*c
        };
        self.cams = self.cams.iter().map(moved).collect();
        self.anchors = self.anchors.iter().map(moved).collect();
        // p'' = q2 (q1 (p - o1) - o2) = q2 q1 (p - (o1 + q1^-1 o2))
        let (q1, o1) = self.frame;
        self.frame = (f.0 * q1, o1 + q1.inverse() * f.1);
    }
}

pub(super) fn dets_shifted(
    dets: &[(u8, f64, [f64; 2])],
    offsets: &BTreeMap<u8, f64>,
) -> Vec<(u8, f64, [f64; 2])> {
    dets.iter()
        .map(|&(c, t, px)| (c, t - offsets.get(&c).copied().unwrap_or(0.0), px))
        .collect()
}

/// Per camera: its anchor (where its priors pull), whether it was started
/// afresh, how many correspondences its last resection had and whether it
/// was ever refined.
pub(super) struct Anchors<'a> {
    pub(super) anchors: &'a mut [Camera],
    pub(super) reinit: &'a mut [bool],
    pub(super) counts: &'a mut [usize],
    pub(super) refined: &'a mut [bool],
}

/// Correspondences a camera needs to be resected.
pub const MIN_CORRESPONDENCES: usize = 20;

/// One round of resection: each camera against the smoothed flights, or
/// against the other cameras' views where `views` are given; a camera
/// whose recorded pose explains too little in the first round starts
/// afresh from RANSAC.
#[allow(clippy::too_many_arguments)] // one round's whole state
pub(super) fn resect(
    cams: &mut [Camera],
    a: &mut Anchors,
    fl: &[Vec<Node>],
    views: Option<&Vec<Vec<Ray>>>,
    dets: &[(u8, f64, [f64; 2])],
    offsets: &BTreeMap<u8, f64>,
    round: usize,
    opts: &Options,
) {
    let g = BallParams::default().gravity;
    for (i, cam) in cams.iter_mut().enumerate() {
        let off = offsets.get(&cam.id).copied().unwrap_or(0.0);
        let cs: Vec<Correspondence> = dets
            .iter()
            .filter(|d| d.0 == cam.id)
            .filter_map(|&(_, t, px)| {
                match views {
                    Some(v) => other_views_point(fl, v, cam.id, t - off, g),
                    None => fl.iter().find_map(|f| ball_at(f, t - off, g)).map(|b| b.0),
                }
                .map(|l| Correspondence { px, l })
            })
            .collect();
        a.counts[i] = cs.len();
        if cs.len() < MIN_CORRESPONDENCES {
            continue;
        }
        a.refined[i] = true;
        let mut start = *cam;
        if round == 0 && median_residual(cam, &cs) > 15.0 {
            // The recorded pose explains too little: start afresh, and
            // anchor to the fresh start.
            if let Some(c) = ransac(cam, &cs, 8.0, 7 + cam.id as u64) {
                if median_residual(&c, &cs) < median_residual(cam, &cs) {
                    start = c;
                    a.anchors[i] = c;
                    a.reinit[i] = true;
                }
            }
        }
        *cam = refine(&start, &a.anchors[i], &cs, &opts.priors);
    }
}
