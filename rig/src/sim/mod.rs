//! The simulator: a session as the rig would record it, with truth.
//!
//! Shots are planned one at a time and written window by window (pose lead,
//! flight, handling gap), so memory stays flat however long the session.

pub mod detections;
pub mod oracle;
pub mod pose;
pub mod rig;
pub mod shots;

use crate::session::calibration::{camera_info_of, frame_name, transform_of};
use crate::session::msgs::*;
use crate::session::writer::WriteError;
use crate::session::SessionWriter;
use ballrig_estimator::physics::{BallParams, Vec3};
use ballrig_timing::time::SessionTime;
use detections::{CameraStream, Emitted, StreamOptions, StreamStats};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rig::{RigOptions, SimCamera};
use shots::{Player, Profile, Shot};
use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap};
use std::path::Path;

/// Session epoch: 2026-01-01T00:00:00Z, so stamps look like a real rig's.
pub const EPOCH_NS: i64 = 1_767_225_600_000_000_000;

/// Everything that shapes a simulated session.
#[derive(Clone, Debug)]
pub struct SimOptions {
    pub shots: u32,
    pub seed: u64,
    /// Seed of the cameras' own draws alone (frame timing, clock offset,
    /// pixel noise, dropout, false positives); None: `seed`. Another value
    /// sees the same shots with the same rig again, as another recording
    /// of them would, so an estimate's spread over such draws is its
    /// noise's.
    pub detection_seed: Option<u64>,
    pub profile: Profile,
    pub players: usize,
    pub rig: RigOptionsSer,
    pub stream: StreamOptions,
    pub pose_rate_hz: f64,
    /// Rate of /truth/ball, Hz.
    pub truth_rate_hz: f64,
    /// The world the shots' constants are drawn from.
    pub world: ballrig_estimator::physics::truth::World,
}

/// The rig options that the CLI sets.
#[derive(Clone, Copy, Debug)]
pub struct RigOptionsSer {
    pub cameras: usize,
    pub distortion: bool,
}

impl Default for SimOptions {
    fn default() -> Self {
        Self {
            shots: 20,
            seed: 1,
            detection_seed: None,
            profile: Profile::Competitive,
            players: 2,
            rig: RigOptionsSer {
                cameras: 6,
                distortion: true,
            },
            stream: StreamOptions::default(),
            pose_rate_hz: 60.0,
            truth_rate_hz: 500.0,
            world: ballrig_estimator::physics::truth::World::BUILT_IN,
        }
    }
}

/// What the simulator made, for its report.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct SimReport {
    pub shots: u32,
    pub duration_s: f64,
    pub messages: u64,
    pub cameras: BTreeMap<u8, CameraReport>,
    pub in_flight_s: f64,
}

#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct CameraReport {
    pub stats: StreamStats,
    pub dropout_setting: f64,
    pub false_positive_setting: f64,
    pub clock_offset_us: f64,
}

enum Body {
    Det(BallDetection, u8),
    Pose(PoseKeypoints),
    Shot(ShotEvent),
    Truth(BallStateMsg),
    Bounce(BallBounce),
    Spin(SpinLabel),
}

struct Pending {
    log: u64,
    publish: u64,
    seq: u64,
    body: Body,
}

impl PartialEq for Pending {
    fn eq(&self, o: &Self) -> bool {
        (self.log, self.seq) == (o.log, o.seq)
    }
}
impl Eq for Pending {}
impl PartialOrd for Pending {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Pending {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        (self.log, self.seq).cmp(&(o.log, o.seq))
    }
}

fn ns(t: f64) -> i64 {
    SessionTime::from_secs(t).stamp(EPOCH_NS)
}

fn rng(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream);
    r
}

struct Queue {
    heap: BinaryHeap<Reverse<Pending>>,
    seq: u64,
}

impl Queue {
    fn push(&mut self, log: f64, publish: f64, body: Body) {
        self.seq += 1;
        self.heap.push(Reverse(Pending {
            log: ns(log) as u64,
            publish: ns(publish) as u64,
            seq: self.seq,
            body,
        }));
    }

    /// Writes every message logged before `until` (all when None).
    fn flush(&mut self, w: &mut SessionWriter, until: Option<f64>) -> Result<u64, WriteError> {
        let limit = until.map(|t| ns(t) as u64).unwrap_or(u64::MAX);
        let mut n = 0;
        while self.heap.peek().is_some_and(|p| p.0.log < limit) {
            let Reverse(p) = self.heap.pop().expect("peeked");
            match &p.body {
                Body::Det(d, cam) => {
                    w.write(&format!("/{}/ball", frame_name(*cam)), p.log, p.publish, d)?
                }
                Body::Pose(m) => w.write("/pose/keypoints", p.log, p.publish, m)?,
                Body::Shot(m) => w.write("/shots", p.log, p.publish, m)?,
                Body::Truth(m) => w.write("/truth/ball", p.log, p.publish, m)?,
                Body::Bounce(m) => w.write("/truth/bounce", p.log, p.publish, m)?,
                Body::Spin(m) => w.write("/truth/spin", p.log, p.publish, m)?,
            }
            n += 1;
        }
        Ok(n)
    }
}

/// Projects keypoints through the pose camera with noise and losses.
fn pose_message(
    cam: &SimCamera,
    points: &[Vec3; pose::HALPE26],
    sigma: f64,
    t: f64,
    track: i32,
    rng: &mut ChaCha8Rng,
) -> PoseKeypoints {
    let n = Normal::new(0.0, sigma).unwrap();
    let mut msg = PoseKeypoints {
        header: Header::new(ns(t), frame_name(cam.truth.id)),
        layout: "halpe26".into(),
        track_id: track,
        box_score: rng.random_range(1.5..3.0),
        ..Default::default()
    };
    for p in points {
        let px = cam.truth.project(p).unwrap_or([f64::NAN, f64::NAN]);
        let (mut u, mut v) = (px[0] + n.sample(rng), px[1] + n.sample(rng));
        let mut score = rng.random_range(0.6..0.95);
        if rng.random_bool(0.03) {
            // A missed keypoint: AlphaPose still reports one, with a low score.
            u += 30.0 * n.sample(rng) / sigma;
            v += 30.0 * n.sample(rng) / sigma;
            score = rng.random_range(0.0..0.15);
        }
        msg.x.push(u as f32);
        msg.y.push(v as f32);
        msg.score.push(score as f32);
    }
    msg
}

/// The rig and the players, drawn from the seed's rig stream.
fn draw_rig(opts: &SimOptions) -> (Vec<SimCamera>, SimCamera, Vec<Player>) {
    let rig_opts = RigOptions {
        cameras: opts.rig.cameras,
        distortion: opts.rig.distortion,
        ..RigOptions::default()
    };
    let mut rig_rng = rng(opts.seed, 1);
    let cams = rig::ball_cameras(&rig_opts, &mut rig_rng);
    let pose_cam = rig::pose_camera(&rig_opts, &mut rig_rng);
    let players: Vec<Player> = (0..opts.players.max(1))
        .map(|i| Player::draw(opts.profile, i, &mut rig_rng))
        .collect();
    (cams, pose_cam, players)
}

/// The shots one after the other, each with its window (pose lead,
/// flight, handling gap), from the seed's shot stream.
struct ShotPlan {
    rng: ChaCha8Rng,
    window_start: f64,
    world: ballrig_estimator::physics::truth::World,
}

impl ShotPlan {
    /// The pose stream's lead before each contact, s.
    const POSE_LEAD: f64 = 2.0;

    fn new(seed: u64, world: ballrig_estimator::physics::truth::World) -> Self {
        Self {
            rng: rng(seed, 2),
            window_start: 0.05,
            world,
        }
    }

    /// Shot `id`, its window, and the flight's end.
    fn next(&mut self, id: u32, players: &[Player]) -> Result<(Shot, (f64, f64), f64), SimError> {
        let contact = self.window_start + Self::POSE_LEAD;
        let shot = draw_shot(
            id,
            players,
            contact,
            BallParams::default(),
            &self.world,
            &mut self.rng,
        )?;
        let (_, flight_end) = shot.flight.span();
        let window = (
            self.window_start,
            flight_end + self.rng.random_range(0.2..1.2),
        );
        self.window_start = window.1;
        Ok((shot, window, flight_end))
    }
}

/// The shots a session simulated with `opts` holds, with their per-shot
/// truth parameters and flights (what [`simulate`] draws, in its order).
pub fn shots(opts: &SimOptions) -> Result<Vec<Shot>, SimError> {
    let (_, _, players) = draw_rig(opts);
    let mut plan = ShotPlan::new(opts.seed, opts.world);
    (0..opts.shots)
        .map(|id| plan.next(id, &players).map(|(s, _, _)| s))
        .collect()
}

/// Why a session could not be simulated.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The world drawn (`--world mismatch`) lets no shot land in 200 draws.
    #[error("shot {shot}: no draw lands in the court")]
    NoLanding { shot: u32 },
    #[error(transparent)]
    Write(#[from] WriteError),
}

/// Simulates a session into `out`.
pub fn simulate(opts: &SimOptions, out: &Path) -> Result<SimReport, SimError> {
    let (cams, pose_cam, players) = draw_rig(opts);
    let mut streams: Vec<CameraStream> = cams
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let seed = opts.detection_seed.unwrap_or(opts.seed);
            CameraStream::new(*c, opts.stream, rng(seed, 100 + i as u64))
        })
        .collect();
    let mut plan = ShotPlan::new(opts.seed, opts.world);
    let mut pose_rng = rng(opts.seed, 3);

    let mut w = SessionWriter::create(out, &metadata(opts, &players, &pose_cam))?;
    // Calibration first, before any detection.
    let all: Vec<&SimCamera> = cams.iter().chain(std::iter::once(&pose_cam)).collect();
    write_calibration(&mut w, &all)?;

    let mut q = Queue {
        heap: BinaryHeap::new(),
        seq: 0,
    };
    let mut report = SimReport::default();
    let mut messages = 1 + all.len() as u64;
    let mut emitted = Vec::new();
    for id in 0..opts.shots {
        let (shot, (window_start, window_end), flight_end) = plan.next(id, &players)?;
        report.in_flight_s += flight_end - shot.contact_time;
        let player = &players[shot.player];

        // Camera frames.
        for s in streams.iter_mut() {
            emitted.clear();
            s.frames(window_start, window_end, Some(&shot), ns, &mut emitted);
            for Emitted {
                log_time,
                publish_time,
                camera,
                det,
                ..
            } in emitted.drain(..)
            {
                q.push(log_time, publish_time, Body::Det(det, camera));
            }
        }
        queue_poses(
            &mut q,
            &shot,
            player,
            &pose_cam,
            (window_start, window_end),
            opts.pose_rate_hz,
            &mut pose_rng,
        );
        queue_truth(&mut q, &shot, id, &player.name, opts.truth_rate_hz);
        messages += q.flush(&mut w, Some(window_end))?;
    }
    messages += q.flush(&mut w, None)?;
    w.finish()?;
    report.shots = opts.shots;
    report.duration_s = plan.window_start;
    report.messages = messages;
    for s in &streams {
        report.cameras.insert(
            s.cam.truth.id,
            CameraReport {
                stats: s.stats,
                dropout_setting: s.dropout_rate,
                false_positive_setting: s.fp_rate,
                clock_offset_us: s.clock_offset * 1e6,
            },
        );
    }
    Ok(report)
}

/// The session's metadata record.
fn metadata(
    opts: &SimOptions,
    players: &[Player],
    pose_cam: &SimCamera,
) -> BTreeMap<String, String> {
    let mut meta = BTreeMap::new();
    meta.insert("source".into(), "simulator".into());
    meta.insert("seed".into(), opts.seed.to_string());
    if let Some(d) = opts.detection_seed {
        meta.insert("detection_seed".into(), d.to_string());
    }
    meta.insert("profile".into(), opts.profile.name().into());
    meta.insert("shots".into(), opts.shots.to_string());
    meta.insert("cameras".into(), opts.rig.cameras.to_string());
    meta.insert("pose_camera".into(), frame_name(pose_cam.truth.id));
    meta.insert(
        "players".into(),
        players
            .iter()
            .map(|p| p.name.clone())
            .collect::<Vec<_>>()
            .join(","),
    );
    if opts.world != ballrig_estimator::physics::truth::World::BUILT_IN {
        // Which world the session is from, so a figure on it says so.
        let w = &opts.world;
        meta.insert(
            "world".into(),
            format!(
                "mismatch: C_D {:.3}, lift scale {:.3}, spin decay {:.1}-{:.1} s, mu {:.3}, e_z at 8 m/s {:.3} (e_rest {:.3}, e_fall {:.4})",
                w.c_d.0,
                w.lift_scale.0,
                w.spin_decay_tau.0,
                w.spin_decay_tau.1,
                w.mu.0,
                (w.e_rest - 8.0 * w.e_fall).clamp(0.5, w.e_rest),
                w.e_rest,
                w.e_fall
            ),
        );
    }
    meta.insert("description".into(), "simulated by ballrig simulate".into());
    meta
}

/// Every camera's calibration as recorded (/tf_static, camera_info), at
/// the session's start.
fn write_calibration(w: &mut SessionWriter, all: &[&SimCamera]) -> Result<(), WriteError> {
    let tf = TfMessage {
        transforms: all
            .iter()
            .map(|c| transform_of(&c.recorded, ns(0.0)))
            .collect(),
    };
    w.write("/tf_static", ns(0.0) as u64, ns(0.0) as u64, &tf)?;
    for c in all {
        let topic = format!("/{}/camera_info", frame_name(c.recorded.id));
        w.write(
            &topic,
            ns(0.0) as u64,
            ns(0.0) as u64,
            &camera_info_of(&c.recorded, ns(0.0)),
        )?;
    }
    Ok(())
}

/// A shot by a drawn player that lands in the court (up to 200 draws).
fn draw_shot(
    id: u32,
    players: &[Player],
    contact: f64,
    base: BallParams,
    world: &ballrig_estimator::physics::truth::World,
    rng: &mut ChaCha8Rng,
) -> Result<Shot, SimError> {
    let player_idx = rng.random_range(0..players.len());
    for _ in 0..200 {
        if let Some(shot) = shots::plan_shot(
            id,
            player_idx,
            &players[player_idx],
            contact,
            base,
            world,
            rng,
        ) {
            return Ok(shot);
        }
    }
    Err(SimError::NoLanding { shot: id })
}

/// The pose camera's frames of the shot: the hitter and a bystander, from
/// the window's start to 0.6 s after the contact.
fn queue_poses(
    q: &mut Queue,
    shot: &Shot,
    player: &Player,
    pose_cam: &SimCamera,
    (window_start, window_end): (f64, f64),
    pose_rate_hz: f64,
    pose_rng: &mut ChaCha8Rng,
) {
    let contact = shot.contact_time;
    let bystander = Vec3::new(-16.0, 5.5, 0.0);
    // Pose frames: hitter and bystander, from the lead to 0.6 s after.
    let dt = 1.0 / pose_rate_hz;
    let mut k = (window_start / dt).ceil() as i64;
    loop {
        let t = k as f64 * dt;
        k += 1;
        if t >= (contact + 0.6).min(window_end) {
            break;
        }
        if pose_rng.random_bool(0.02) {
            continue; // a frame AlphaPose dropped
        }
        let latency = 0.035 + pose_rng.random_range(0.0..0.01);
        let hitter =
            pose::hitter_keypoints(&shot.swing, &shot.hitter_pos, player.height, t - contact);
        let m = pose_message(pose_cam, &hitter, player.keypoint_noise, t, 1, pose_rng);
        q.push(t + latency, t + latency - 1e-3, Body::Pose(m));
        let b = pose::bystander_keypoints(&bystander, t);
        let m = pose_message(pose_cam, &b, player.keypoint_noise, t, 2, pose_rng);
        q.push(t + latency, t + latency - 1e-3, Body::Pose(m));
    }
}

/// The shot's truth: its event, its spin label, the ball at `truth_rate_hz`
/// and its bounces.
fn queue_truth(q: &mut Queue, shot: &Shot, id: u32, hitter: &str, truth_rate_hz: f64) {
    let contact = shot.contact_time;
    // Truth.
    q.push(
        contact,
        contact,
        Body::Shot(ShotEvent {
            header: Header::new(ns(contact), "world"),
            shot_id: id,
            hitter: hitter.to_string(),
        }),
    );
    let w0 = shot.launch.w;
    q.push(
        contact,
        contact,
        Body::Spin(SpinLabel {
            header: Header::new(ns(contact), "world"),
            shot_id: id,
            spin: [w0.x, w0.y, w0.z],
            source: "simulator".into(),
        }),
    );
    let tdt = 1.0 / truth_rate_hz;
    let mut k = 0;
    while let Some(s) = shot.flight.state_at(contact + k as f64 * tdt) {
        let t = contact + k as f64 * tdt;
        k += 1;
        q.push(
            t,
            t,
            Body::Truth(BallStateMsg {
                header: Header::new(ns(t), "world"),
                shot_id: id,
                position: s.p.into(),
                velocity: s.v.into(),
                spin: s.w.into(),
            }),
        );
    }
    for (i, b) in shot.flight.bounces.iter().enumerate() {
        q.push(
            b.t,
            b.t,
            Body::Bounce(BallBounce {
                header: Header::new(ns(b.t), "world"),
                shot_id: id,
                index: i as u32 + 1,
                position: b.p.into(),
            }),
        );
    }
}
