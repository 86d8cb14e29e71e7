//! `ballrig import csv`: detections from a CSV and a calibration into a
//! session (session-format.md).
//!
//! Formats:
//! - `mcf4ball`: rows `unix_time_s, camera, u, v` (no header), calibration
//!   folder with `camera_param{i+1}_*.json` per camera i (K, d, R, t with
//!   x_camera = R x_world + t); cameras 3-5 are mapped into the first tag's
//!   frame as the authors' loader does (R <- R diag(-1,-1,1),
//!   C <- diag(-1,-1,1) C + (0, -12.8, 0)); 1280 x 1024 images.
//! - `generic`: rows `time_s,camera,u,v` (a header line is skipped), and
//!   a JSON calibration file `{"cameras": [{"id", "width", "height", "K"
//!   (9, row-major), "distortion_model", "d", "world_T_camera" (16,
//!   row-major 4x4)}]}`.
//!
//! Times are as the rows give them, on one clock: stamp, log and publish
//! time all equal the row's time. Rows are sorted by time (the recording's
//! are not strictly ordered). A row that does not parse is counted, named
//! by its line, and skipped.

use crate::session::calibration::{camera_from, camera_info_of, frame_name, transform_of};
use crate::session::msgs::{BallDetection, Header};
use crate::session::SessionWriter;
use ballrig_estimator::camera::Camera;
use ballrig_estimator::physics::{Mat3, Vec3};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum CsvFormat {
    /// time_s, camera, u, v rows and a folder of camera_param*.json files.
    Mcf4ball,
    /// time_s, camera, u, v rows (a header line allowed) and one
    /// calibration JSON file.
    Generic,
}

#[derive(clap::Subcommand, Debug)]
pub enum What {
    /// Ball detections from a CSV file.
    Csv {
        /// The detections.
        detections: PathBuf,
        /// Calibration: a folder (mcf4ball) or a JSON file (generic).
        #[arg(long)]
        calibration: PathBuf,
        /// The CSV's columns and the calibration's form.
        #[arg(long, value_enum, default_value_t = CsvFormat::Generic)]
        format: CsvFormat,
        /// The session written (MCAP).
        #[arg(long)]
        out: PathBuf,
        /// Height of the court surface in the world frame, m (metadata).
        #[arg(long, default_value_t = 0.0, value_parser = crate::cli::values::height_m)]
        ground_z: f64,
        /// The court's ball file (fit-ball's, say), carried in the
        /// session's metadata: replays and `serve` use it without `--ball`.
        #[arg(long, value_name = "FILE")]
        ball: Option<PathBuf>,
    },
    /// Recordings of the lfg corpus (`detections/NAME_clean.json`), each
    /// into a session with its three cameras, a `/shots` event per shot
    /// and, where `triangulated/NAME.csv` is beside it, the authors'
    /// triangulation as the reference truth. The whole folder in one line:
    /// `ballrig import lfg DATA/detections/*.json --calibration
    /// DATA/calibration --out-dir sessions/`.
    Lfg {
        /// The recordings.
        #[arg(required = true)]
        recordings: Vec<PathBuf>,
        /// The folder of SERIAL_calibration.yaml files.
        #[arg(
            long,
            required_unless_present = "calibration_from",
            conflicts_with = "calibration_from"
        )]
        calibration: Option<PathBuf>,
        /// The cameras of this session instead (one `ballrig calibrate`
        /// refined on training recordings).
        #[arg(long, value_name = "SESSION")]
        calibration_from: Option<PathBuf>,
        /// The reference trajectory of a single recording (default: the
        /// corpus's `../triangulated/NAME.csv` beside it, if there).
        #[arg(long, conflicts_with = "no_reference")]
        reference: Option<PathBuf>,
        /// Import the detections only, no reference truth.
        #[arg(long)]
        no_reference: bool,
        /// Every recording into the one session `--out` (say, a training
        /// split to calibrate on), their shots numbered on.
        #[arg(long, requires = "out")]
        merge: bool,
        /// The session written, for a single recording (or `--merge`).
        #[arg(long, conflicts_with = "out_dir")]
        out: Option<PathBuf>,
        /// The folder the sessions are written to (NAME.mcap each).
        #[arg(long)]
        out_dir: Option<PathBuf>,
    },
    /// AlphaPose's result file into a session's /pose/keypoints.
    Alphapose {
        /// AlphaPose's output (alphapose-results.json).
        results: PathBuf,
        /// Frame times: `image_id,time_s` lines, or one time per line for
        /// frames named by number; seconds on the session's clock.
        #[arg(long)]
        times: PathBuf,
        /// The camera the poses were seen in (its index, 0-254).
        #[arg(long, value_parser = clap::value_parser!(u8).range(0..=254))]
        camera: u8,
        /// The session to add them to (rewritten; this camera's earlier pose
        /// frames are replaced).
        #[arg(long)]
        into: PathBuf,
        /// Write the merged session here instead of over `--into`.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Delay from capture to the pose reaching the tracker (log and
        /// publish time = capture + this), e.g. 40ms.
        #[arg(long, default_value = "0ms", value_parser = crate::cli::replay::parse_duration_ns)]
        latency: i64,
    },
}

fn import_lfg(
    recordings: &[PathBuf],
    calibration: &crate::import::lfg::Calibration,
    reference: Option<PathBuf>,
    no_reference: bool,
    merge: bool,
    out: Option<PathBuf>,
    out_dir: Option<PathBuf>,
) -> anyhow::Result<crate::cli::Exit> {
    use crate::import::lfg::{self, Calibration};
    anyhow::ensure!(
        recordings.len() == 1 || reference.is_none(),
        "--reference is for one recording ({} given)",
        recordings.len()
    );
    anyhow::ensure!(
        recordings.len() == 1 || merge || out.is_none(),
        "{} recordings: --out-dir DIR, or --merge --out SESSION",
        recordings.len()
    );
    let mut seen = std::collections::BTreeSet::new();
    for r in recordings {
        let key = std::fs::canonicalize(r).unwrap_or_else(|_| r.clone());
        anyhow::ensure!(seen.insert(key), "{}: given twice", r.display());
    }
    let with_ref: Vec<lfg::Source> = recordings
        .iter()
        .map(|r| {
            let f = if no_reference {
                None
            } else {
                reference.clone().or_else(|| lfg::reference_beside(r))
            };
            (r.clone(), f)
        })
        .collect();
    // One session per recording, or all of them into one.
    let jobs: Vec<(Vec<lfg::Source>, PathBuf)> = match (&out, &out_dir) {
        (Some(o), None) => vec![(with_ref, o.clone())],
        (None, Some(d)) => {
            std::fs::create_dir_all(d)
                .map_err(|e| anyhow::anyhow!("--out-dir {}: {e}", d.display()))?;
            with_ref
                .into_iter()
                .map(|r| {
                    let o = d.join(lfg::session_name(&r.0));
                    (vec![r], o)
                })
                .collect()
        }
        _ => anyhow::bail!("give --out SESSION.mcap (one recording, or --merge) or --out-dir DIR"),
    };
    let mut failed = 0;
    for (recs, out) in &jobs {
        let mut paths = crate::cli::paths::Paths::new().output("--out", Some(out));
        for (r, f) in recs {
            paths = paths.input("RECORDING", r);
            if let Some(f) = f {
                paths = paths.input("--reference", f);
            }
        }
        paths = match calibration {
            Calibration::Files(d) => paths.input("--calibration", d),
            Calibration::Session(s) => paths.input("--calibration-from", s),
        };
        match paths
            .check()
            .and_then(|_| lfg::import(recs, calibration, out))
        {
            Ok(imp) => {
                println!(
                    "{}: {} shots, {} detections from {} camera{}; reference: {}",
                    imp.out.display(),
                    imp.shots,
                    imp.detections,
                    imp.cameras,
                    if imp.cameras == 1 { "" } else { "s" },
                    match &imp.reference {
                        Some(_) => format!(
                            "{} bounces found, {} landings not",
                            imp.reference_bounces,
                            imp.unscored.len()
                        ),
                        None => "none".into(),
                    }
                );
                for p in &imp.problems {
                    eprintln!("{p}");
                }
            }
            Err(e) => {
                failed += 1;
                eprintln!("ballrig import lfg: {e:#}");
            }
        }
    }
    if failed > 0 {
        eprintln!(
            "ballrig import lfg: {failed} of {} sessions not written",
            jobs.len()
        );
    }
    Ok(crate::cli::Exit::failure_if(failed == jobs.len()))
}

fn import_alphapose(
    results: &Path,
    times: &Path,
    camera: u8,
    into: &Path,
    out: &Path,
    latency_ns: i64,
) -> anyhow::Result<crate::cli::Exit> {
    use crate::session::{alphapose, Payload, SessionReader};
    let read =
        |p: &Path| std::fs::read_to_string(p).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()));
    let ft = alphapose::FrameTimes::parse(&read(times)?, &times.display().to_string())?;
    let (poses, refused) =
        alphapose::parse(&read(results)?, &results.display().to_string(), &ft, camera)?;
    for r in &refused {
        eprintln!(
            "{}: entry {}: {} (refused)",
            results.display(),
            r.index,
            r.why
        );
    }
    anyhow::ensure!(
        !poses.is_empty(),
        "{}: no usable entry ({} refused)",
        results.display(),
        refused.len()
    );
    let mut r = SessionReader::open(into)?;
    let mut w = crate::session::SessionWriter::create(out, &r.metadata.clone())?;
    let frame = format!("camera_{camera}");
    let mut pending = poses.iter().peekable();
    let (mut replaced, mut kept) = (0u64, 0u64);
    let time = |p: &crate::session::msgs::PoseKeypoints| (p.header.stamp_ns + latency_ns) as u64;
    while let Some(rec) = r.next() {
        while let Some((_, p)) = pending.next_if(|(_, p)| time(p) <= rec.log_time) {
            w.write("/pose/keypoints", time(p), time(p), p)?;
        }
        if let Payload::Pose(p) = &rec.payload {
            if p.header.frame_id == frame {
                replaced += 1;
                continue;
            }
        }
        kept += 1;
        w.write_record(&rec)?;
    }
    for (_, p) in pending {
        w.write("/pose/keypoints", time(p), time(p), p)?;
    }
    let problems = r.problems.total();
    let path = w.finish()?;
    println!(
        "{}: {} pose frames from {} ({} entries refused), {} kept records, {} earlier pose frames of {frame} replaced",
        path.display(),
        poses.len(),
        results.display(),
        refused.len(),
        kept,
        replaced
    );
    if problems > 0 {
        eprintln!(
            "{}: {problems} problems while reading (see `ballrig info`)",
            into.display()
        );
    }
    Ok(crate::cli::Exit::Success)
}

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    pub what: What,
}

fn f64s(v: &serde_json::Value, key: &str, n: usize, file: &Path) -> anyhow::Result<Vec<f64>> {
    let a = v
        .get(key)
        .and_then(|x| x.as_array())
        .ok_or_else(|| anyhow::anyhow!("{}: no array `{key}`", file.display()))?;
    let out: Vec<f64> = a.iter().filter_map(|x| x.as_f64()).collect();
    anyhow::ensure!(
        out.len() == n && a.len() == n,
        "{}: `{key}` has {} numbers, expected {n}",
        file.display(),
        a.len()
    );
    Ok(out)
}

/// The mcf4ball rig's cameras from its calibration folder.
pub fn mcf4ball_cameras(dir: &Path, ids: &[u8]) -> anyhow::Result<Vec<Camera>> {
    let mut out = Vec::new();
    for &i in ids {
        let prefix = format!("camera_param{}_", i as u32 + 1);
        let file = std::fs::read_dir(dir)
            .map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .find(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with(&prefix) && n.ends_with(".json"))
            })
            .ok_or_else(|| {
                anyhow::anyhow!("{}: no {prefix}*.json for camera {i}", dir.display())
            })?;
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&file)?)
            .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
        let k = f64s(&v, "K", 9, &file)?;
        let d = f64s(&v, "d", 5, &file)?;
        let r = Mat3::from_row_slice(&f64s(&v, "R", 9, &file)?);
        let t = Vec3::from_row_slice(&f64s(&v, "t", 3, &file)?);
        let (mut r, mut c) = (r, -(r.transpose() * t));
        if i >= 3 {
            let flip = Mat3::from_diagonal(&Vec3::new(-1.0, -1.0, 1.0));
            r *= flip;
            c = flip * c + Vec3::new(0.0, -12.8, 0.0);
        }
        out.push(camera_from(i, 1280, 1024, &k, &d, r.transpose(), c));
    }
    Ok(out)
}

/// The latest detection time a CSV may give, s.
const MAX_TIME_S: f64 = 9.0e9;

fn generic_cameras(file: &Path) -> anyhow::Result<Vec<Camera>> {
    let text =
        std::fs::read_to_string(file).map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
    generic_cameras_from(&text, file)
}

/// The generic calibration JSON's cameras; `file` names it in errors.
pub fn generic_cameras_from(text: &str, file: &Path) -> anyhow::Result<Vec<Camera>> {
    let v: serde_json::Value =
        serde_json::from_str(text).map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
    let cams = v
        .get("cameras")
        .and_then(|c| c.as_array())
        .ok_or_else(|| anyhow::anyhow!("{}: no `cameras` array", file.display()))?;
    cams.iter()
        .map(|c| {
            let id = c
                .get("id")
                .and_then(|x| x.as_u64())
                .filter(|&x| x < 255)
                .ok_or_else(|| {
                    anyhow::anyhow!("{}: camera without an `id` below 255", file.display())
                })? as u8;
            let w = c.get("width").and_then(|x| x.as_u64()).unwrap_or(0) as u32;
            let h = c.get("height").and_then(|x| x.as_u64()).unwrap_or(0) as u32;
            anyhow::ensure!(
                w > 0 && h > 0,
                "{}: camera {id}: width and height",
                file.display()
            );
            let k = f64s(c, "K", 9, file)?;
            let d: Vec<f64> = match c.get("d") {
                None => Vec::new(),
                Some(_) => f64s(c, "d", c["d"].as_array().map_or(0, Vec::len), file)
                    .ok()
                    .filter(|d| [0, 5, 8].contains(&d.len()))
                    .ok_or_else(|| {
                        anyhow::anyhow!(
                            "{}: camera {id}: `d` is not a list of 0, 5 or 8 numbers",
                            file.display()
                        )
                    })?,
            };
            let m = f64s(c, "world_T_camera", 16, file)?;
            let r = Mat3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
            let off = (r.transpose() * r - Mat3::identity()).norm();
            anyhow::ensure!(
                off < 1e-3 && r.determinant() > 0.0,
                "{}: camera {id}: world_T_camera's rotation is not a rotation (|R'R - I| = {off:.3e}, det {:.3})",
                file.display(),
                r.determinant()
            );
            Ok(camera_from(id, w, h, &k, &d, r, Vec3::new(m[3], m[7], m[11])))
        })
        .collect()
}

/// A detection row: time (ns), camera, u, v.
pub type CsvRow = (i64, u8, f64, f64);

/// The detections CSV's rows and the numbers (1-based) of the lines that
/// are not `time, camera, u, v` with a time of 0 to 9e9 s, a camera of
/// 0-254 and finite pixels (a generic file's header line aside).
pub fn parse_csv(text: &str, format: CsvFormat) -> (Vec<CsvRow>, Vec<usize>) {
    let mut rows: Vec<CsvRow> = Vec::new();
    let mut bad = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let parsed = (|| {
            let t: f64 = f.first()?.parse().ok()?;
            // Camera indices are 0-254 (session-format.md).
            let c: u8 = f.get(1)?.parse().ok().filter(|&c: &u8| c < 255)?;
            let u: f64 = f.get(2)?.parse().ok()?;
            let v: f64 = f.get(3)?.parse().ok()?;
            // Times in seconds, not negative, and within what a log time
            // in nanoseconds holds (i64: 292 years).
            (t.is_finite() && (0.0..MAX_TIME_S).contains(&t) && u.is_finite() && v.is_finite())
                .then_some((ballrig_timing::time::ns(t), c, u, v))
        })();
        match parsed {
            Some(r) => rows.push(r),
            None if i == 0 && format == CsvFormat::Generic => {} // a header
            None => bad.push(i + 1),
        }
    }
    (rows, bad)
}

pub fn run(args: Args) -> anyhow::Result<crate::cli::Exit> {
    let (detections, calibration, format, out, ground_z, ball) = match args.what {
        What::Csv {
            detections,
            calibration,
            format,
            out,
            ground_z,
            ball,
        } => (detections, calibration, format, out, ground_z, ball),
        What::Lfg {
            recordings,
            calibration,
            calibration_from,
            reference,
            no_reference,
            merge,
            out,
            out_dir,
        } => {
            use crate::import::lfg::Calibration;
            let cal = match (calibration, calibration_from) {
                (_, Some(s)) => Calibration::Session(s),
                (Some(d), None) => Calibration::Files(d),
                (None, None) => unreachable!("clap requires one"),
            };
            return import_lfg(
                &recordings,
                &cal,
                reference,
                no_reference,
                merge,
                out,
                out_dir,
            );
        }
        What::Alphapose {
            results,
            times,
            camera,
            into,
            out,
            latency,
        } => {
            let out = out.unwrap_or_else(|| into.clone());
            // `--out` may be `--into` itself: the session is rewritten
            // with the poses (written beside it, renamed at the end).
            crate::cli::paths::regular_input("--into", &into)?;
            crate::cli::paths::Paths::new()
                .input("RESULTS", &results)
                .input("--times", &times)
                .output("--out", Some(&out))
                .check()?;
            return import_alphapose(&results, &times, camera, &into, &out, latency);
        }
    };
    crate::cli::paths::Paths::new()
        .input("DETECTIONS", &detections)
        .input("--calibration", &calibration)
        .output("--out", Some(&out))
        .check()?;
    let text = std::fs::read_to_string(&detections)
        .map_err(|e| anyhow::anyhow!("{}: {e}", detections.display()))?;
    let (mut rows, bad) = parse_csv(&text, format);
    anyhow::ensure!(
        !rows.is_empty(),
        "{}: no detection rows",
        detections.display()
    );
    rows.sort_by_key(|r| r.0);
    let mut ids: Vec<u8> = rows.iter().map(|r| r.1).collect();
    ids.sort_unstable();
    ids.dedup();
    let cams = match format {
        CsvFormat::Mcf4ball => mcf4ball_cameras(&calibration, &ids)?,
        CsvFormat::Generic => generic_cameras(&calibration)?,
    };
    // The session's reader would refuse an absurd camera: refuse it here,
    // where the file that gave it can be named.
    for c in &cams {
        crate::session::calibration::intrinsics_from(&camera_info_of(c, 0))
            .and_then(|_| crate::session::calibration::pose_from(&transform_of(c, 0)))
            .map_err(|e| anyhow::anyhow!("{}: camera {}: {e}", calibration.display(), c.id))?;
    }
    let mut meta = BTreeMap::new();
    meta.insert("source".to_string(), "import".to_string());
    meta.insert("ground_z".to_string(), ground_z.to_string());
    meta.insert(
        "imported_from".to_string(),
        detections.display().to_string(),
    );
    meta.insert("calibration".to_string(), calibration.display().to_string());
    if let Some(b) = &ball {
        // Checked here, where the file can be named, and kept as written.
        crate::ball::Ball::read(b)?;
        let text =
            std::fs::read_to_string(b).map_err(|e| anyhow::anyhow!("{}: {e}", b.display()))?;
        meta.insert(crate::ball::METADATA_KEY.to_string(), text);
    }
    let mut w = SessionWriter::create(&out, &meta)?;
    // The calibration 1 ms before the first detection, or at 0 when the
    // times start sooner (written first, it is read first on a tie).
    let t0 = rows[0].0.saturating_sub(1_000_000).max(0) as u64;
    w.write_calibration(cams.iter(), t0)?;
    let mut frames: BTreeMap<u8, u32> = BTreeMap::new();
    for &(t, c, u, v) in &rows {
        let frame = frames.entry(c).or_insert(0);
        let det = BallDetection {
            header: Header::new(t, frame_name(c)),
            frame: *frame,
            u,
            v,
            radius: 0.0,
            confidence: 1.0,
        };
        *frame += 1;
        w.write(
            &format!("/{}/ball", frame_name(c)),
            t as u64,
            t as u64,
            &det,
        )?;
    }
    w.finish()?;
    println!(
        "{}: {} detections from {} cameras, {:.1} s",
        out.display(),
        rows.len(),
        cams.len(),
        ballrig_timing::time::secs(rows[rows.len() - 1].0 - rows[0].0)
    );
    for line in bad.iter().take(10) {
        eprintln!(
            "{}: line {line}: not `time, camera, u, v` (time 0 to 9e9 s, camera 0-254, finite pixels); skipped",
            detections.display()
        );
    }
    if !bad.is_empty() {
        eprintln!("{}: {} rows skipped", detections.display(), bad.len());
    }
    Ok(crate::cli::Exit::Success)
}
