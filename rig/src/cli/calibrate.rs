//! `ballrig calibrate SESSION --out SESSION2`: refines the cameras from the
//! ball's flights, finds the court plane, levels the world; prints each
//! camera's leave-one-out residual before and after.

use crate::calibrate::plan::{Reconcile, Rounds};
use crate::calibrate::{calibrate, resection::Priors, Loo, Options, Report};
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

fn loo(l: &Loo) -> String {
    match (l.median, l.p90) {
        (Some(m), Some(p)) => format!("{m:8.2} {p:8.2} {:6}", l.n),
        _ => format!("{:>8} {:>8} {:6}", "-", "-", l.n),
    }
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
        print_report(&r, &args);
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

fn print_report(r: &Report, args: &Args) {
    println!(
        "reconcile the camera groups first: {} ({})",
        if r.reconcile { "yes" } else { "no" },
        r.reconcile_why
    );
    for (i, p) in r.passes.iter().enumerate() {
        let phases: Vec<String> = p
            .phases
            .iter()
            .map(|ph| {
                format!(
                    "{} round{} against the {}{}{}{}",
                    ph.rounds,
                    if ph.rounds == 1 { "" } else { "s" },
                    if ph.against == "views" {
                        "other cameras' views"
                    } else {
                        "smoothed flights"
                    },
                    if ph.converged { ", converged" } else { "" },
                    if ph.undone {
                        " (the last undone: it made the typical camera worse)"
                    } else {
                        ""
                    },
                    ph.typical_px
                        .map_or(String::new(), |t| format!(", typical camera {t:.2} px"))
                )
            })
            .collect();
        println!(
            "pass {} in the {} world: {}; levelling {:.2} deg, {:.3} m",
            i + 1,
            p.world,
            phases.join(", "),
            p.levelled_deg,
            p.levelled_m
        );
    }
    if let Some(b) = &r.bundle {
        println!(
            "joint bundle adjustment: {} flights, {} states, {} unknowns, {} stored entries; {} iterations in {:.1} s; cost {:.0} -> {:.0}; typical camera {:.3} -> {:.3} px; cameras moved up to {:.3} deg / {:.1} mm{}",
            b.flights, b.states, b.unknowns, b.nonzeros, b.iterations, b.seconds, b.cost_before, b.cost_after,
            b.typical_before_px, b.typical_after_px, b.moved_deg, b.moved_m * 1e3,
            if b.undone { " (undone: it made the typical camera worse)" } else { "" }
        );
        if let Some(s) = b.pixel_noise_px {
            println!(
                "  the detections' noise by the adjustment's residuals {s:.3} px (a robust std): adjusted again weighing them by it"
            );
        }
        if let (Some(d), Some(l)) = (b.drag_coefficient, b.lift_scale) {
            println!(
                "  the flights' own drag coefficients {:.3} / {:.3} / {:.3} and lift scales {:.2} / {:.2} / {:.2} (smallest / median / largest)",
                d[0], d[1], d[2], l[0], l[1], l[2]
            );
        }
        if !b.clock_std_ms.is_empty() {
            let sd: Vec<String> = b
                .clock_std_ms
                .iter()
                .map(|(n, s)| format!("{n} {s:.3}"))
                .collect();
            println!(
                "  the clocks' std against {} (ms; the adjustment's covariance): {}",
                r.clock_reference
                    .as_deref()
                    .unwrap_or("the reference camera"),
                sd.join(", ")
            );
        }
    }
    if let Some(g) = &r.gauge {
        println!(
            "the rig's horizontal position and heading (which the ball does not see) from the recorded calibration: turned {:.3} deg, shifted ({:.1}, {:.1}) mm onto {} (within {:.1} mm of where recorded){}",
            g.turn_deg,
            g.shift_m[0] * 1e3,
            g.shift_m[1] * 1e3,
            g.held_by.join(", "),
            g.agree_within_m * 1e3,
            if g.moved_from_record.is_empty() {
                String::new()
            } else {
                format!("; moved from the record: {}", g.moved_from_record.join(", "))
            }
        );
    }
    println!("leave-one-out residual (px)   before: median      p90      n   after: median      p90      n   moved deg / m   clock ms");
    for (name, c) in &r.cameras {
        println!(
            "  {name:<12}                {}           {}   {:6.2} / {:5.2}   {:7.2}{}",
            loo(&c.before),
            loo(&c.after),
            c.rotation_change_deg,
            c.center_change_m,
            c.clock_offset_ms,
            if c.reinitialised {
                "  (re-initialised by RANSAC)"
            } else {
                ""
            }
        );
    }
    println!("flights: {}", r.flights.len());
    for f in &r.flights {
        let b = match (f.first_bounce_t, f.first_bounce) {
            (Some(t), Some(p)) => format!(
                "first bounce {t:.3} s at ({:.2}, {:.2}, {:.3})",
                p[0], p[1], p[2]
            ),
            _ => "no bounce found".into(),
        };
        println!(
            "  launch {:.3} s at ({:.2}, {:.2}, {:.2}); {b}",
            f.launch_t, f.launch[0], f.launch[1], f.launch[2]
        );
    }
    match (r.plane_rms_m, r.plane_tilt_deg, r.plane_height_m) {
        (Some(rms), Some(tilt), Some(h)) => println!(
            "court plane over {} bounces{}: fit RMS {:.1} mm, tilt {:.2} deg, {:.3} m at the origin (the last pass's world){}",
            r.bounce_points.len() - r.plane_outliers,
            if r.plane_outliers > 0 {
                format!(" ({} more left out as outliers)", r.plane_outliers)
            } else {
                String::new()
            },
            rms * 1e3,
            tilt,
            h,
            match (args.no_level, r.plane_tilt_levelled) {
                (true, _) => String::new(),
                (false, true) => format!(
                    " ({:.1} standard errors from level); world levelled to it (z = 0, z up)",
                    r.plane_tilt_sigmas.unwrap_or(f64::NAN)
                ),
                (false, false) => format!(
                    "; a tilt of {:.1} standard errors is not resolved (more than {} needed): the court is level in this world, moved to z = 0",
                    r.plane_tilt_sigmas.unwrap_or(f64::NAN),
                    crate::calibrate::plan::TILT_SIGMAS
                ),
            }
        ),
        _ => println!(
            "court plane: {} bounces found, fewer than {}; world not levelled",
            r.bounce_points.len(),
            crate::calibrate::MIN_BOUNCES
        ),
    }
    if r.plane_along_a_line {
        println!(
            "  (the bounces lie near one line: the tilt across it is not observable and is taken as 0)"
        );
    }
    println!(
        "{}: calibration written (the previous one in its metadata)",
        args.out.display()
    );
}
