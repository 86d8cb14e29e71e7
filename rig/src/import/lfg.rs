//! The lfg corpus (../shared/data/lfg-tennis-2024-07, its README) into
//! sessions: a recording's detections (`NAME_clean.json`), the three
//! cameras' calibration files (`SERIAL_calibration.yaml`) and, where it is
//! there, the authors' own triangulation of each shot (`NAME.csv`), carried
//! as the session's reference truth: `/truth/ball` its points, and
//! `/truth/bounce` the bounces found in them (`observed::flight` through
//! the points alone), the metadata saying `truth_source = reference`.
//!
//! Bad input costs only itself: a camera missing from the recording, a
//! shot one camera lacks, a detection that does not parse, a shot whose
//! reference has no bounce: each counted and named in `Imported::problems`,
//! the rest imported.

use super::{check, invalid, ImportError};
use crate::observed::{self, arcs, Unscored};
use crate::session::calibration::{camera_from, frame_name};
use crate::session::msgs::{BallBounce, BallDetection, BallStateMsg, Header, ShotEvent};
use crate::session::{Payload, Record, SessionWriter};
use crate::truth::ShotTruth;
use ballrig_estimator::camera::Camera;
use ballrig_estimator::physics::{Mat3, Vec3};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The authors' mapping of the recording's cameras to calibration files.
pub const SERIALS: [(&str, &str); 3] = [
    ("camera_1", "22276213"),
    ("camera_2", "22276209"),
    ("camera_3", "22276216"),
];

/// What an import did.
#[derive(Debug, Default)]
pub struct Imported {
    pub out: PathBuf,
    pub shots: usize,
    pub detections: usize,
    /// Cameras with detections imported.
    pub cameras: usize,
    /// The reference read, if any, and its bounces found / not.
    pub reference: Option<PathBuf>,
    pub reference_bounces: usize,
    pub unscored: Vec<Unscored>,
    /// Each problem, naming file and what (counted, skipped).
    pub problems: Vec<String>,
}

/// The reference beside a recording as the corpus lays it out:
/// `detections/NAME_clean.json` -> `triangulated/NAME.csv`.
pub fn reference_beside(recording: &Path) -> Option<PathBuf> {
    let stem = recording.file_stem()?.to_str()?;
    let name = stem.strip_suffix("_clean").unwrap_or(stem);
    let p = recording
        .parent()?
        .join("..")
        .join("triangulated")
        .join(format!("{name}.csv"));
    p.is_file().then_some(p)
}

/// The session file name for a recording (`NAME.mcap`).
pub fn session_name(recording: &Path) -> String {
    let stem = recording
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("recording");
    format!("{}.mcap", stem.strip_suffix("_clean").unwrap_or(stem))
}

/// One import: these recordings (each with its reference, if any) into
/// one session.
pub type Job = (Vec<Source>, PathBuf);

/// The imports `import lfg` is asked for: one session per recording into
/// `out_dir`, or all of them into `out` (one recording, or `merge`); each
/// recording's reference given (`reference`, one recording only), found
/// beside it, or none (`no_reference`). A recording given twice is refused.
pub fn plan(
    recordings: &[PathBuf],
    reference: Option<PathBuf>,
    no_reference: bool,
    merge: bool,
    out: Option<PathBuf>,
    out_dir: Option<PathBuf>,
) -> Result<Vec<Job>, ImportError> {
    check(recordings.len() == 1 || reference.is_none(), || {
        ImportError::Refused(format!(
            "--reference is for one recording ({} given)",
            recordings.len()
        ))
    })?;
    check(recordings.len() == 1 || merge || out.is_none(), || {
        ImportError::Refused(format!(
            "{} recordings: --out-dir DIR, or --merge --out SESSION",
            recordings.len()
        ))
    })?;
    let mut seen = std::collections::BTreeSet::new();
    for r in recordings {
        let key = std::fs::canonicalize(r).unwrap_or_else(|_| r.clone());
        check(seen.insert(key), || invalid(r, "given twice"))?;
    }
    let with_ref: Vec<Source> = recordings
        .iter()
        .map(|r| {
            let f = if no_reference {
                None
            } else {
                reference.clone().or_else(|| reference_beside(r))
            };
            (r.clone(), f)
        })
        .collect();
    // One session per recording, or all of them into one.
    let jobs: Vec<Job> = match (&out, &out_dir) {
        (Some(o), None) => vec![(with_ref, o.clone())],
        (None, Some(d)) => {
            std::fs::create_dir_all(d)
                .map_err(|e| ImportError::Refused(format!("--out-dir {}: {e}", d.display())))?;
            with_ref
                .into_iter()
                .map(|r| {
                    let o = d.join(session_name(&r.0));
                    (vec![r], o)
                })
                .collect()
        }
        _ => {
            return Err(ImportError::Refused(
                "give --out SESSION.mcap (one recording, or --merge) or --out-dir DIR".into(),
            ))
        }
    };
    Ok(jobs)
}

impl Imported {
    /// The line `import lfg` prints for it.
    pub fn line(&self) -> String {
        format!(
            "{}: {} shots, {} detections from {} camera{}; reference: {}",
            self.out.display(),
            self.shots,
            self.detections,
            self.cameras,
            if self.cameras == 1 { "" } else { "s" },
            match &self.reference {
                Some(_) => format!(
                    "{} bounces found, {} landings not",
                    self.reference_bounces,
                    self.unscored.len()
                ),
                None => "none".into(),
            }
        )
    }
}

/// Where the cameras come from.
#[derive(Clone, Debug)]
pub enum Calibration {
    /// The corpus's folder of `SERIAL_calibration.yaml` files.
    Files(PathBuf),
    /// A session's (one `ballrig calibrate` refined on training
    /// recordings): its cameras by id.
    Session(PathBuf),
}

impl Calibration {
    fn cameras(&self) -> Result<BTreeMap<u8, Result<Camera, String>>, ImportError> {
        match self {
            Calibration::Files(dir) => Ok(SERIALS
                .iter()
                .enumerate()
                .map(|(k, (_, serial))| {
                    let file = dir.join(format!("{serial}_calibration.yaml"));
                    (
                        k as u8 + 1,
                        read_camera(&file, k as u8 + 1).map_err(|e| format!("{e:#}")),
                    )
                })
                .collect()),
            Calibration::Session(path) => {
                let mut r = crate::session::SessionReader::open(path)?;
                // The calibration is read with the records before the
                // first detection.
                while let Some(rec) = r.next() {
                    if matches!(rec.payload, Payload::Detection { .. }) {
                        break;
                    }
                }
                let cams = r.cameras();
                Ok((1..=SERIALS.len() as u8)
                    .map(|id| {
                        let c = cams.get(&id).cloned().ok_or_else(|| {
                            format!("{}: no calibration for camera_{id}", path.display())
                        });
                        (id, c)
                    })
                    .collect())
            }
        }
    }

    fn describe(&self) -> String {
        match self {
            Calibration::Files(p) | Calibration::Session(p) => p.display().to_string(),
        }
    }
}

/// One recording's detections: per camera id, its shots, each a list of
/// (stamp ns, u, v).
type Shots = BTreeMap<u8, Vec<Vec<(i64, f64, f64)>>>;

fn read_recording(
    recording: &Path,
    cameras: &BTreeMap<u8, Camera>,
    problems: &mut Vec<String>,
) -> Result<Shots, ImportError> {
    let text = std::fs::read_to_string(recording).map_err(|e| invalid(recording, e))?;
    let json: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| invalid(recording, format!("not JSON: {e}")))?;
    let obj = json.as_object().ok_or_else(|| {
        invalid(
            recording,
            "not a recording (an object of camera_k: [shot, ...])",
        )
    })?;
    let mut shots_of = Shots::new();
    for (k, (name, _)) in SERIALS.iter().enumerate() {
        let id = k as u8 + 1;
        let Some(cam) = cameras.get(&id) else {
            continue;
        };
        let Some(list) = obj.get(*name) else {
            problems.push(format!(
                "{}: no {name} (the cameras are camera_1-3): imported without it",
                recording.display()
            ));
            continue;
        };
        let mut shots = Vec::new();
        for (s, shot) in list.as_array().into_iter().flatten().enumerate() {
            let mut dets = Vec::new();
            for (d, det) in shot.as_array().into_iter().flatten().enumerate() {
                match detection(det, cam) {
                    Some(x) => dets.push(x),
                    None => problems.push(format!(
                        "{}: {name} shot {s} detection {d}: not [u, v, sec, nanosec, ...] inside the {}x{} image; skipped",
                        recording.display(),
                        cam.intrinsics.width,
                        cam.intrinsics.height
                    )),
                }
            }
            shots.push(dets);
        }
        shots_of.insert(id, shots);
    }
    let n_shots = shots_of.values().map(Vec::len).max().unwrap_or(0);
    for (id, shots) in &shots_of {
        if shots.len() != n_shots {
            problems.push(format!(
                "{}: camera_{id} has {} shots where another has {n_shots}: shots {}-{} imported without it",
                recording.display(),
                shots.len(),
                shots.len(),
                n_shots - 1
            ));
        }
    }
    Ok(shots_of)
}

/// A recording and its reference trajectory, if any.
pub type Source = (PathBuf, Option<PathBuf>);

/// Imports recordings (each with its reference, if any) into one session
/// at `out`: one recording, or several as one (a training split to
/// calibrate on), their shots numbered on.
pub fn import(
    recordings: &[Source],
    calibration: &Calibration,
    out: &Path,
) -> Result<Imported, ImportError> {
    let mut imp = Imported {
        out: out.to_owned(),
        reference: recordings.iter().find_map(|r| r.1.clone()),
        ..Default::default()
    };
    let mut cameras: BTreeMap<u8, Camera> = BTreeMap::new();
    for (id, c) in calibration.cameras()? {
        match c {
            Ok(c) => {
                cameras.insert(id, c);
            }
            Err(e) => imp
                .problems
                .push(format!("{e}: camera_{id} imported without its detections")),
        }
    }
    check(!cameras.is_empty(), || {
        ImportError::Refused(format!(
            "{}: no camera has a calibration ({})",
            calibration.describe(),
            imp.problems.join("; ")
        ))
    })?;
    let mut recs: Vec<Record> = Vec::new();
    let mut next_shot = 0u32;
    let mut frames: BTreeMap<u8, u32> = BTreeMap::new();
    for (recording, reference) in recordings {
        let shots_of = read_recording(recording, &cameras, &mut imp.problems)?;
        let reference = match reference {
            Some(p) => Some(read_reference(p, &mut imp.problems)?),
            None => None,
        };
        add_recording(
            recording,
            &shots_of,
            reference.as_ref(),
            &mut next_shot,
            &mut frames,
            &mut recs,
            &mut imp,
        );
    }
    check(imp.detections > 0, || {
        ImportError::Refused("no detection could be imported".into())
    })?;
    imp.cameras = frames.len();
    recs.sort_by_key(|r| r.log_time);
    let mut meta = BTreeMap::new();
    meta.insert("source".to_string(), "import lfg".to_string());
    meta.insert("ground_z".to_string(), "0".to_string());
    let names: Vec<String> = recordings
        .iter()
        .map(|r| r.0.display().to_string())
        .collect();
    meta.insert("imported_from".to_string(), names.join(" "));
    meta.insert("calibration".to_string(), calibration.describe());
    if imp.reference.is_some() {
        meta.insert(
            crate::truth::TRUTH_SOURCE_KEY.to_string(),
            "reference".to_string(),
        );
        let refs: Vec<String> = recordings
            .iter()
            .filter_map(|r| r.1.as_ref().map(|p| p.display().to_string()))
            .collect();
        meta.insert("reference".to_string(), refs.join(" "));
        meta.insert(
            crate::truth::UNSCORED_KEY.to_string(),
            serde_json::to_string(&imp.unscored).map_err(|e| invalid(out, e))?,
        );
    }
    let mut w = SessionWriter::create(out, &meta)?;
    let t0 = recs[0].log_time.saturating_sub(1_000_000);
    w.write_calibration(cameras.values(), t0)?;
    for r in &recs {
        w.write_record(r)?;
    }
    w.finish()?;
    Ok(imp)
}

/// One recording's shots, detections and reference as records.
fn add_recording(
    recording: &Path,
    shots_of: &Shots,
    reference: Option<&BTreeMap<u32, Vec<arcs::Point>>>,
    next_shot: &mut u32,
    frames: &mut BTreeMap<u8, u32>,
    recs: &mut Vec<Record>,
    imp: &mut Imported,
) {
    let rec = |t: i64, payload: Payload| Record {
        log_time: t.max(0) as u64,
        publish_time: t.max(0) as u64,
        payload,
    };
    let arc = arcs::ArcConfig::default();
    let origin = shots_of
        .values()
        .flatten()
        .flatten()
        .map(|d| d.0)
        .min()
        .unwrap_or(0);
    let n_shots = shots_of.values().map(Vec::len).max().unwrap_or(0);
    for s in 0..n_shots {
        let start = shots_of
            .values()
            .filter_map(|shots| shots.get(s))
            .flatten()
            .map(|d| d.0)
            .min();
        let Some(start) = start else {
            imp.problems.push(format!(
                "{}: shot {s} has no detection in any camera; skipped",
                recording.display()
            ));
            continue;
        };
        let id = *next_shot;
        *next_shot += 1;
        imp.shots += 1;
        recs.push(rec(
            start,
            Payload::Shot(ShotEvent {
                header: Header::new(start, "world"),
                shot_id: id,
                hitter: "launcher".into(),
            }),
        ));
        for (cam, shots) in shots_of {
            for &(t, u, v) in shots.get(s).into_iter().flatten() {
                let frame = frames.entry(*cam).or_insert(0);
                recs.push(rec(
                    t,
                    Payload::Detection {
                        camera: *cam,
                        det: BallDetection {
                            header: Header::new(t, frame_name(*cam)),
                            frame: *frame,
                            u,
                            v,
                            radius: 0.0,
                            confidence: 1.0,
                        },
                    },
                ));
                *frame += 1;
                imp.detections += 1;
            }
        }
        // The reference: points as given, t from the recording's earliest
        // detection (the corpus README says the shot's first point; every
        // shot's first t measures the recording's: n2_n1's shot 5 starts at
        // t = 8.088 s, 8.088 s after shot 0's earliest detection, its own
        // 0.000 s after its own); bounces found in them.
        let Some(reference) = reference else {
            continue;
        };
        let Some(points) = reference.get(&(s as u32)) else {
            imp.unscored.extend([1, 2].map(|landing| Unscored {
                shot: id,
                landing,
                why: format!(
                    "{}: the reference has no points for shot {s}",
                    recording.display()
                ),
            }));
            continue;
        };
        let at = |t: f64| origin + (t * 1e9).round() as i64;
        for (k, (t, p)) in points.iter().enumerate() {
            let (a, b) = (
                points[k.saturating_sub(1)],
                points[(k + 1).min(points.len() - 1)],
            );
            let v = if b.0 > a.0 {
                (b.1 - a.1) / (b.0 - a.0)
            } else {
                Vec3::zeros()
            };
            recs.push(rec(
                at(*t),
                Payload::TruthBall(BallStateMsg {
                    header: Header::new(at(*t), "world"),
                    shot_id: id,
                    position: [p.x, p.y, p.z],
                    velocity: [v.x, v.y, v.z],
                    spin: [0.0; 3],
                }),
            ));
        }
        let mut shot = ShotTruth {
            id,
            ..Default::default()
        };
        imp.unscored
            .extend(observed::flight(&mut shot, points, None, &arc, 0.0));
        for (k, b) in shot.bounces.iter().enumerate() {
            let (Some(b), Some(t)) = (b, shot.bounce_at[k]) else {
                continue;
            };
            imp.reference_bounces += 1;
            let t = at(t.secs());
            recs.push(rec(
                t,
                Payload::TruthBounce(BallBounce {
                    header: Header::new(t, "world"),
                    shot_id: id,
                    index: k as u32 + 1,
                    position: [b.x, b.y, b.z],
                }),
            ));
        }
    }
}

fn detection(v: &serde_json::Value, cam: &Camera) -> Option<(i64, f64, f64)> {
    let a = v.as_array()?;
    let (u, w) = (a.first()?.as_f64()?, a.get(1)?.as_f64()?);
    let (sec, nsec) = (a.get(2)?.as_i64()?, a.get(3)?.as_i64()?);
    let i = &cam.intrinsics;
    let inside =
        (-0.5..i.width as f64 + 0.5).contains(&u) && (-0.5..i.height as f64 + 0.5).contains(&w);
    if !inside || !(0..4_000_000_000).contains(&sec) || !(0..1_000_000_000).contains(&nsec) {
        return None;
    }
    Some((sec * 1_000_000_000 + nsec, u, w))
}

/// The reference CSV: `shot, t, x, y, z, ...` rows, by shot, each sorted by
/// time. A row that does not parse is named and skipped.
fn read_reference(
    path: &Path,
    problems: &mut Vec<String>,
) -> Result<BTreeMap<u32, Vec<arcs::Point>>, ImportError> {
    let text = std::fs::read_to_string(path).map_err(|e| invalid(path, e))?;
    let mut out: BTreeMap<u32, Vec<arcs::Point>> = BTreeMap::new();
    let mut bad = 0;
    for (n, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let parsed = (|| {
            let shot: u32 = f.first()?.parse().ok()?;
            let nums: Vec<f64> = f
                .get(1..5)?
                .iter()
                .map(|x| x.parse().ok())
                .collect::<Option<_>>()?;
            (nums.iter().all(|x| x.is_finite() && x.abs() < 1e3) && nums[0] >= 0.0)
                .then(|| (shot, (nums[0], Vec3::new(nums[1], nums[2], nums[3]))))
        })();
        match parsed {
            Some((shot, p)) => out.entry(shot).or_default().push(p),
            None => {
                bad += 1;
                if bad <= 10 {
                    problems.push(format!(
                        "{}: line {}: not `shot, t, x, y, z, ...` (finite, |x| < 1000 m); skipped",
                        path.display(),
                        n + 1
                    ));
                }
            }
        }
    }
    if bad > 10 {
        problems.push(format!("{}: {bad} rows skipped in all", path.display()));
    }
    for pts in out.values_mut() {
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    Ok(out)
}

/// A camera from its calibration file (camera_calibration_parsers' YAML:
/// `camera_matrix`, `distortion_model` radtan with k1 k2 p1 p2 k3,
/// `rotation_matrix` and `translation` with x_camera = R x_world + t,
/// `image_width`, `image_height`).
pub fn read_camera(path: &Path, id: u8) -> Result<Camera, ImportError> {
    let text = std::fs::read_to_string(path).map_err(|e| invalid(path, e))?;
    let y = super::yaml::parse(&text).map_err(|e| invalid(path, e))?;
    let nums = |key: &str, n: usize| -> Result<Vec<f64>, ImportError> {
        let v = y
            .get(key)
            .ok_or_else(|| invalid(path, format!("no `{key}`")))?;
        let list = v
            .get("data")
            .unwrap_or(v)
            .list()
            .ok_or_else(|| invalid(path, format!("`{key}` is not a list of numbers")))?;
        let out: Vec<f64> = list
            .iter()
            .map(|s| s.parse::<f64>().ok().filter(|x| x.is_finite()))
            .collect::<Option<_>>()
            .ok_or_else(|| {
                invalid(
                    path,
                    format!("`{key}` holds a value that is not a finite number"),
                )
            })?;
        check(out.len() == n, || {
            invalid(
                path,
                format!("`{key}` has {} values, {n} expected", out.len()),
            )
        })?;
        Ok(out)
    };
    let size = |key: &str| -> Result<u32, ImportError> {
        y.get(key)
            .and_then(|v| v.scalar())
            .and_then(|s| s.parse::<u32>().ok())
            .filter(|&n| (1..=100_000).contains(&n))
            .ok_or_else(|| invalid(path, format!("`{key}` is not an image size")))
    };
    let model = y.get("distortion_model").and_then(|v| v.scalar());
    check(matches!(model, Some("radtan" | "plumb_bob")), || {
        invalid(
            path,
            format!("distortion_model {model:?}: only radtan (plumb_bob) is read"),
        )
    })?;
    let k = nums("camera_matrix", 9)?;
    let d = nums("distortion_coefficients", 5)?;
    let r = Mat3::from_row_slice(&nums("rotation_matrix", 9)?);
    let t = Vec3::from_row_slice(&nums("translation", 3)?);
    let ortho = (r * r.transpose() - Mat3::identity()).abs().max();
    check(ortho < 1e-6 && r.determinant() > 0.0, || {
        invalid(
            path,
            format!(
                "rotation_matrix is not a rotation (|R R^T - I| {ortho:.2e}, det {:.3})",
                r.determinant()
            ),
        )
    })?;
    let (w, h) = (size("image_width")?, size("image_height")?);
    // x_camera = R x_world + t: world_R_camera = R^T, centre = -R^T t.
    Ok(camera_from(
        id,
        w,
        h,
        &k,
        &d,
        r.transpose(),
        -(r.transpose() * t),
    ))
}
