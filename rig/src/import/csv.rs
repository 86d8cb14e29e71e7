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

use super::{check, invalid, ImportError};
use crate::session::calibration::{camera_from, camera_info_of, frame_name, transform_of};
use crate::session::msgs::{BallDetection, Header};
use crate::session::SessionWriter;
use ballrig_estimator::camera::Camera;
use ballrig_estimator::physics::{Mat3, Vec3};
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum CsvFormat {
    /// time_s, camera, u, v rows and a folder of camera_param*.json files.
    Mcf4ball,
    /// time_s, camera, u, v rows (a header line allowed) and one
    /// calibration JSON file.
    Generic,
}

/// What an import wrote.
pub struct Imported {
    pub detections: usize,
    pub cameras: usize,
    /// From the first detection to the last, s.
    pub span_s: f64,
    /// The CSV's lines (1-based) that were not detection rows, skipped.
    pub bad_lines: Vec<usize>,
}

/// Writes the session `out` from `detections` and `calibration`
/// (`format`), the court at `ground_z`, `ball` (a ball file) carried in its
/// metadata.
pub fn import(
    detections: &Path,
    calibration: &Path,
    format: CsvFormat,
    out: &Path,
    ground_z: f64,
    ball: Option<&Path>,
) -> Result<Imported, ImportError> {
    let text = std::fs::read_to_string(detections).map_err(|e| invalid(detections, e))?;
    let (mut rows, bad) = parse_csv(&text, format);
    check(!rows.is_empty(), || {
        invalid(detections, "no detection rows")
    })?;
    rows.sort_by_key(|r| r.0);
    let mut ids: Vec<u8> = rows.iter().map(|r| r.1).collect();
    ids.sort_unstable();
    ids.dedup();
    let cams = match format {
        CsvFormat::Mcf4ball => mcf4ball_cameras(calibration, &ids)?,
        CsvFormat::Generic => generic_cameras(calibration)?,
    };
    // The session's reader would refuse an absurd camera: refuse it here,
    // where the file that gave it can be named.
    for c in &cams {
        crate::session::calibration::intrinsics_from(&camera_info_of(c, 0))
            .and_then(|_| crate::session::calibration::pose_from(&transform_of(c, 0)))
            .map_err(|e| invalid(calibration, format!("camera {}: {e}", c.id)))?;
    }
    let mut meta = BTreeMap::new();
    meta.insert("source".to_string(), "import".to_string());
    meta.insert("ground_z".to_string(), ground_z.to_string());
    meta.insert(
        "imported_from".to_string(),
        detections.display().to_string(),
    );
    meta.insert("calibration".to_string(), calibration.display().to_string());
    if let Some(b) = ball {
        // Checked here, where the file can be named, and kept as written.
        crate::ball::Ball::read(b)?;
        let text = std::fs::read_to_string(b).map_err(|e| invalid(b, e))?;
        meta.insert(crate::ball::METADATA_KEY.to_string(), text);
    }
    let mut w = SessionWriter::create(out, &meta)?;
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
    Ok(Imported {
        detections: rows.len(),
        cameras: cams.len(),
        span_s: ballrig_timing::time::secs(rows[rows.len() - 1].0 - rows[0].0),
        bad_lines: bad,
    })
}

fn f64s(v: &serde_json::Value, key: &str, n: usize, file: &Path) -> Result<Vec<f64>, ImportError> {
    let a = v
        .get(key)
        .and_then(|x| x.as_array())
        .ok_or_else(|| invalid(file, format!("no array `{key}`")))?;
    let out: Vec<f64> = a.iter().filter_map(|x| x.as_f64()).collect();
    check(out.len() == n && a.len() == n, || {
        invalid(
            file,
            format!("`{key}` has {} numbers, expected {n}", a.len()),
        )
    })?;
    Ok(out)
}

/// The mcf4ball rig's cameras from its calibration folder.
pub fn mcf4ball_cameras(dir: &Path, ids: &[u8]) -> Result<Vec<Camera>, ImportError> {
    let mut out = Vec::new();
    for &i in ids {
        let prefix = format!("camera_param{}_", i as u32 + 1);
        let file = std::fs::read_dir(dir)
            .map_err(|e| invalid(dir, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .find(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with(&prefix) && n.ends_with(".json"))
            })
            .ok_or_else(|| invalid(dir, format!("no {prefix}*.json for camera {i}")))?;
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&file).map_err(|e| invalid(&file, e))?)
                .map_err(|e| invalid(&file, e))?;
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

fn generic_cameras(file: &Path) -> Result<Vec<Camera>, ImportError> {
    let text = std::fs::read_to_string(file).map_err(|e| invalid(file, e))?;
    generic_cameras_from(&text, file)
}

/// The generic calibration JSON's cameras; `file` names it in errors.
pub fn generic_cameras_from(text: &str, file: &Path) -> Result<Vec<Camera>, ImportError> {
    let v: serde_json::Value = serde_json::from_str(text).map_err(|e| invalid(file, e))?;
    let cams = v
        .get("cameras")
        .and_then(|c| c.as_array())
        .ok_or_else(|| invalid(file, "no `cameras` array"))?;
    cams.iter()
        .map(|c| {
            let id = c
                .get("id")
                .and_then(|x| x.as_u64())
                .filter(|&x| x < 255)
                .ok_or_else(|| {
                    invalid(file, "camera without an `id` below 255")
                })? as u8;
            let w = c.get("width").and_then(|x| x.as_u64()).unwrap_or(0) as u32;
            let h = c.get("height").and_then(|x| x.as_u64()).unwrap_or(0) as u32;
            check(w > 0 && h > 0, || invalid(file, format!("camera {id}: width and height")))?;
            let k = f64s(c, "K", 9, file)?;
            let d: Vec<f64> = match c.get("d") {
                None => Vec::new(),
                Some(_) => f64s(c, "d", c["d"].as_array().map_or(0, Vec::len), file)
                    .ok()
                    .filter(|d| [0, 5, 8].contains(&d.len()))
                    .ok_or_else(|| {
                        invalid(file, format!("camera {id}: `d` is not a list of 0, 5 or 8 numbers"))
                    })?,
            };
            let m = f64s(c, "world_T_camera", 16, file)?;
            let r = Mat3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
            let off = (r.transpose() * r - Mat3::identity()).norm();
            check(off < 1e-3 && r.determinant() > 0.0, || invalid(file, format!("camera {id}: world_T_camera's rotation is not a rotation (|R'R - I| = {off:.3e}, det {:.3})", r.determinant())))?;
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
