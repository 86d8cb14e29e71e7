//! `ballrig simulate`: write a simulated session.

use crate::sim::shots::Profile;
use crate::sim::{simulate, SimOptions};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Number of shots.
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub shots: u32,
    /// Random seed: the same seed and options give the same bytes.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Seed of what the cameras saw alone (frame timing, clock offsets,
    /// pixel noise, dropout, false positives): the same shots and rig seen
    /// again [default: the seed].
    #[arg(long)]
    pub detection_seed: Option<u64>,
    /// Output session (MCAP).
    #[arg(long)]
    pub out: PathBuf,
    /// Who is hitting.
    #[arg(long, value_enum, default_value_t = Profile::Competitive)]
    pub profile: Profile,
    /// The ball's and court's world: the simulator's own, or one drawn
    /// away from the estimator's built-in ball (drag, lift, spin decay,
    /// restitution, friction; its draw in the session's metadata).
    #[arg(long, value_enum, default_value_t = WorldKind::BuiltIn)]
    pub world: WorldKind,
    /// Seed of the mismatch world's draw [default: the seed].
    #[arg(long)]
    pub world_seed: Option<u64>,
    /// Number of players taking turns (each with a style of their own).
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u8).range(1..=8))]
    pub players: u8,
    /// Ball cameras (six in the paper's rig; 2-12).
    #[arg(long, default_value_t = 6, value_parser = clap::value_parser!(u8).range(2..=12))]
    pub cameras: u8,
    /// Pixel noise std, px.
    #[arg(long, default_value_t = 1.0, value_parser = crate::cli::values::pixels)]
    pub pixel_noise: f64,
    /// Per-camera dropout rate range (bursty), as MIN,MAX.
    #[arg(long, default_value = "0.03,0.25", value_parser = parse_range)]
    pub dropout: (f64, f64),
    /// Per-frame false-positive probability range, as MIN,MAX.
    #[arg(long, default_value = "0.005,0.01", value_parser = parse_range)]
    pub false_positives: (f64, f64),
    /// Camera frame rate, Hz.
    #[arg(long, default_value_t = 140.0, value_parser = crate::cli::values::hz)]
    pub rate: f64,
    /// Pose camera frame rate, Hz.
    #[arg(long, default_value_t = 60.0, value_parser = crate::cli::values::hz)]
    pub pose_rate: f64,
    /// Cameras without lens distortion.
    #[arg(long)]
    pub no_distortion: bool,
    /// Write the simulator's report as JSON to this file (`-`: to standard
    /// output, instead of the table).
    #[arg(long, value_name = "FILE|-")]
    pub json: Option<PathBuf>,
}

fn parse_range(s: &str) -> Result<(f64, f64), String> {
    let (a, b) = s.split_once(',').ok_or("expected MIN,MAX")?;
    let a: f64 = a.trim().parse().map_err(|e| format!("{a}: {e}"))?;
    let b: f64 = b.trim().parse().map_err(|e| format!("{b}: {e}"))?;
    if !(0.0..1.0).contains(&a) || !(0.0..1.0).contains(&b) || a > b {
        return Err(format!("{s}: need 0 <= MIN <= MAX < 1"));
    }
    Ok((a, b))
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum WorldKind {
    BuiltIn,
    Mismatch,
}

pub fn run(args: Args) -> anyhow::Result<crate::cli::Exit> {
    crate::cli::paths::Paths::new()
        .output("--out", Some(&args.out))
        .output("--json", args.json.as_deref())
        .check()?;
    let mut opts = SimOptions {
        shots: args.shots,
        seed: args.seed,
        detection_seed: args.detection_seed,
        profile: args.profile,
        players: args.players as usize,
        pose_rate_hz: args.pose_rate,
        world: match args.world {
            WorldKind::BuiltIn => ballrig_estimator::physics::truth::World::BUILT_IN,
            WorldKind::Mismatch => {
                use rand::SeedableRng;
                let mut rng =
                    rand_chacha::ChaCha8Rng::seed_from_u64(args.world_seed.unwrap_or(args.seed));
                ballrig_estimator::physics::truth::World::mismatch(&mut rng)
            }
        },
        ..SimOptions::default()
    };
    opts.rig.cameras = args.cameras as usize;
    opts.rig.distortion = !args.no_distortion;
    opts.stream.pixel_sigma = args.pixel_noise;
    opts.stream.dropout = args.dropout;
    opts.stream.false_positive = args.false_positives;
    opts.stream.rate_hz = args.rate;
    let report = simulate(&opts, &args.out)?;
    if let Some(p) = &args.json {
        crate::cli::json::write(p, &report)?;
        if crate::cli::json::is_stdout(Some(p)) {
            return Ok(crate::cli::Exit::Success);
        }
    }
    let size = std::fs::metadata(&args.out).map(|m| m.len()).unwrap_or(0);
    println!(
        "{}: {} shots, {:.1} s ({:.1} s in flight), {} messages, {:.2} MB",
        args.out.display(),
        report.shots,
        report.duration_s,
        report.in_flight_s,
        report.messages,
        size as f64 / 1e6
    );
    println!("camera  detections  per-shot  in-flight-rate  dropout  false-pos  net-hidden  clock-offset");
    for (id, c) in &report.cameras {
        let s = &c.stats;
        let rate = s.detections as f64 / report.in_flight_s.max(1e-9);
        let dropout = s.dropped as f64 / (s.frames_in_view.max(1)) as f64;
        let fp = s.false_positives as f64 / (s.detections + s.false_positives).max(1) as f64;
        println!(
            "camera_{id:<2} {:>10} {:>9.1} {:>12.1} Hz {:>7.1}% {:>9.2}% {:>11} {:>10.0} us",
            s.detections + s.false_positives,
            s.detections as f64 / report.shots.max(1) as f64,
            rate,
            100.0 * dropout,
            100.0 * fp,
            s.behind_net,
            c.clock_offset_us
        );
    }
    Ok(crate::cli::Exit::Success)
}
