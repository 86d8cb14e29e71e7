//! `ballrig import`: other tools' recordings into sessions (the formats:
//! `import::csv`, `import::lfg`; AlphaPose results into a session).

use crate::import::csv::CsvFormat;
use std::path::{Path, PathBuf};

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
    let jobs = lfg::plan(recordings, reference, no_reference, merge, out, out_dir)?;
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
            .and_then(|_| Ok(lfg::import(recs, calibration, out)?))
        {
            Ok(imp) => {
                println!("{}", imp.line());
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
    let imported = crate::import::csv::import(
        &detections,
        &calibration,
        format,
        &out,
        ground_z,
        ball.as_deref(),
    )?;
    println!(
        "{}: {} detections from {} cameras, {:.1} s",
        out.display(),
        imported.detections,
        imported.cameras,
        imported.span_s
    );
    for line in imported.bad_lines.iter().take(10) {
        eprintln!(
            "{}: line {line}: not `time, camera, u, v` (time 0 to 9e9 s, camera 0-254, finite pixels); skipped",
            detections.display()
        );
    }
    if !imported.bad_lines.is_empty() {
        eprintln!(
            "{}: {} rows skipped",
            detections.display(),
            imported.bad_lines.len()
        );
    }
    Ok(crate::cli::Exit::Success)
}
