//! `ballrig calibrate SESSION --out SESSION2`: refines the cameras from the
//! ball's flights, finds the court plane, levels the world; prints each
//! camera's leave-one-out residual before and after.

use crate::calibrate::plan::{Reconcile, Rounds};
use crate::calibrate::{calibrate, resection::Priors, Options};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The session (MCAP) whose cameras to refine.
    pub session: PathBuf,
    /// The refined session (MCAP): the input with the new calibration.
    #[arg(long)]
    pub out: PathBuf,
    /// Also estimate a clock offset per camera (applied to its stamps).
    #[arg(long)]
    pub time_offsets: bool,
    /// Rounds of resection and re-tracking, in one pass. Without it: each
    /// phase until a round improves the typical camera's leave-one-out
    /// median by less than 1 % (at most 6), and another pass in the
    /// levelled world while levelling moves it by more than 0.1 deg or 1
    /// cm (at most 3 passes). 0 with `--no-bundle` refines nothing and
    /// measures the recorded calibration.
    #[arg(long, value_parser = clap::value_parser!(u16).range(0..=100))]
    pub rounds: Option<u16>,
    /// Keep the recorded world frame (do not level it to the court).
    #[arg(long)]
    pub no_level: bool,
    /// Weak prior anchoring each camera's rotation to the recorded one:
    /// std, degrees.
    #[arg(long, default_value_t = 5.0, value_parser = crate::cli::values::degrees)]
    pub prior_rotation_deg: f64,
    /// Weak prior anchoring each camera's centre to the recorded one: std, m.
    #[arg(long, default_value_t = 0.5, value_parser = crate::cli::values::metres)]
    pub prior_center_m: f64,
    /// Also refine each camera's focal length (fx and fy by one factor).
    #[arg(long)]
    pub focal: bool,
    /// Weak prior on the focal length: relative std.
    #[arg(long, default_value_t = 0.05, value_parser = crate::cli::values::relative)]
    pub prior_focal: f64,
    /// First resect each camera against where the other cameras see the
    /// ball, also their views the tracker gated out: for rigs where one
    /// group of cameras disagrees with another (the real recording).
    /// `auto`: when the typical camera is more than 10 px from the
    /// others' view with the recorded calibration; `--reconcile` alone is
    /// `always`.
    #[arg(long, value_enum, default_value_t = Reconcile::Auto, num_args = 0..=1, default_missing_value = "always")]
    pub reconcile: Reconcile,
    /// Leave out the joint bundle adjustment that finishes the rounds.
    #[arg(long)]
    pub no_bundle: bool,
    /// Write each detection's leave-one-out residual after calibrating
    /// here (CSV: camera, time, pixel, the other cameras' reprojection,
    /// the ball's image velocity).
    #[arg(long)]
    pub residuals: Option<PathBuf>,
    /// Write the report (per camera, flights, plane) as JSON to this file
    /// (`-`: to standard output, instead of the table).
    #[arg(long, value_name = "FILE|-")]
    pub json: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<crate::cli::Exit> {
    crate::cli::paths::regular_input("SESSION", &args.session)?;
    crate::cli::paths::Paths::new()
        .input("SESSION", &args.session)
        .output("--out", Some(&args.out))
        .output("--json", args.json.as_deref())
        .output("--residuals", args.residuals.as_deref())
        .check()?;
    let opts = Options {
        time_offsets: args.time_offsets,
        rounds: args
            .rounds
            .map_or(Rounds::Auto, |n| Rounds::Fixed(usize::from(n))),
        level: !args.no_level,
        priors: Priors {
            rotation_rad: args.prior_rotation_deg.to_radians(),
            center_m: args.prior_center_m,
            focal_rel: args.focal.then_some(args.prior_focal),
        },
        residuals: args.residuals.clone(),
        reconcile: args.reconcile,
        bundle: !args.no_bundle,
    };
    let r = calibrate(&args.session, &args.out, &opts)?;
    if let Some(p) = &args.json {
        crate::cli::json::write(p, &r)?;
    }
    if !crate::cli::json::is_stdout(args.json.as_deref()) {
        print!("{}", r.text(args.no_level, &args.out));
    }
    // A camera that could not be refined is a failure too: its calibration
    // is not what calibrate was asked for.
    let left: Vec<String> = r
        .cameras
        .iter()
        .filter_map(|(n, c)| c.left_as_recorded.as_ref().map(|why| format!("{n}: {why}")))
        .collect();
    if !left.is_empty() {
        eprintln!(
            "ballrig calibrate: {} not calibrated ({}); the rest of {} is",
            if left.len() == 1 {
                "a camera was"
            } else {
                "cameras were"
            },
            left.join("; "),
            args.out.display()
        );
    }
    // A refinement that made a camera worse is a failure, not a result.
    let worse: Vec<String> = r
        .cameras
        .iter()
        .filter_map(|(n, c)| c.worse().map(|why| format!("{n}: {why}")))
        .collect();
    if !worse.is_empty() {
        eprintln!(
            "ballrig calibrate: the refinement did not converge, it made cameras worse ({}); do not use {}",
            worse.join("; "),
            args.out.display()
        );
        return Ok(crate::cli::Exit::Failure);
    }
    Ok(crate::cli::Exit::failure_if(!left.is_empty()))
}
