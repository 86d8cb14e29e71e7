//! What a session holds and what is wrong with it (`ballrig info`): its
//! channels, each camera's detections, frame rate and calibration, its
//! shots, truth and poses, its problems, and whether it can be replayed.

use super::reader::ReadPath;
use super::{Payload, Record, SessionReader};
use ballrig_timing::time::secs;
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Default, serde::Serialize)]
pub struct CameraSummary {
    pub detections: u64,
    pub first_ns: u64,
    pub last_ns: u64,
    /// Median frame rate from stamps and frame counters, Hz.
    pub frame_rate_hz: Option<f64>,
    #[serde(skip)]
    rates: Vec<f64>,
    #[serde(skip)]
    last: Option<(u32, i64)>,
    pub calibration: Option<String>,
}

#[derive(Default, serde::Serialize)]
pub struct Summary {
    pub file: String,
    pub profile: String,
    /// How the reader went through the file.
    pub read: Option<ReadPath>,
    pub metadata: BTreeMap<String, String>,
    pub channels: Vec<(String, String, u64)>,
    pub cameras: BTreeMap<u8, CameraSummary>,
    pub shots: u64,
    pub truth_bounces: u64,
    pub pose_frames: u64,
    pub duration_s: f64,
    pub problems: BTreeMap<crate::session::ProblemKind, u64>,
    pub problem_lines: Vec<String>,
    pub replayable: bool,
}

/// Reads all of `r` (opened from `file`); `on_record` sees every good
/// record first (`info --dump`), and its error ends the read.
pub fn summarize<E>(
    mut r: SessionReader,
    file: &Path,
    mut on_record: impl FnMut(&Record) -> Result<(), E>,
) -> Result<Summary, E> {
    let mut s = Summary {
        file: file.display().to_string(),
        profile: r.profile.clone(),
        read: Some(r.read_path().clone()),
        ..Default::default()
    };
    let (mut first, mut last) = (u64::MAX, 0u64);
    let mut shot_events = 0;
    let mut spin_labels = 0;
    while let Some(rec) = r.next() {
        on_record(&rec)?;
        first = first.min(rec.log_time);
        last = last.max(rec.log_time);
        match &rec.payload {
            Payload::Detection { camera, det } => {
                let c = s.cameras.entry(*camera).or_default();
                if c.detections == 0 {
                    c.first_ns = rec.log_time;
                }
                c.detections += 1;
                c.last_ns = rec.log_time;
                if let Some((f, t)) = c.last {
                    let df = det.frame.wrapping_sub(f) as f64;
                    let dt = secs(det.header.stamp_ns - t);
                    if (1.0..50.0).contains(&df) && dt > 0.0 {
                        c.rates.push(df / dt);
                    }
                }
                c.last = Some((det.frame, det.header.stamp_ns));
            }
            Payload::Shot(_) => shot_events += 1,
            Payload::TruthSpin(_) => spin_labels += 1,
            Payload::TruthBounce(_) => s.truth_bounces += 1,
            Payload::Pose(_) => s.pose_frames += 1,
            _ => {}
        }
    }
    s.shots = if shot_events > 0 {
        shot_events
    } else {
        spin_labels
    };
    s.duration_s = if last >= first {
        secs((last - first) as i64)
    } else {
        0.0
    };
    let cams = r.cameras();
    for (id, cam) in &cams {
        let c = s.cameras.entry(*id).or_default();
        let k = &cam.intrinsics;
        c.calibration = Some(format!(
            "{}x{} f=({:.1}, {:.1}) c=({:.1}, {:.1}) {:?} at ({:.3}, {:.3}, {:.3})",
            k.width,
            k.height,
            k.fx,
            k.fy,
            k.cx,
            k.cy,
            k.distortion,
            cam.center.x,
            cam.center.y,
            cam.center.z
        ));
    }
    for c in s.cameras.values_mut() {
        if !c.rates.is_empty() {
            c.rates.sort_by(f64::total_cmp);
            c.frame_rate_hz = Some(c.rates[c.rates.len() / 2]);
        }
    }
    s.metadata = r.metadata.clone();
    s.channels = r
        .channels
        .values()
        .map(|c| (c.topic.clone(), c.schema.clone(), c.messages))
        .collect();
    s.problems = r.problems.counts.clone();
    s.problem_lines = r.problems.lines();
    let detections: u64 = s.cameras.values().map(|c| c.detections).sum();
    s.replayable = !r.problems.any_fatal() && !cams.is_empty() && detections > 0;
    if s.metadata.is_empty() {
        s.problem_lines
            .push(format!("{}: no `ballrig.session` metadata record", s.file));
    }
    Ok(s)
}
