//! `ballrig play`: the session on ROS 2 at the rig's timing, nothing
//! scored; the pacing error at the end.

use crate::cli::Exit;
use crate::replay::play::{play, PlayOptions};
use crate::replay::realtime::RealtimeOptions;
use crate::ros2::Ros2Options;
use crate::session::SessionFile;
use ballrig_timing::time::{SessionTime, NS_PER_S};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The session (MCAP) to publish.
    pub session: PathBuf,
    /// Speed: 1 is real time, 2 twice as fast.
    #[arg(long, default_value_t = 1.0, value_parser = crate::cli::values::speed)]
    pub rate: f64,
    /// Only these topics (comma-separated, e.g. /camera_0/ball,/tf_static);
    /// every topic but /truth/* by default.
    #[arg(long, value_delimiter = ',')]
    pub topics: Option<Vec<String>>,
    /// Start this many seconds into the session (the calibration is
    /// published all the same).
    #[arg(long, default_value_t = 0.0, value_parser = crate::cli::values::seconds)]
    pub start_offset: f64,
    /// Play over again until Ctrl-C.
    #[arg(long = "loop")]
    pub repeat: bool,
    /// Also publish /clock (rosgraph_msgs/Clock, every 10 ms) for nodes on
    /// sim time.
    #[arg(long)]
    pub clock: bool,
    /// ROS_DOMAIN_ID; the environment's ROS_DOMAIN_ID, else 0, by default.
    #[arg(long)]
    pub domain: Option<u16>,
    /// Wait up to this many seconds for a reader on every detection topic
    /// before the clock starts (exit 1 naming the topic if none comes); by
    /// default play starts at once, as `ros2 bag play` does.
    #[arg(long, value_parser = crate::cli::values::seconds)]
    pub wait_for_readers_s: Option<f64>,
    /// Also write the summary as JSON here (`-` for standard output).
    #[arg(long)]
    pub json: Option<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<Exit> {
    let file = SessionFile::open(&a.session)
        .map_err(|e| anyhow::anyhow!("{}: {e}", a.session.display()))?;
    let domain = crate::cli::ros2::domain(a.domain)?;
    let r = Ros2Options {
        domain,
        clock: a.clock,
        ..Ros2Options::default()
    };
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone())?;
    }
    let mut rt = RealtimeOptions::new(stop);
    rt.rate = a.rate;
    let opts = PlayOptions {
        topics: a.topics.clone(),
        start: SessionTime((a.start_offset * NS_PER_S as f64).round() as i64),
        repeat: a.repeat,
        wait_for_readers: a.wait_for_readers_s.map(Duration::from_secs_f64),
    };
    let p = play(&file, &r, &rt, &opts)?;
    let pacing = p.pacing.percentiles().map(crate::results::Pct::from);
    let published: u64 = p.written.iter().map(|w| w.1).sum();
    let summary = serde_json::json!({
        "session": a.session,
        "domain": domain,
        "rate": a.rate,
        "start_offset_s": a.start_offset,
        "loops": p.loops,
        "wall_s": p.wall_s,
        "discovery_s": p.discovery_s,
        "topics": p.topics,
        "written": p.written.iter().cloned().collect::<std::collections::BTreeMap<_, _>>(),
        "write_errors": p.write_errors,
        "pacing_error_us": pacing,
    });
    if let Some(path) = &a.json {
        crate::cli::json::write(path, &summary)?;
    }
    if !crate::cli::json::is_stdout(a.json.as_deref()) {
        let us = |f: fn(&ballrig_timing::histogram::Percentiles) -> f64| {
            p.pacing
                .percentiles()
                .map_or("-".into(), |q| format!("{:.0}", f(&q)))
        };
        println!(
            "played {published} messages on {} topics in {:.1} s ({} loop{}, rate {}, domain {domain}); write errors {}",
            p.written.len(),
            p.wall_s,
            p.loops,
            if p.loops == 1 { "" } else { "s" },
            a.rate,
            p.write_errors
        );
        println!(
            "pacing error p50 / p99 / max: {} / {} / {} us",
            us(|q| q.p50),
            us(|q| q.p99),
            us(|q| q.max)
        );
    }
    Ok(Exit::Success)
}
