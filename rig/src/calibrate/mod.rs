//! `ballrig calibrate`: the ball as a moving landmark. Each flight the
//! factor graph tracks (smoothed in batch) says which detections are the
//! ball; each camera's detections during the flights, against where the
//! other cameras' views put the ball at their stamps, refine its pose (and,
//! optionally, its focal length) by robust resection anchored to the
//! recorded calibration; the flights are then tracked again with the
//! refined cameras, a few rounds. The bounces, found
//! from the detections' rays alone (two ballistic arcs meeting), give the
//! court plane, and the world is levelled so the court is z = 0, z up.
//! Clock offsets, when asked for, are searched first in each round
//! (`clock`), against the other cameras' rays.
//!
//! Without `--rounds`, `plan` decides: whether to reconcile the camera
//! groups first, each phase's rounds until the residuals stop improving,
//! and another pass in the levelled world while levelling moves it.

pub mod bundle;
pub mod clock;
mod court;
pub mod gauge;
pub mod geometry;
mod loo;
pub mod plan;
mod report;
pub mod resection;
mod work;

pub use court::MIN_BOUNCES;
use court::{level, Court};
use loo::{loo, quantile};
use report::{camera_reports, write_residuals};
pub use report::{
    BundleReport, CameraReport, ClockCovariance, Flight, GaugeReport, Loo, Pass, Phase, Report,
    Residual,
};
use work::{dets_shifted, Input, Work, MIN_CORRESPONDENCES};

use crate::replay::{collect_tracks, ReplayOptions};
use crate::session::recalibration::Recalibration;
use crate::session::{Payload, SessionFile, SessionReader, SessionWriter};
use crate::truth::SessionTruth;
use ballrig_estimator::camera::{by_id, Camera};
use ballrig_estimator::fg::batch::{self, BatchConfig};
use ballrig_estimator::fg::system::Node;
use ballrig_estimator::physics::{BallParams, Vec3};
use ballrig_timing::time::SessionTime;
use nalgebra::UnitQuaternion;
use resection::Priors;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

#[derive(Clone, Debug)]
pub struct Options {
    pub time_offsets: bool,
    pub rounds: plan::Rounds,
    pub level: bool,
    pub priors: Priors,
    /// Resect against the other cameras' views first (see `flight_views`).
    pub reconcile: plan::Reconcile,
    /// Finish with the joint bundle adjustment (`bundle`).
    pub bundle: bool,
    /// Write each detection's leave-one-out residual after calibrating
    /// (CSV) here.
    pub residuals: Option<PathBuf>,
}

/// The bounce of calibration's flights: the published grip bounce, with
/// which every calibration figure (docs/field.md, the tests' bounds) was
/// measured; moving calibration to the friction-limited bounce is a
/// measured change of its own.
const CALIBRATION_BOUNCE: crate::ball::BounceKind = crate::ball::BounceKind::Grip;

/// Each flight's states and spins, smoothed in batch with the session's
/// cameras.
fn smoothed(session: &Path, re: Option<Arc<Recalibration>>) -> anyhow::Result<Vec<bundle::Flight>> {
    let opts = ReplayOptions {
        recalibration: re,
        ..ReplayOptions::with_bounce(session, CALIBRATION_BOUNCE)
    };
    let (_, tracks, cams) = collect_tracks(&opts)?;
    let all = by_id(&cams);
    let mut out = Vec::new();
    for tr in tracks.iter().filter(|t| t.nodes.len() >= 100) {
        if let Ok(b) = batch::solve(
            &tr.nodes,
            tr.spins,
            &all,
            &opts.fg.model,
            tr.spin_mean,
            tr.spin_sigma,
            &BatchConfig::default(),
        ) {
            out.push(bundle::Flight {
                nodes: b.nodes,
                spins: b.spins,
                spin_mean: tr.spin_mean,
                spin_sigma: tr.spin_sigma,
            });
        }
    }
    Ok(out)
}

/// Each flight's states, smoothed in batch with the session's cameras.
fn flights(session: &Path, re: Option<Arc<Recalibration>>) -> anyhow::Result<Vec<Vec<Node>>> {
    Ok(smoothed(session, re)?
        .into_iter()
        .map(|f| f.nodes)
        .collect())
}

/// Every detection of the session: (camera, t from epoch, pixel).
fn detections(session: &Path, epoch_ns: i64) -> anyhow::Result<Vec<(u8, f64, [f64; 2])>> {
    let mut r = SessionReader::open(session)?;
    let mut out = Vec::new();
    while let Some(rec) = r.next() {
        if let Payload::Detection { camera, det } = rec.payload {
            out.push((
                camera,
                SessionTime::of_stamp(det.header.stamp_ns, epoch_ns).secs(),
                [det.u, det.v],
            ));
        }
    }
    Ok(out)
}

/// Writes `session` as `re` reads it: its calibration, its clocks and its
/// world recalibrated, the old calibration kept in the metadata.
fn write_session(session: &Path, out: &Path, re: Recalibration) -> anyhow::Result<PathBuf> {
    let mut r = SessionFile::open(session)?
        .recalibrated(Some(Arc::new(re)))
        .reader()?;
    let mut w = SessionWriter::create(out, &r.metadata.clone())?;
    while let Some(rec) = r.next() {
        w.write_record(&rec)?;
    }
    Ok(w.finish()?)
}

/// Calibrates `session` into `out`.
pub fn calibrate(session: &Path, out: &Path, opts: &Options) -> anyhow::Result<Report> {
    let params = BallParams::default();
    let g = params.gravity;
    let epoch = SessionTruth::read(session)?.epoch_ns;
    let dets = detections(session, epoch)?;
    let recorded = crate::session::calibration::read_cameras(session)?;
    let fl0 = flights(session, None)?;
    anyhow::ensure!(
        !fl0.is_empty(),
        "{}: no flight tracked with the recorded calibration: nothing to calibrate against",
        session.display()
    );
    let before = loo(&recorded, &fl0, &dets, g, None);
    let (reconcile, reconcile_why) = plan::reconcile(opts.reconcile, &before);
    let reference = recorded
        .iter()
        .map(|c| c.id)
        .max_by_key(|id| fl0.iter().flatten().filter(|n| n.cam == *id).count())
        .unwrap_or(0);
    let inp = Input {
        session,
        recorded: recorded.clone(),
        dets,
        opts,
        reference,
    };
    let identity = (UnitQuaternion::identity(), Vec3::zeros());
    let mut w = Work {
        cams: recorded.clone(),
        anchors: recorded.clone(),
        reinit: vec![false; recorded.len()],
        counts: vec![0; recorded.len()],
        refined: vec![false; recorded.len()],
        offsets: BTreeMap::new(),
        fl: fl0,
        frame: identity,
        rounds: 0,
    };
    if opts.time_offsets {
        w.settle_clocks(&inp)?;
    }
    let Settled {
        court,
        after,
        rows,
        passes,
        bundled,
    } = settle(&mut w, &inp, reconcile)?;
    let radius = params.radius;
    let gauge = w.hold_gauge(&recorded);
    if let Some(path) = &opts.residuals {
        write_residuals(path, &rows)?;
    }
    let plane = court.plane();
    let note = format!(
        "ballrig calibrate: {} rounds in {} passes, reconcile {reconcile}, time offsets {}, levelled {}",
        w.rounds,
        passes.len(),
        opts.time_offsets,
        opts.level && plane.is_some()
    );
    write_session(session, out, w.recalibration(&inp, &note))?;
    // The changes are reported in the recorded world.
    let unlevel = |c: &Camera| Camera {
        rotation: w.frame.0.inverse() * c.rotation,
        center: w.frame.0.inverse() * c.center + w.frame.1,
        ..*c
    };
    let final_in_recorded: Vec<Camera> = w.cams.iter().map(unlevel).collect();
    let mut cameras = camera_reports(
        &recorded,
        &final_in_recorded,
        &before,
        &after,
        &w.offsets,
        &w.counts,
        &w.reinit,
    );
    note_left_as_recorded(&mut cameras, &recorded, &w, &inp);
    Ok(Report {
        reconcile,
        reconcile_why,
        passes,
        bundle: bundled,
        gauge,
        clock_reference: opts
            .time_offsets
            .then(|| format!("camera_{}", inp.reference)),
        cameras,
        flights: flights_report(&w.fl, &court),
        bounce_points: court.bounces.iter().map(|b| b.2.p.into()).collect(),
        plane_rms_m: court.fitted.map(|f| f.0 .3),
        plane_tilt_deg: court
            .fitted
            .map(|((a, b, _, _), _)| (a * a + b * b).sqrt().atan().to_degrees()),
        plane_tilt_sigmas: court.tilt_sigmas,
        plane_tilt_levelled: court.turns(),
        plane_height_m: plane.map(|p| p.2 - radius),
        plane_along_a_line: court.fitted.is_some_and(|f| f.1),
        plane_outliers: court.outliers,
    })
}

/// What the passes left: the court found, each camera's leave-one-out in
/// the last pass's world (with its residual rows when asked), the passes
/// and the bundle adjustment's report.
struct Settled {
    court: Court,
    after: BTreeMap<u8, report::Loo>,
    rows: Vec<report::Residual>,
    passes: Vec<Pass>,
    bundled: Option<BundleReport>,
}

/// The rounds of each pass (reconcile, then refine), the court levelled
/// after each, until the world stops turning (`--rounds auto`) or once;
/// then the bundle adjustment where asked. `w` ends levelled.
fn settle(w: &mut Work, inp: &Input, reconcile: bool) -> anyhow::Result<Settled> {
    let opts = inp.opts;
    let params = BallParams::default();
    let g = params.gravity;
    let radius = params.radius;
    let identity = (UnitQuaternion::identity(), Vec3::zeros());
    let mut passes = Vec::new();
    let mut bundled = None;
    let (court, after, rows) = loop {
        let phases = match opts.rounds {
            plan::Rounds::Fixed(n) => {
                let v = if reconcile { n.div_ceil(2) } else { 0 };
                vec![
                    w.phase(inp, true, v, false)?,
                    w.phase(inp, false, n - v, false)?,
                ]
            }
            plan::Rounds::Auto => {
                let v = if reconcile { plan::MAX_ROUNDS } else { 0 };
                vec![
                    w.phase(inp, true, v, true)?,
                    w.phase(inp, false, plan::MAX_ROUNDS, true)?,
                ]
            }
        };
        let mut court = Court::find(&w.cams, &w.fl, &params);
        let level_to = |court: &Court| match (opts.level, court.plane()) {
            (true, Some(p)) => level(p, radius),
            _ => identity,
        };
        let mut f = level_to(&court);
        let turned = f.0.angle().to_degrees();
        passes.push(Pass {
            world: if passes.is_empty() {
                "recorded"
            } else {
                "levelled"
            },
            phases: phases.into_iter().filter(|p| p.rounds > 0).collect(),
            levelled_deg: turned,
            levelled_m: f.1.norm(),
        });
        let again = opts.rounds == plan::Rounds::Auto
            && passes.len() < plan::MAX_PASSES
            && (turned > plan::LEVEL_DEG || f.1.norm() > plan::LEVEL_M);
        if !again {
            if opts.bundle {
                bundled = Some(w.bundle(inp)?);
                court = Court::find(&w.cams, &w.fl, &params);
                f = level_to(&court);
                // The pass's levelling is the one after the adjustment.
                if let Some(p) = passes.last_mut() {
                    p.levelled_deg = f.0.angle().to_degrees();
                    p.levelled_m = f.1.norm();
                }
            }
            // Measured in this pass's world, before its levelling (which
            // moves cameras and ball alike).
            let mut rows = Vec::new();
            let after = loo(
                &w.cams,
                &w.fl,
                &dets_shifted(&inp.dets, &w.offsets),
                g,
                opts.residuals.as_ref().map(|_| &mut rows),
            );
            w.level(&f);
            break (court, after, rows);
        }
        w.level(&f);
        w.retrack(inp)?;
        anyhow::ensure!(!w.fl.is_empty(), "no flight tracked in the levelled world");
    };
    Ok(Settled {
        court,
        after,
        rows,
        passes,
        bundled,
    })
}

/// Each camera seen but not refined says why it was left as recorded.
fn note_left_as_recorded(
    cameras: &mut BTreeMap<String, CameraReport>,
    recorded: &[Camera],
    w: &Work,
    inp: &Input,
) {
    for (c, refined) in recorded.iter().zip(&w.refined) {
        let seen = inp.dets.iter().filter(|d| d.0 == c.id).count();
        // `--rounds 0` refines nothing by request.
        if seen > 0 && !refined && w.rounds > 0 {
            if let Some(r) = cameras.get_mut(&format!("camera_{}", c.id)) {
                r.left_as_recorded = Some(format!(
                    "too few views of the ball during the flights: {} correspondences of its {seen} detections, {MIN_CORRESPONDENCES} needed; left as recorded",
                    r.correspondences
                ));
            }
        }
    }
}

/// Each flight's launch and first bounce, as the court found them.
fn flights_report(fl: &[Vec<Node>], court: &Court) -> Vec<Flight> {
    fl.iter()
        .enumerate()
        .map(|(k, f)| {
            let b = court.bounces.iter().find(|b| b.0 == k);
            Flight {
                launch_t: f[0].t,
                launch: f[0].l().into(),
                first_bounce_t: b.map(|b| b.1),
                first_bounce: b.map(|b| b.2.p.into()),
            }
        })
        .collect()
}
