//! `ballrig info`: what a session holds and what is wrong with it.

use crate::session::reader::ReadPath;
use crate::session::{Payload, SessionReader};
use ballrig_timing::time::secs;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Session (MCAP).
    pub session: PathBuf,
    /// Write the summary as JSON to this file (`-`: to standard output,
    /// instead of the table).
    #[arg(long, value_name = "FILE|-")]
    pub json: Option<PathBuf>,
    /// Also write every good message, decoded, as JSON lines to this file
    /// (`-` for standard output).
    #[arg(long)]
    pub dump: Option<PathBuf>,
}

#[derive(Default, serde::Serialize)]
struct CameraSummary {
    detections: u64,
    first_ns: u64,
    last_ns: u64,
    /// Median frame rate from stamps and frame counters, Hz.
    frame_rate_hz: Option<f64>,
    #[serde(skip)]
    rates: Vec<f64>,
    #[serde(skip)]
    last: Option<(u32, i64)>,
    calibration: Option<String>,
}

#[derive(Default, serde::Serialize)]
struct Summary {
    file: String,
    profile: String,
    /// How the reader went through the file.
    read: Option<ReadPath>,
    metadata: BTreeMap<String, String>,
    channels: Vec<(String, String, u64)>,
    cameras: BTreeMap<u8, CameraSummary>,
    shots: u64,
    truth_bounces: u64,
    pose_frames: u64,
    duration_s: f64,
    problems: BTreeMap<crate::session::ProblemKind, u64>,
    problem_lines: Vec<String>,
    replayable: bool,
}

/// Reads the whole session; exit 0 when it can be replayed, 1 when not.
pub fn run(args: Args) -> anyhow::Result<crate::cli::Exit> {
    crate::cli::paths::regular_input("SESSION", &args.session)?;
    crate::cli::paths::Paths::new()
        .input("SESSION", &args.session)
        .output("--dump", args.dump.as_deref())
        .output("--json", args.json.as_deref())
        .check()?;
    if crate::cli::json::is_stdout(args.json.as_deref())
        && args.dump.as_ref().is_some_and(|d| d.as_os_str() == "-")
    {
        anyhow::bail!("--json - and --dump -: only one of them can go to standard output");
    }
    let mut r = SessionReader::open(&args.session)?;
    let mut s = Summary {
        file: args.session.display().to_string(),
        profile: r.profile.clone(),
        read: Some(r.read_path().clone()),
        ..Default::default()
    };
    let (mut first, mut last) = (u64::MAX, 0u64);
    let mut shot_events = 0;
    let mut spin_labels = 0;
    let mut dump: Option<Box<dyn Write>> = match &args.dump {
        None => None,
        Some(p) if p.as_os_str() == "-" => Some(Box::new(std::io::stdout().lock())),
        Some(p) => Some(Box::new(BufWriter::new(
            File::create(p).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?,
        ))),
    };
    while let Some(rec) = r.next() {
        if let Some(d) = dump.as_mut() {
            let line = serde_json::json!({
                "topic": rec.topic(),
                "log_time": rec.log_time,
                "publish_time": rec.publish_time,
                "msg": match &rec.payload {
                    Payload::Detection { det, .. } => serde_json::to_value(det)?,
                    Payload::CameraInfo { info, .. } => serde_json::to_value(info)?,
                    other => serde_json::to_value(other)?,
                },
            });
            writeln!(d, "{line}")?;
        }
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
    if let Some(mut d) = dump.take() {
        d.flush()?;
    }
    if let Some(p) = &args.json {
        crate::cli::json::write(p, &s)?;
    }
    if !crate::cli::json::is_stdout(args.json.as_deref()) {
        print_table(&s);
    }
    Ok(crate::cli::Exit::failure_if(!s.replayable))
}

fn print_table(s: &Summary) {
    println!("{}  (profile {}, {:.1} s)", s.file, s.profile, s.duration_s);
    if let Some(read) = &s.read {
        println!("  read: {read}");
    }
    for (k, v) in &s.metadata {
        println!("  meta {k} = {v}");
    }
    println!("channels:");
    for (topic, schema, n) in &s.channels {
        println!("  {topic:<28} {schema:<34} {n:>8}");
    }
    println!("cameras:");
    for (id, c) in &s.cameras {
        let rate = c
            .frame_rate_hz
            .map(|r| format!("{r:.1} Hz"))
            .unwrap_or_else(|| "-".into());
        let det_rate = c.detections as f64 / s.duration_s.max(1e-9);
        println!(
            "  camera_{id:<3} {:>7} detections ({det_rate:.1}/s over the session), frame rate {rate}",
            c.detections
        );
        match &c.calibration {
            Some(cal) => println!("             {cal}"),
            None => println!("             NO CALIBRATION"),
        }
    }
    println!(
        "shots: {}  truth bounces: {}  pose frames: {}",
        s.shots, s.truth_bounces, s.pose_frames
    );
    if s.problem_lines.is_empty() {
        println!("problems: none");
    } else {
        println!("problems: {:?}", s.problems);
        for l in &s.problem_lines {
            println!("  {l}");
        }
    }
    println!("replayable: {}", if s.replayable { "yes" } else { "NO" });
}
