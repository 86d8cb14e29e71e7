//! The results file (results-format.md): what a replay writes and gates and
//! reports read. Keys are a contract; more may be added.

use crate::scoring::LandingRmse;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct Pct {
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
}

impl From<ballrig_timing::histogram::Percentiles> for Pct {
    fn from(p: ballrig_timing::histogram::Percentiles) -> Self {
        Pct {
            p50: p.p50,
            p99: p.p99,
            max: p.max,
        }
    }
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct LatencyBlock {
    pub compute: Option<Pct>,
    pub end_to_end: Option<Pct>,
    pub pacing_error: Option<Pct>,
}

#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct DetectionCounts {
    pub received: u64,
    pub used: u64,
    pub rejected: u64,
    pub late: u64,
    /// Beyond the spec: kept while a track started, gated as outliers,
    /// dropped as network duplicates, lost by the injected network.
    #[serde(default)]
    pub buffered: u64,
    #[serde(default)]
    pub gated: u64,
    #[serde(default)]
    pub duplicates: u64,
    #[serde(default)]
    pub lost_in_network: u64,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct StageBlock {
    pub mean: [Option<f64>; 4],
    pub std: [Option<f64>; 4],
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct LandingBlock {
    pub first: StageBlock,
    pub second: StageBlock,
}

impl From<&LandingRmse> for LandingBlock {
    fn from(l: &LandingRmse) -> Self {
        LandingBlock {
            first: StageBlock {
                mean: l.first.mean,
                std: l.first.std,
            },
            second: StageBlock {
                mean: l.second.mean,
                std: l.second.std,
            },
        }
    }
}

/// How a replay ran.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// As fast as possible, deterministic.
    Fast,
    /// Paced against the clock.
    Realtime,
}

impl Mode {
    pub fn name(self) -> &'static str {
        match self {
            Mode::Fast => "fast",
            Mode::Realtime => "realtime",
        }
    }
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What a replay was scored against.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TruthKind {
    /// The session's own truth topics.
    Session,
    /// A trajectory the session carries from other code (a recording's
    /// published triangulation), and the bounces found from it.
    Reference,
    /// Bounces found from the detections alone (`observed`), sharing no
    /// code or model with the trackers scored.
    Observed,
    /// A field recording's flights smoothed in batch by the factor graph,
    /// their bounces taken as the truth: the tracker's own model, so only
    /// by option.
    Hindsight,
}

impl std::fmt::Display for TruthKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            TruthKind::Session => "session",
            TruthKind::Reference => "reference",
            TruthKind::Observed => "observed",
            TruthKind::Hindsight => "hindsight",
        })
    }
}

/// Which truth a replay is scored against (`--truth`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum TruthChoice {
    /// The session's own truth (its `/truth` topics, or the reference it
    /// carries); observed truth where it has none.
    #[default]
    Auto,
    /// Bounces found from the detections, whatever the session carries.
    Observed,
    /// The factor graph's smoother over each whole flight.
    Hindsight,
}

/// The ball constants of a run (`--ball`, `--bounce`).
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct BallBlock {
    pub bounce: crate::ball::BounceKind,
    pub drag_coefficient: f64,
    pub lift_scale: f64,
    /// The slip bounce's restitution law and friction (absent with grip,
    /// whose e_z is constant).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub restitution_e0: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub restitution_e1: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub friction: Option<f64>,
    /// The grip bounce's constant restitution.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub e_z: Option<f64>,
    /// Where the factor graph learned the court (`--court learned`): its
    /// estimate after the session's flights; the values above are the
    /// prior it started from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub learned: Option<LearnedBlock>,
}

/// The court's constants a factor graph learned over a session: each
/// value with its marginal std, and the flights (with a bounce) that
/// informed them.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct LearnedBlock {
    pub restitution_e0: Estimate,
    pub restitution_e1: Estimate,
    pub friction: Estimate,
    pub flights: u32,
}

/// A value and its std.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct Estimate {
    pub value: f64,
    pub sigma: f64,
}

impl LearnedBlock {
    pub fn of(c: &ballrig_estimator::tracker::LearnedCourt) -> Self {
        let e = |k: usize| Estimate {
            value: c.mean[k],
            sigma: c.sigma[k],
        };
        Self {
            restitution_e0: e(0),
            restitution_e1: e(1),
            friction: e(2),
            flights: c.flights,
        }
    }
}

impl BallBlock {
    pub fn of(p: &ballrig_estimator::physics::BallParams) -> Self {
        use ballrig_estimator::physics::Bounce;
        let (bounce, slip) = match p.bounce {
            Bounce::Grip => (crate::ball::BounceKind::Grip, None),
            Bounce::Slip(s) => (crate::ball::BounceKind::Slip, Some(s)),
        };
        Self {
            bounce,
            drag_coefficient: p.c_d,
            lift_scale: p.lift_scale,
            restitution_e0: slip.map(|s| s.e0),
            restitution_e1: slip.map(|s| s.e1),
            friction: slip.map(|s| s.mu),
            e_z: slip.is_none().then_some(p.e_z),
            learned: None,
        }
    }
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Results {
    pub ballrig_results: u32,
    pub session: String,
    pub estimator: crate::drive::EstimatorKind,
    pub spin_prior: crate::drive::SpinPriorMode,
    pub mode: Mode,
    pub shots: u64,
    pub detections: DetectionCounts,
    pub latency_us: LatencyBlock,
    /// All the tracker's work per detection: the statement's compute plus
    /// the deferred step after it (re-folds), what a shared core and a fast
    /// replay pay; `compute` leaves that step out (results-format.md).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub work_us: Option<Pct>,
    pub deadline_misses: u64,
    pub landing_rmse_m: LandingBlock,
    /// When a landing was in force, not only how good it was
    /// (`scoring::timeliness`): per stage the fraction of detections with
    /// one, the time to the first, and the error at fixed times before the
    /// bounce.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub landing_coverage: Option<crate::scoring::timeliness::CoverageBlock>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_statement_s: Option<crate::scoring::timeliness::FirstStatementBlock>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub landing_at_horizon_m: Option<crate::scoring::timeliness::HorizonBlock>,
    /// The report's curve: the error against time before the bounce.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub landing_before_bounce_m: Option<crate::scoring::timeliness::BeforeBounceCurve>,
    pub spin_prior_rmse_hz: Option<f64>,
    pub truth: TruthKind,
    /// Landings the truth could not fix, each with why: not scored, never
    /// filled in from elsewhere.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub unscored: Vec<crate::observed::Unscored>,
    /// False when the replay was stopped (Ctrl-C, SIGTERM) before the end.
    pub complete: bool,
    /// Tracks reset by a failed solve, with the reason.
    #[serde(default)]
    pub track_resets: Vec<String>,
    /// Problems the session reader found (counted, skipped).
    #[serde(default)]
    pub session_problems: BTreeMap<crate::session::ProblemKind, u64>,
    /// Wall time of the replay, s, and its speed against the session.
    #[serde(default)]
    pub wall_s: f64,
    #[serde(default)]
    pub speed_x: f64,
    /// With the udp transport: what the field service received.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub serve: Option<ServeCounters>,
    /// CPU time the hypervisor took from this machine during a real-time
    /// run, ms (Linux /proc/stat): stalls no pacing can avoid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub steal_ms: Option<f64>,
    /// Real time: the deepest the tracker's queue got, deliveries processed
    /// out of their arrival order, and whether the replayer had FIFO priority.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub queue_depth_max: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub out_of_order: Option<u64>,
    /// Calibration health: per camera, the post-fit reprojection residuals
    /// of its detections against the track, and the cameras whose residuals
    /// are far above the others' (or above 5 px at the median).
    #[serde(default)]
    pub camera_residuals_px: BTreeMap<String, CameraResidual>,
    #[serde(default)]
    pub suspect_cameras: Vec<u8>,
    /// Detections dropped by `--exclude-camera`.
    #[serde(default)]
    pub excluded: u64,
    /// Per shot, for reports: truth, stated landings by stage, error curves.
    #[serde(default)]
    pub shots_detail: Vec<crate::scoring::ShotDetail>,
    /// Compute, end-to-end and pacing CDFs: (quantile, us).
    #[serde(default)]
    pub latency_cdf_us: std::collections::BTreeMap<String, Vec<(f64, f64)>>,
    /// With `--spin-prior tcn`: what the network did.
    #[serde(default)]
    pub tcn: Option<TcnBlock>,
    /// With `--dut`: the tracker under test and what it did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dut: Option<DutBlock>,
    /// The model's ball and bounce the rig's own tracker ran with (absent
    /// for a tracker under test, whose model is its own).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ball: Option<BallBlock>,
    /// Why the run's outputs are not complete (e.g. the estimates MCAP hit
    /// a full disk), where they are not.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub incomplete: Option<String>,
}

/// What arrived, by kind of damage.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ServeCounters {
    pub datagrams: u64,
    pub valid: u64,
    pub truncated: u64,
    pub oversized: u64,
    pub wrong_magic: u64,
    pub bad_version: u64,
    pub bad_checksum: u64,
    pub unknown_kind: u64,
    pub unknown_camera: u64,
    pub predictions_sent: u64,
    /// Valid detections dropped unprocessed because they were already
    /// older than the shedding age when read (the service is behind).
    #[serde(default)]
    pub shed_stale: u64,
    /// Datagrams the kernel dropped at this socket (its receive buffer
    /// full), from /proc/net/udp; `None` (null) where that could not be
    /// read, or was not (a replay's own socket), never a 0 that was not
    /// measured.
    #[serde(default)]
    pub kernel_drops: Option<u64>,
}

/// A tracker under test (`--dut`), as the rig saw it from outside.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct DutBlock {
    /// Where the rig sent the datagrams.
    pub addr: String,
    /// What its hello said, if it sent one.
    pub name: Option<String>,
    pub version: Option<String>,
    /// `--dut-cmd`: the command the rig started, whether it said it was
    /// ready (a line on standard output) and how it ended.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ready: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ended: Option<String>,
    /// Its standard error, kept beside the results up to
    /// `replay::dut::STDERR_CAP_BYTES`; what was dropped past the cap.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stderr: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stderr_dropped_bytes: Option<u64>,
    /// Detections sent (first copies) and valid predictions received.
    pub detections_sent: u64,
    pub predictions: u64,
    /// Detections no prediction named.
    pub never_answered: u64,
    /// Predictions naming an older detection than one already answered.
    pub stale: u64,
    /// Predictions naming a sequence number the rig never sent.
    pub unknown_seq: u64,
    /// Predictions that arrived before the detection they name was sent:
    /// counted, never scored or timed.
    #[serde(default)]
    pub acausal: u64,
    /// Datagrams that were not a prediction or a hello, by kind of damage.
    pub malformed: BTreeMap<String, u64>,
    /// Seconds from the first detection sent to the first valid
    /// prediction; `None`: none came.
    pub first_prediction_s: Option<f64>,
    /// Answers the kernel dropped on the rig's socket (its buffer full),
    /// from /proc/net/udp; `None` where that could not be read.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kernel_drops: Option<u64>,
    /// How long the rig listened after its last send: until every
    /// detection was answered, the tracker fell quiet, or the linger ran out.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub listened_s: Option<f64>,
    /// Over ROS 2 (`--dut-ros2`): the domain, the topics and discovery.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ros2: Option<Ros2Block>,
}

/// A tracker under test that is a ROS 2 node.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Ros2Block {
    pub domain: u16,
    /// Where it published its answers.
    pub prediction_topic: String,
    /// The session's topics the rig published, with their QoS.
    pub topics: Vec<String>,
    /// From the rig's participant starting to every topic matched, s.
    pub discovery_s: f64,
    /// Deliveries the rig had no message for (never expected: counted).
    pub unpublished: u64,
    /// DDS writes that failed.
    pub write_errors: u64,
}

/// The TCN spin prior's part of a replay.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct TcnBlock {
    pub model: String,
    /// Shots the network gave a prior to.
    pub priors: u64,
    /// Shots it could not (and why): they kept the `none` prior.
    pub failures: Vec<String>,
    /// Window and inference time per shot, us (median and max).
    pub inference_us_p50: Option<f64>,
    pub inference_us_max: Option<f64>,
    pub pose_frames: u64,
}

#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct CameraResidual {
    pub n: u64,
    /// None when none of the camera's detections was used.
    pub median: Option<f64>,
    pub p90: Option<f64>,
    /// Detections received from the camera and used by the tracker.
    #[serde(default)]
    pub received: u64,
    #[serde(default)]
    pub used: u64,
}

/// Per-camera residual summaries and the suspects: a median above
/// `limit_px`, or above three times the median of the cameras' medians, or
/// a camera whose detections the tracker almost never uses (under a
/// quarter of the typical camera's share).
pub fn camera_health(
    h: &[ballrig_estimator::tracker::ResidualHistogram],
    per_camera: &[(u64, u64)],
    limit_px: f64,
) -> (BTreeMap<String, CameraResidual>, Vec<u8>) {
    let mut out = BTreeMap::new();
    for (id, &(received, used)) in per_camera.iter().enumerate() {
        if received == 0 {
            continue;
        }
        let hist = h.get(id);
        let (m, p) = hist
            .map(|x| (x.quantile(0.5), x.quantile(0.9)))
            .unwrap_or((None, None));
        out.insert(
            id.to_string(),
            CameraResidual {
                n: hist.map(|x| x.count()).unwrap_or(0),
                median: m,
                p90: p,
                received,
                used,
            },
        );
    }
    let mut shares: Vec<f64> = out
        .values()
        .map(|c| c.used as f64 / c.received as f64)
        .collect();
    shares.sort_by(f64::total_cmp);
    let typical_share = shares.get(shares.len() / 2).copied().unwrap_or(0.0);
    let unused: Vec<u8> = out
        .iter()
        .filter(|(_, c)| {
            c.received >= 100 && (c.used as f64 / c.received as f64) < 0.25 * typical_share
        })
        .filter_map(|(id, _)| id.parse().ok())
        .collect();
    let out: BTreeMap<String, CameraResidual> = out;
    let mut medians: Vec<f64> = out.values().filter_map(|c| c.median).collect();
    medians.sort_by(f64::total_cmp);
    let typical = medians.get(medians.len() / 2).copied().unwrap_or(0.0);
    let mut suspects: Vec<u8> = out
        .iter()
        .filter(|(_, c)| {
            c.n >= 20
                && c.median.is_some_and(|m| {
                    m > limit_px || (medians.len() >= 3 && m > 3.0 * typical.max(0.25))
                })
        })
        .filter_map(|(id, _)| id.parse().ok())
        .collect();
    suspects.extend(unused);
    suspects.sort_unstable();
    suspects.dedup();
    (out, suspects)
}

/// Quantiles at which CDFs are kept.
pub const CDF_QUANTILES: [f64; 14] = [
    0.01, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99, 0.999,
];

pub fn cdf(h: &ballrig_timing::histogram::Latency) -> Option<Vec<(f64, f64)>> {
    (!h.is_empty()).then(|| {
        CDF_QUANTILES
            .iter()
            .copied()
            .zip(h.quantiles(&CDF_QUANTILES))
            .collect()
    })
}

/// Bytes claimed for a results file when a run starts.
pub const RESERVE: usize = 1 << 20;

/// Why a results file could not be written or read, naming it.
#[derive(Debug, thiserror::Error)]
pub enum ResultsError {
    #[error("{path}: cannot create: {source}")]
    Create {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: not JSON: {source}")]
    NotJson {
        path: String,
        source: serde_json::Error,
    },
    #[error("{path}: not a results file (no `ballrig_results` version)")]
    NoVersion { path: String },
    #[error(
        "{path}: results format version {version}; this ballrig reads version {RESULTS_VERSION}"
    )]
    Version { path: String, version: u64 },
    #[error("{path}: {message}")]
    OutOfRange { path: String, message: String },
    #[error("{path}: not a results file: {source}")]
    NotResults {
        path: String,
        source: serde_json::Error,
    },
    #[error("{path}: cannot put the results in JSON: {source}")]
    Serialize {
        path: String,
        source: serde_json::Error,
    },
}

fn shown(p: &std::path::Path) -> String {
    p.display().to_string()
}

fn io_err(p: &std::path::Path) -> impl Fn(std::io::Error) -> ResultsError + '_ {
    move |source| ResultsError::Io {
        path: shown(p),
        source,
    }
}

fn to_json(p: &std::path::Path, v: &impl serde::Serialize) -> Result<String, ResultsError> {
    serde_json::to_string_pretty(v)
        .map(|t| t + "\n")
        .map_err(|source| ResultsError::Serialize {
            path: shown(p),
            source,
        })
}

/// A results file claimed when a run starts: a provisional results JSON
/// (`"complete": false`, counts so far) padded with spaces to [`RESERVE`]
/// bytes. Later versions overwrite it in place, so a run killed at any
/// moment leaves a file that reads, and the final write needs no new disk
/// space (a full disk cannot cost the results).
pub struct ReservedResults {
    path: std::path::PathBuf,
    file: std::fs::File,
}

impl ReservedResults {
    pub fn create(
        path: &std::path::Path,
        provisional: &serde_json::Value,
    ) -> Result<Self, ResultsError> {
        let file = std::fs::File::create(path).map_err(|source| ResultsError::Create {
            path: shown(path),
            source,
        })?;
        let mut me = Self {
            path: path.to_owned(),
            file,
        };
        me.put(&to_json(path, provisional)?)?;
        me.file.sync_all().map_err(io_err(path))?;
        Ok(me)
    }

    fn put(&mut self, text: &str) -> Result<(), ResultsError> {
        use std::os::unix::fs::FileExt;
        let err = io_err(&self.path);
        if text.len() > RESERVE {
            // Larger than claimed: grow it (this may need disk space).
            self.file.write_all_at(text.as_bytes(), 0).map_err(&err)?;
            return self.file.set_len(text.len() as u64).map_err(err);
        }
        let mut buf = vec![b' '; RESERVE];
        buf[..text.len()].copy_from_slice(text.as_bytes());
        buf[RESERVE - 1] = b'\n';
        self.file.write_all_at(&buf, 0).map_err(err)
    }

    /// Writes the final results and cuts the padding: the file is as large
    /// as its content (shrinking needs no disk space; killed between the
    /// two, the padded file still reads).
    pub fn finish(mut self, v: &impl serde::Serialize) -> Result<(), ResultsError> {
        let text = to_json(&self.path, v)?;
        self.put(&text)?;
        let err = io_err(&self.path);
        self.file.set_len(text.len() as u64).map_err(&err)?;
        self.file.sync_all().map_err(err)
    }

    /// Removes the claimed file: the run failed before it measured
    /// anything (a tracker under test that could not start), so it has no
    /// results to leave.
    pub fn discard(self) {
        let _ = std::fs::remove_file(&self.path);
    }

    /// Overwrites the file with a newer provisional or the final results.
    pub fn update(&mut self, v: &impl serde::Serialize) -> Result<(), ResultsError> {
        let text = to_json(&self.path, v)?;
        self.put(&text)?;
        self.file.sync_data().map_err(io_err(&self.path))
    }
}

/// A results JSON for a run that has only begun (or was killed before it
/// could write more): every key of results-format.md, nothing measured yet,
/// `"complete": false`, and `progress` with what was processed so far.
pub fn provisional(
    session: &str,
    estimator: crate::drive::EstimatorKind,
    spin_prior: crate::drive::SpinPriorMode,
    mode: Mode,
    received: u64,
    used: u64,
    session_time_s: f64,
) -> serde_json::Value {
    let stage =
        serde_json::json!({"mean": [null, null, null, null], "std": [null, null, null, null]});
    serde_json::json!({
        "ballrig_results": 1,
        "session": session,
        "estimator": estimator,
        "spin_prior": spin_prior,
        "mode": mode,
        "shots": 0,
        "detections": {"received": received, "used": used, "rejected": 0, "late": 0},
        "latency_us": {"compute": null, "end_to_end": null, "pacing_error": null},
        "deadline_misses": 0,
        "landing_rmse_m": {"first": stage, "second": stage},
        "spin_prior_rmse_hz": null,
        "truth": "session",
        "complete": false,
        "provisional": true,
        "progress": {"detections_received": received, "detections_used": used, "session_time_s": session_time_s},
    })
}

impl Results {
    /// Writes the file atomically (temp + rename), so it is always complete.
    pub fn write(&self, path: &std::path::Path) -> Result<(), ResultsError> {
        let tmp = path.with_extension("json.partial");
        std::fs::write(&tmp, to_json(path, self)?).map_err(io_err(&tmp))?;
        std::fs::rename(&tmp, path).map_err(io_err(path))
    }
}

/// The results-format version this reader reads.
pub const RESULTS_VERSION: u64 = 1;

/// One results file: refused, naming the file, when it is not one, or is
/// of a later format version than this reader's (results-format.md).
pub fn read_results(p: &std::path::Path, text: &str) -> Result<Results, ResultsError> {
    let v: serde_json::Value =
        serde_json::from_str(text).map_err(|source| ResultsError::NotJson {
            path: shown(p),
            source,
        })?;
    match v.get("ballrig_results").and_then(serde_json::Value::as_u64) {
        None => return Err(ResultsError::NoVersion { path: shown(p) }),
        Some(version) if version > RESULTS_VERSION || version == 0 => {
            return Err(ResultsError::Version {
                path: shown(p),
                version,
            })
        }
        Some(_) => {}
    }
    in_range(&v, &mut String::new()).map_err(|message| ResultsError::OutOfRange {
        path: shown(p),
        message,
    })?;
    serde_json::from_value(v).map_err(|source| ResultsError::NotResults {
        path: shown(p),
        source,
    })
}

/// The largest magnitude any figure of a results file may have: above
/// every count, time (us) and cost ballrig writes, far below where sums
/// and plot ranges overflow.
pub const RESULTS_MAX_ABS: f64 = 1e12;

/// The largest landing error a results file may hold, m (a court is 24 m
/// long; a tracker can be far off, not this far).
pub const LANDING_MAX_M: f64 = 1e4;

/// Every number in `v` within range, else the key that is not, by path.
fn in_range(v: &serde_json::Value, path: &mut String) -> Result<(), String> {
    use serde_json::Value;
    match v {
        Value::Number(n) => {
            let x = n.as_f64().unwrap_or(f64::INFINITY);
            let landing = path.starts_with("landing_rmse_m");
            if landing && !(0.0..=LANDING_MAX_M).contains(&x) {
                return Err(format!(
                    "key {path} = {n} is out of range (0 to {LANDING_MAX_M} m)"
                ));
            }
            if x.abs() > RESULTS_MAX_ABS {
                return Err(format!(
                    "key {path} = {n} is out of range (|x| <= {RESULTS_MAX_ABS:e})"
                ));
            }
            Ok(())
        }
        Value::Array(a) => a.iter().enumerate().try_for_each(|(i, x)| {
            let n = path.len();
            path.push_str(&format!("[{i}]"));
            let r = in_range(x, path);
            path.truncate(n);
            r
        }),
        Value::Object(o) => o.iter().try_for_each(|(k, x)| {
            let n = path.len();
            if !path.is_empty() {
                path.push('.');
            }
            path.push_str(k);
            let r = in_range(x, path);
            path.truncate(n);
            r
        }),
        _ => Ok(()),
    }
}
