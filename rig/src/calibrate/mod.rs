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
pub mod gauge;
pub mod geometry;
pub mod plan;
pub mod resection;

use crate::replay::{collect_tracks, ReplayOptions};
use crate::session::calibration::camera_index;
use crate::session::{Payload, SessionReader, SessionWriter};
use crate::truth::SessionTruth;
use anyhow::Context;
use ballrig_estimator::camera::{by_id, Camera};
use ballrig_estimator::fg::batch::{self, BatchConfig};
use ballrig_estimator::fg::init::Ballistic;
use ballrig_estimator::fg::poses::PosePriors;
use ballrig_estimator::fg::system::{Model, Node};
use ballrig_estimator::physics::{acceleration, BallParams, Vec3};
use ballrig_timing::time::{ns, SessionTime};
use geometry::{fit_arc_cov, fit_ballistic, ray, Arc, Ray, Weighed};
use nalgebra::UnitQuaternion;
use resection::{median_residual, ransac, refine, Correspondence, Priors};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Bounce points needed to fit and level to the court plane.
pub const MIN_BOUNCES: usize = 5;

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

/// One detection's leave-one-out residual: where the other cameras put the
/// ball, reprojected, and how fast the ball moved in the image there.
#[derive(Clone, Copy, Debug)]
pub struct Residual {
    pub cam: u8,
    pub t: f64,
    pub px: [f64; 2],
    pub predicted: [f64; 2],
    pub image_velocity: [f64; 2],
}

/// Leave-one-out residual of a camera: median and p90 (px), and how many.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct Loo {
    pub median: Option<f64>,
    pub p90: Option<f64>,
    pub n: usize,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct Flight {
    pub launch_t: f64,
    pub launch: [f64; 3],
    pub first_bounce_t: Option<f64>,
    pub first_bounce: Option<[f64; 3]>,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct CameraReport {
    pub before: Loo,
    pub after: Loo,
    pub correspondences: usize,
    pub reinitialised: bool,
    /// Why the camera was never refined although it saw the ball (too few
    /// views of it during the flights): its calibration is the recorded
    /// one, and calibrate fails.
    pub left_as_recorded: Option<String>,
    pub rotation_change_deg: f64,
    pub center_change_m: f64,
    pub clock_offset_ms: f64,
    /// Focal length change from the recorded one, %.
    pub focal_change_pct: f64,
}

impl CameraReport {
    /// Why the refined calibration is worse for this camera than the
    /// recorded one, if it is: its leave-one-out median grew by more than
    /// 10 % (or is over 5 px where there was none before), or it explains
    /// fewer than half the detections it explained before (none at all
    /// included): a camera the refinement lost is not an improvement.
    pub fn worse(&self) -> Option<String> {
        let (b, a) = (&self.before, &self.after);
        if b.n > 0 && a.n == 0 {
            return Some(format!("lost every residual ({} before)", b.n));
        }
        if 2 * a.n < b.n {
            return Some(format!("{} residuals of {} before", a.n, b.n));
        }
        match (b.median, a.median) {
            (Some(bm), Some(am)) if am > bm * 1.1 => Some(format!("median {bm:.2} -> {am:.2} px")),
            (None, Some(am)) if am > 5.0 => Some(format!("median {am:.2} px, none before")),
            _ => None,
        }
    }
}

/// Rounds of one kind in a pass, and how far the cameras moved in the
/// last of them.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Phase {
    /// `views` (the other cameras' views) or `flights` (the smoothed
    /// flights).
    pub against: &'static str,
    pub rounds: usize,
    pub converged: bool,
    /// Its last round made the typical camera worse and was undone.
    pub undone: bool,
    /// How far the cameras moved in its last round.
    pub moved_deg: f64,
    pub moved_m: f64,
    /// The typical camera's leave-one-out median after it (px; measured
    /// only when rounds run until converged).
    pub typical_px: Option<f64>,
}

/// One pass: its rounds, then the levelling it found.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Pass {
    /// `recorded` or `levelled`.
    pub world: &'static str,
    pub phases: Vec<Phase>,
    pub levelled_deg: f64,
    pub levelled_m: f64,
}

/// The joint bundle adjustment: its size, its time, and what it changed.
#[derive(Clone, Debug, serde::Serialize)]
pub struct BundleReport {
    pub flights: usize,
    pub states: usize,
    pub unknowns: usize,
    /// Stored entries of the normal matrix's lower triangle.
    pub nonzeros: usize,
    pub iterations: usize,
    /// The adjustment alone (both runs where it measures the detections'
    /// noise; not the smoothing before it nor the re-tracking after it), s.
    pub seconds: f64,
    pub cost_before: f64,
    pub cost_after: f64,
    /// The typical camera's leave-one-out median before and after (px).
    pub typical_before_px: f64,
    pub typical_after_px: f64,
    /// How far it moved the cameras (largest over them).
    pub moved_deg: f64,
    pub moved_m: f64,
    /// It made the typical camera worse and was undone.
    pub undone: bool,
    /// With `--time-offsets`: the detections' pixel noise as a first
    /// adjustment's residuals show it (a robust std, px); the adjustment
    /// reported here weighed them by it. None without.
    pub pixel_noise_px: Option<f64>,
    /// The pixel noise the adjustment weighed the projections by (px).
    pub pixel_sigma_px: f64,
    /// The flights' own drag coefficients and lift scales it found:
    /// smallest, median and largest of each (None where held).
    pub drag_coefficient: Option<[f64; 3]>,
    pub lift_scale: Option<[f64; 3]>,
    /// With `--time-offsets`: each refined camera's clock's std at the
    /// solution (ms; from the adjustment's Gauss-Newton covariance, against
    /// the reference camera).
    pub clock_std_ms: BTreeMap<String, f64>,
    /// With `--time-offsets`: the same cameras' clocks' covariance (ms^2),
    /// for what their std alone does not say (two cameras' difference, a
    /// whole wall's offset); None without.
    pub clock_covariance_ms2: Option<ClockCovariance>,
}

/// A covariance of some cameras' clocks (ms^2), rows and columns in the
/// order of `cameras`.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ClockCovariance {
    pub cameras: Vec<String>,
    pub ms2: Vec<Vec<f64>>,
}

/// The rig's horizontal position and heading, taken from the recorded
/// calibration (`gauge`): how far the refined rig was turned and shifted
/// onto it, which cameras agree with the record and held it there, and
/// which moved from it.
#[derive(Clone, Debug, serde::Serialize)]
pub struct GaugeReport {
    pub turn_deg: f64,
    pub shift_m: [f64; 2],
    pub held_by: Vec<String>,
    pub moved_from_record: Vec<String>,
    /// The agreeing cameras' largest horizontal distance from where they
    /// were recorded, after (m).
    pub agree_within_m: f64,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct Report {
    /// Whether the camera groups were reconciled first, and why.
    pub reconcile: bool,
    pub reconcile_why: String,
    pub passes: Vec<Pass>,
    pub bundle: Option<BundleReport>,
    pub gauge: Option<GaugeReport>,
    /// With `--time-offsets`: the camera whose clock the others' offsets
    /// are measured against (held at 0; a common offset of every clock is
    /// not observable).
    pub clock_reference: Option<String>,
    pub cameras: BTreeMap<String, CameraReport>,
    pub flights: Vec<Flight>,
    pub bounce_points: Vec<[f64; 3]>,
    /// Court plane fit over the last pass's bounces: RMS (m) and tilt
    /// (deg) in that pass's world (the recorded one, or the levelled one
    /// it went on in), and its height under that world's origin (m).
    pub plane_rms_m: Option<f64>,
    pub plane_tilt_deg: Option<f64>,
    /// The fitted tilt in standard errors from level, and whether the
    /// world was turned to it (more than `plan::TILT_SIGMAS`); if not, the
    /// court is level in the world as it stood and only its height moved.
    pub plane_tilt_sigmas: Option<f64>,
    pub plane_tilt_levelled: bool,
    /// Height under the origin of the plane levelled to (m).
    pub plane_height_m: Option<f64>,
    /// The bounces lie near a line: only the tilt along it was fitted.
    pub plane_along_a_line: bool,
    /// Bounce points left out of the plane fit as outliers.
    pub plane_outliers: usize,
}

/// The bounce of calibration's flights: the published grip bounce, with
/// which every calibration figure (docs/field.md, the tests' bounds) was
/// measured; moving calibration to the friction-limited bounce is a
/// measured change of its own.
const CALIBRATION_BOUNCE: crate::ball::BounceKind = crate::ball::BounceKind::Grip;

/// Smallest, median and largest of the flights' coefficient `k` (None
/// where they were not adjusted).
fn spread(c: &Option<Vec<[f64; 2]>>, k: usize) -> Option<[f64; 3]> {
    let mut v: Vec<f64> = c.iter().flatten().map(|c| c[k]).collect();
    v.sort_by(f64::total_cmp);
    Some([*v.first()?, v[v.len() / 2], *v.last()?])
}

/// Each flight's states and spins, smoothed in batch with the session's
/// cameras.
fn smoothed(session: &Path) -> anyhow::Result<Vec<bundle::Flight>> {
    let opts = ReplayOptions::with_bounce(session, CALIBRATION_BOUNCE);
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
fn flights(session: &Path) -> anyhow::Result<Vec<Vec<Node>>> {
    Ok(smoothed(session)?.into_iter().map(|f| f.nodes).collect())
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

/// The ball at `t` from the flight's nearest state (ballistic over the gap).
fn ball_at(f: &[Node], t: f64, g: f64) -> Option<(Vec3, Vec3)> {
    let (t0, t1) = (f.first()?.t, f.last()?.t);
    if t < t0 || t > t1 {
        return None;
    }
    let i = f.partition_point(|n| n.t <= t);
    let n = [i.saturating_sub(1), i.min(f.len() - 1)]
        .into_iter()
        .map(|k| &f[k])
        .min_by(|a, b| (a.t - t).abs().total_cmp(&(b.t - t).abs()))?;
    let dt = t - n.t;
    let a = Vec3::new(0.0, 0.0, -g);
    Some((n.l() + n.v() * dt + a * (0.5 * dt * dt), n.v() + a * dt))
}

/// The flight whose span holds `t`.
fn flight_of(fl: &[Vec<Node>], t: f64) -> Option<usize> {
    fl.iter().position(|f| t >= f[0].t && t <= f[f.len() - 1].t)
}

/// The rays of cameras other than `cam` within 20 ms of `t`.
fn others_near(rays: &[Ray], cam: u8, t: f64) -> Vec<Ray> {
    rays.iter()
        .filter(|r| r.cam != cam && (r.t - t).abs() <= 0.02)
        .copied()
        .collect()
}

fn quantile(v: &mut [f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[((v.len() - 1) as f64 * q).round() as usize])
}

/// Leave-one-out residuals: each detection of a camera during a flight,
/// against the ball fitted (ballistic, +-20 ms) to the other cameras' rays
/// of that flight, reprojected into the camera.
fn loo(
    cams: &[Camera],
    fl: &[Vec<Node>],
    dets: &[(u8, f64, [f64; 2])],
    g: f64,
    mut rows: Option<&mut Vec<Residual>>,
) -> BTreeMap<u8, Loo> {
    let all = by_id(cams);
    let rays = geometry::flight_rays(&all, fl);
    let mut res: BTreeMap<u8, Vec<f64>> = BTreeMap::new();
    for &(cam, t, px) in dets {
        let Some(c) = all[cam as usize].as_ref() else {
            continue;
        };
        let Some(k) = flight_of(fl, t) else {
            continue;
        };
        let near = others_near(&rays[k], cam, t);
        let Some((l0, v0)) = fit_ballistic(&near, t, g) else {
            continue;
        };
        if let Some(p) = c.project(&l0) {
            if let Some(rows) = rows.as_deref_mut() {
                // NaN where the ball 1 ms on would leave the image model.
                let q = c.project(&(l0 + v0 * 1e-3)).unwrap_or([f64::NAN; 2]);
                rows.push(Residual {
                    cam,
                    t,
                    px,
                    predicted: p,
                    image_velocity: [(q[0] - p[0]) * 1e3, (q[1] - p[1]) * 1e3],
                });
            }
            res.entry(cam)
                .or_default()
                .push((p[0] - px[0]).hypot(p[1] - px[1]));
        }
    }
    cams.iter()
        .map(|c| {
            let mut v = res.remove(&c.id).unwrap_or_default();
            let n = v.len();
            (
                c.id,
                Loo {
                    median: quantile(&mut v, 0.5),
                    p90: quantile(&mut v, 0.9),
                    n,
                },
            )
        })
        .collect()
}

/// An arc fitted to the rays of `nodes` within [lo, hi] (s), referred to
/// the middle of that span, with the acceleration (gravity, drag) of the
/// smoothed flight there: over 56 ms the drag of a 20 m/s ball (8 m/s^2)
/// bends the path by a few millimetres, and where the ball meets the court
/// is wanted to the millimetre.
fn arc<'a>(
    all: &[Option<Camera>],
    nodes: impl Iterator<Item = &'a Node> + Clone,
    lo: f64,
    hi: f64,
    params: &BallParams,
) -> Option<Arc> {
    let inside = nodes.filter(|n| n.t >= lo && n.t <= hi);
    let rays: Vec<Ray> = inside
        .clone()
        .filter_map(|n| all[n.cam as usize].as_ref().map(|c| ray(c, &n.px, n.t)))
        .collect();
    let t0 = 0.5 * (lo + hi);
    let mid = inside.min_by(|a, b| (a.t - t0).abs().total_cmp(&(b.t - t0).abs()))?;
    let acc = acceleration(&mid.v(), &Vec3::zeros(), params);
    fit_arc_cov(&rays, t0, &acc).map(|(l, v, cov)| Arc { l, v, t0, acc, cov })
}

/// Bounce points from the rays: arcs fitted 4-60 ms before and after each
/// bounce, meeting at the contact. A bounce is a segment change inside a
/// flight, or, where the tracker's ground was wrong and it lost the ball
/// at the bounce, the end of one flight falling and the start of the next
/// rising within 150 ms and a metre of where the first would be.
fn bounces(cams: &[Camera], fl: &[Vec<Node>], params: &BallParams) -> Vec<(usize, f64, Weighed)> {
    let all = by_id(cams);
    let mut out = Vec::new();
    for (k, f) in fl.iter().enumerate() {
        for w in f.windows(2) {
            if w[1].seg == w[0].seg {
                continue;
            }
            let tb = 0.5 * (w[0].t + w[1].t);
            let (Some(a), Some(b)) = (
                arc(
                    &all,
                    f.iter().filter(|n| n.seg == w[0].seg),
                    tb - 0.06,
                    tb - 0.004,
                    params,
                ),
                arc(
                    &all,
                    f.iter().filter(|n| n.seg == w[1].seg),
                    tb + 0.004,
                    tb + 0.06,
                    params,
                ),
            ) else {
                continue;
            };
            if let Some(p) = geometry::contact(&a, &b) {
                out.push((k, tb, p));
            }
        }
    }
    for (k, pair) in fl.windows(2).enumerate() {
        let (a, b) = (pair[0].last(), pair[1].first());
        let (Some(a), Some(b)) = (a, b) else {
            continue;
        };
        // Where the first flight, carried on horizontally, would be.
        let gap = b.t - a.t;
        let near = ((a.l() + a.v() * gap).xy() - b.l().xy()).norm() < 1.0;
        if !(gap > 0.0 && gap < 0.15 && a.v().z < 0.0 && b.v().z > 0.0 && near) {
            continue;
        }
        let tb = 0.5 * (a.t + b.t);
        let (Some(pa), Some(pb)) = (
            arc(&all, pair[0].iter(), a.t - 0.06, a.t, params),
            arc(&all, pair[1].iter(), b.t, b.t + 0.06, params),
        ) else {
            continue;
        };
        if let Some(p) = geometry::contact(&pa, &pb) {
            out.push((k, tb, p));
        }
    }
    out.sort_by(|x, y| x.1.total_cmp(&y.1));
    out
}

/// Writes `session` with `cams` as its calibration (stamps shifted by each
/// camera's clock offset, positions moved by `frame`), the old calibration
/// kept in the metadata.
fn write_session(
    session: &Path,
    out: &Path,
    cams: &[Camera],
    offsets: &BTreeMap<u8, f64>,
    frame: &(UnitQuaternion<f64>, Vec3),
    note: &str,
) -> anyhow::Result<PathBuf> {
    use crate::session::calibration::transform_of;
    let mut r = SessionReader::open(session)?;
    // Metadata comes first: read the old calibration up front.
    let old = crate::replay::read_cameras(session)?;
    let mut meta = r.metadata.clone();
    let previous: BTreeMap<String, serde_json::Value> = old
        .iter()
        .map(|c| {
            let q = c.rotation.quaternion();
            (
                format!("camera_{}", c.id),
                serde_json::json!({"center": [c.center.x, c.center.y, c.center.z], "rotation_xyzw": [q.i, q.j, q.k, q.w]}),
            )
        })
        .collect();
    meta.insert(
        "calibration_previous".into(),
        serde_json::to_string(&previous)?,
    );
    meta.insert("calibrated".into(), note.into());
    meta.insert("ground_z".into(), "0".into());
    let mut w = SessionWriter::create(out, &meta)?;
    let (q, o) = frame;
    let moved = |p: [f64; 3]| {
        let v = q * (Vec3::from(p) - o);
        [v.x, v.y, v.z]
    };
    let turned = |p: [f64; 3]| {
        let v = q * Vec3::from(p);
        [v.x, v.y, v.z]
    };
    while let Some(mut rec) = r.next() {
        match &mut rec.payload {
            Payload::Tf(tf) => {
                for t in &mut tf.transforms {
                    let id = camera_index(&t.child_frame_id);
                    if let Some(c) = id.and_then(|id| cams.iter().find(|c| c.id == id)) {
                        *t = transform_of(c, t.header.stamp_ns);
                    }
                }
            }
            Payload::CameraInfo { camera, info } => {
                if let Some(c) = cams.iter().find(|c| c.id == *camera) {
                    // The intrinsics as refined (the focal length, with
                    // `--focal`); everything else as recorded.
                    let fresh =
                        crate::session::calibration::camera_info_of(c, info.header.stamp_ns);
                    info.k = fresh.k;
                    info.p = fresh.p;
                }
            }
            Payload::Detection { camera, det } => {
                if let Some(off) = offsets.get(camera) {
                    det.header.stamp_ns -= ns(*off);
                }
            }
            Payload::TruthBall(b) => {
                b.position = moved(b.position);
                b.velocity = turned(b.velocity);
                b.spin = turned(b.spin);
            }
            Payload::TruthBounce(b) => b.position = moved(b.position),
            Payload::TruthSpin(s) => s.spin = turned(s.spin),
            _ => {}
        }
        w.write_record(&rec)?;
    }
    w.finish()
}

/// What one calibration works on, read once.
struct Input<'a> {
    session: &'a Path,
    /// Each round's re-tracked session.
    tmp: PathBuf,
    dets: Vec<(u8, f64, [f64; 2])>,
    opts: &'a Options,
    /// The clocks' reference: the camera the flights lean on most.
    reference: u8,
}

/// The calibration as it stands between rounds.
#[derive(Clone)]
struct Work {
    cams: Vec<Camera>,
    anchors: Vec<Camera>,
    reinit: Vec<bool>,
    counts: Vec<usize>,
    refined: Vec<bool>,
    offsets: BTreeMap<u8, f64>,
    fl: Vec<Vec<Node>>,
    /// The recorded world to this one.
    frame: (UnitQuaternion<f64>, Vec3),
    rounds: usize,
}

impl Work {
    /// This calibration's session, for tracking (`inp.tmp`).
    fn write_tmp(&self, inp: &Input) -> anyhow::Result<PathBuf> {
        write_session(
            inp.session,
            &inp.tmp,
            &self.cams,
            &self.offsets,
            &self.frame,
            "round",
        )
    }

    /// The flights tracked again with this calibration.
    fn retrack(&mut self, inp: &Input) -> anyhow::Result<()> {
        self.write_tmp(inp)?;
        self.fl = flights(&inp.tmp)?;
        Ok(())
    }

    /// One round: clock offsets (if asked), resection, re-tracking; how
    /// far the cameras moved.
    fn round(&mut self, inp: &Input, views: bool) -> anyhow::Result<(f64, f64)> {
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
    fn searched_clocks(&self, inp: &Input) -> BTreeMap<u8, f64> {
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
    fn settle_clocks(&mut self, inp: &Input) -> anyhow::Result<()> {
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
    fn bundle_clocks(inp: &Input, n: usize) -> bundle::Clocks {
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
    fn coefficients(inp: &Input) -> bundle::Coefficients {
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
    fn typical(&self, inp: &Input) -> f64 {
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
    fn phase(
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
    fn bundle(&mut self, inp: &Input) -> anyhow::Result<BundleReport> {
        self.write_tmp(inp)?;
        let fl = smoothed(&inp.tmp)?;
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
    fn hold_gauge(&mut self, recorded: &[Camera]) -> Option<GaugeReport> {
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
    fn level(&mut self, f: &(UnitQuaternion<f64>, Vec3)) {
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

/// The court plane from the bounces of these flights, and the levelling
/// it asks for.
struct Court {
    bounces: Vec<(usize, f64, Weighed)>,
    fitted: Option<geometry::PlaneFit>,
    outliers: usize,
    /// The fitted tilt, in standard errors from level.
    tilt_sigmas: Option<f64>,
    /// What the world is levelled to: the fitted plane, or, where its tilt
    /// is within `plan::TILT_SIGMAS` of level, the level plane through the
    /// kept bounces.
    target: Option<(f64, f64, f64, f64)>,
}

impl Court {
    fn find(cams: &[Camera], fl: &[Vec<Node>], params: &BallParams) -> Self {
        let bounces = bounces(cams, fl, params);
        let pts: Vec<Weighed> = bounces.iter().map(|b| b.2).collect();
        // Fewer than five bounces fit any plane too well to be trusted; a
        // bounce more than max(3 sigma, 2 cm) off the others' plane is
        // left out. Each bounce weighs by its height's variance (from its
        // two arcs): a deep bounce seen only from the far wall is known to
        // centimetres, one near the cameras to millimetres.
        let robust = geometry::fit_plane_robust(&pts, 0.5, 0.02, MIN_BOUNCES);
        let (mut tilt_sigmas, mut target) = (None, None);
        if let Some((fit, keep)) = &robust {
            let kept: Vec<Weighed> = pts
                .iter()
                .zip(keep)
                .filter(|(_, k)| **k)
                .map(|(p, _)| *p)
                .collect();
            let sig = geometry::slope_sigmas(&kept, fit.0, fit.1);
            tilt_sigmas = sig;
            target = if sig.is_some_and(|s| s > plan::TILT_SIGMAS) {
                Some(fit.0)
            } else {
                geometry::level_plane(&kept)
            };
        }
        Court {
            fitted: robust.as_ref().map(|r| r.0),
            outliers: robust
                .as_ref()
                .map_or(0, |r| r.1.iter().filter(|k| !**k).count()),
            bounces,
            tilt_sigmas,
            target,
        }
    }

    fn plane(&self) -> Option<(f64, f64, f64, f64)> {
        self.target
    }

    /// Whether levelling turns the world (and not only moves its height).
    fn turns(&self) -> bool {
        self.tilt_sigmas.is_some_and(|s| s > plan::TILT_SIGMAS)
    }
}

/// Calibrates `session` into `out`.
pub fn calibrate(session: &Path, out: &Path, opts: &Options) -> anyhow::Result<Report> {
    let params = BallParams::default();
    let g = params.gravity;
    let epoch = SessionTruth::read(session)?.epoch_ns;
    let dets = detections(session, epoch)?;
    let recorded = crate::replay::read_cameras(session)?;
    let fl0 = flights(session)?;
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
        tmp: out.with_extension("round.mcap"),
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
    let radius = BallParams::default().radius;
    let mut passes = Vec::new();
    let mut bundled = None;
    let (court, after, rows) = loop {
        let phases = match opts.rounds {
            plan::Rounds::Fixed(n) => {
                let v = if reconcile { n.div_ceil(2) } else { 0 };
                vec![
                    w.phase(&inp, true, v, false)?,
                    w.phase(&inp, false, n - v, false)?,
                ]
            }
            plan::Rounds::Auto => {
                let v = if reconcile { plan::MAX_ROUNDS } else { 0 };
                vec![
                    w.phase(&inp, true, v, true)?,
                    w.phase(&inp, false, plan::MAX_ROUNDS, true)?,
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
                bundled = Some(w.bundle(&inp)?);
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
        w.retrack(&inp)?;
        anyhow::ensure!(!w.fl.is_empty(), "no flight tracked in the levelled world");
    };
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
    write_session(session, out, &w.cams, &w.offsets, &w.frame, &note)?;
    let _ = std::fs::remove_file(&inp.tmp);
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
    let flights_out =
        w.fl.iter()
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
            .collect();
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
        flights: flights_out,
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

fn dets_shifted(
    dets: &[(u8, f64, [f64; 2])],
    offsets: &BTreeMap<u8, f64>,
) -> Vec<(u8, f64, [f64; 2])> {
    dets.iter()
        .map(|&(c, t, px)| (c, t - offsets.get(&c).copied().unwrap_or(0.0), px))
        .collect()
}

/// The leave-one-out residuals as CSV, one detection per line.
fn write_residuals(path: &Path, rows: &[Residual]) -> anyhow::Result<()> {
    use std::io::Write;
    let ctx = || format!("{}", path.display());
    let mut w = std::io::BufWriter::new(std::fs::File::create(path).with_context(ctx)?);
    writeln!(w, "camera,t_s,u,v,u_loo,v_loo,du_px_s,dv_px_s").with_context(ctx)?;
    for r in rows {
        writeln!(
            w,
            "{},{:.6},{:.3},{:.3},{:.3},{:.3},{:.1},{:.1}",
            r.cam,
            r.t,
            r.px[0],
            r.px[1],
            r.predicted[0],
            r.predicted[1],
            r.image_velocity[0],
            r.image_velocity[1]
        )
        .with_context(ctx)?;
    }
    w.flush().with_context(ctx)?;
    Ok(())
}

/// Every detection of each flight's span whose ray passes within 1.5 m of
/// the flight's ball, also the ones the tracker gated out: where one group
/// of cameras disagrees with the group that started the track (on the real
/// recording, the three cameras near the launch against the three 27 m
/// away, by up to 300 px), the tracker keeps the first group's view only,
/// and resection against those states could never reconcile the two.
fn flight_views(
    cams: &[Camera],
    fl: &[Vec<Node>],
    dets: &[(u8, f64, [f64; 2])],
    g: f64,
) -> Vec<Vec<Ray>> {
    let all = by_id(cams);
    fl.iter()
        .map(|f| {
            dets.iter()
                .filter_map(|&(cam, t, px)| {
                    let c = all[cam as usize].as_ref()?;
                    let (l, _) = ball_at(f, t, g)?;
                    let r = ray(c, &px, t);
                    (r.distance(&l) < 1.5).then_some(r)
                })
                .collect()
        })
        .collect()
}

/// The ball at `t` as the other cameras' views (+-20 ms) put it: a
/// ballistic fit to their rays, rays more than max(3 x median, 2 cm) off
/// dropped three times over. Each camera is resected against where the
/// others see the ball, never against states it helped make, and the
/// views closest to the ball fix its depth: the rays are compared in
/// metres.
fn other_views_point(
    fl: &[Vec<Node>],
    views: &[Vec<Ray>],
    cam: u8,
    t: f64,
    g: f64,
) -> Option<Vec3> {
    let mut near = others_near(&views[flight_of(fl, t)?], cam, t);
    let mut fit = fit_ballistic(&near, t, g)?;
    for _ in 0..3 {
        let arc = Ballistic {
            t0: t,
            p0: fit.0,
            v0: fit.1,
            g,
        };
        let d: Vec<f64> = near.iter().map(|r| r.distance(&arc.at(r.t).0)).collect();
        let keep = (3.0 * quantile(&mut d.clone(), 0.5)?).max(0.02);
        near = near
            .into_iter()
            .zip(d)
            .filter_map(|(r, d)| (d <= keep).then_some(r))
            .collect();
        fit = fit_ballistic(&near, t, g)?;
    }
    Some(fit.0)
}

/// Per camera: its anchor (where its priors pull), whether it was started
/// afresh, how many correspondences its last resection had and whether it
/// was ever refined.
struct Anchors<'a> {
    anchors: &'a mut [Camera],
    reinit: &'a mut [bool],
    counts: &'a mut [usize],
    refined: &'a mut [bool],
}

/// Correspondences a camera needs to be resected.
pub const MIN_CORRESPONDENCES: usize = 20;

/// One round of resection: each camera against the smoothed flights, or
/// against the other cameras' views where `views` are given; a camera
/// whose recorded pose explains too little in the first round starts
/// afresh from RANSAC.
#[allow(clippy::too_many_arguments)] // one round's whole state
fn resect(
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

/// The levelled world: the court plane (a, b, c of z = a x + b y + c, the
/// contact plane of the bounces) made z = 0, as a rotation and an origin.
fn level(plane: (f64, f64, f64, f64), radius: f64) -> (UnitQuaternion<f64>, Vec3) {
    let (a, b, c, _) = plane;
    let n = Vec3::new(-a, -b, 1.0).normalize();
    let q =
        UnitQuaternion::rotation_between(&n, &Vec3::z()).unwrap_or_else(UnitQuaternion::identity);
    // The court lies R below the contact plane, along its normal.
    let o = Vec3::new(0.0, 0.0, c) - n * radius;
    (q, o)
}

/// What calibrate did to each camera.
fn camera_reports(
    recorded: &[Camera],
    cams: &[Camera],
    before: &BTreeMap<u8, Loo>,
    after: &BTreeMap<u8, Loo>,
    offsets: &BTreeMap<u8, f64>,
    counts: &[usize],
    reinit: &[bool],
) -> BTreeMap<String, CameraReport> {
    let mut cameras = BTreeMap::new();
    for (i, c) in cams.iter().enumerate() {
        let r0 = &recorded[i];
        cameras.insert(
            format!("camera_{}", c.id),
            CameraReport {
                before: before.get(&c.id).copied().unwrap_or_default(),
                after: after.get(&c.id).copied().unwrap_or_default(),
                correspondences: counts[i],
                reinitialised: reinit[i],
                left_as_recorded: None,
                rotation_change_deg: r0.rotation.angle_to(&c.rotation).to_degrees(),
                center_change_m: (c.center - r0.center).norm(),
                clock_offset_ms: offsets.get(&c.id).copied().unwrap_or(0.0) * 1e3,
                focal_change_pct: (c.intrinsics.fx / r0.intrinsics.fx - 1.0) * 100.0,
            },
        );
    }
    cameras
}

#[cfg(test)]
mod tests {
    use super::{CameraReport, Loo};

    fn report(before: (Option<f64>, usize), after: (Option<f64>, usize)) -> CameraReport {
        let loo = |(median, n)| Loo {
            median,
            p90: median,
            n,
        };
        CameraReport {
            before: loo(before),
            after: loo(after),
            correspondences: 0,
            reinitialised: false,
            left_as_recorded: None,
            rotation_change_deg: 0.0,
            center_change_m: 0.0,
            clock_offset_ms: 0.0,
            focal_change_pct: 0.0,
        }
    }

    #[test]
    fn a_camera_is_worse_when_its_residuals_grow_or_it_is_lost() {
        assert_eq!(report((Some(8.0), 200), (Some(1.3), 210)).worse(), None);
        assert_eq!(report((Some(1.0), 200), (Some(1.09), 200)).worse(), None);
        // The pose camera sees no ball, before or after.
        assert_eq!(report((None, 0), (None, 0)).worse(), None);
        assert_eq!(report((None, 0), (Some(1.8), 249)).worse(), None);
        let why = |b, a| report(b, a).worse().unwrap();
        assert_eq!(
            why((Some(1.0), 200), (Some(1.2), 200)),
            "median 1.00 -> 1.20 px"
        );
        assert_eq!(
            why((None, 0), (Some(91.2), 18)),
            "median 91.20 px, none before"
        );
        assert_eq!(
            why((Some(62.1), 213), (None, 0)),
            "lost every residual (213 before)"
        );
        assert_eq!(
            why((Some(91.0), 206), (Some(36.7), 8)),
            "8 residuals of 206 before"
        );
    }
}
