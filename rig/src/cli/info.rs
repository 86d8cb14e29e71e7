//! `ballrig info`: what a session holds and what is wrong with it.

use crate::session::summary::Summary;
use crate::session::{Payload, SessionReader};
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
    let mut dump: Option<Box<dyn Write>> = match &args.dump {
        None => None,
        Some(p) if p.as_os_str() == "-" => Some(Box::new(std::io::stdout().lock())),
        Some(p) => Some(Box::new(BufWriter::new(
            File::create(p).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?,
        ))),
    };
    let r = SessionReader::open(&args.session)?;
    let s = crate::session::summary::summarize(r, &args.session, |rec| {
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
        anyhow::Ok(())
    })?;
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
