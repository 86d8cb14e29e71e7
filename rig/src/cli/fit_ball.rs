//! `ballrig fit-ball SESSION... --out BALL.toml`: the ball's and court's
//! constants from the sessions' own detections (rig/src/fit_ball.rs).

use crate::ball::Ball;
use crate::fit_ball::{fit, to_toml};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Sessions (MCAP) to fit from: their detections, never their truth.
    #[arg(required = true)]
    pub sessions: Vec<PathBuf>,
    /// The ball file to write (TOML).
    #[arg(long)]
    pub out: PathBuf,
    /// The ball whose values stand where the data say nothing (and whose
    /// lift scale is kept); the built-in one by default.
    #[arg(long, value_name = "FILE")]
    pub prior: Option<PathBuf>,
    /// The fit, every bounce seen and what was refused, as JSON (`-`:
    /// standard output, instead of the table).
    #[arg(long, value_name = "FILE|-")]
    pub json: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<crate::cli::Exit> {
    let mut paths = crate::cli::paths::Paths::new().output("--out", Some(&args.out));
    for s in &args.sessions {
        crate::cli::paths::regular_input("SESSION", s)?;
        paths = paths.input("SESSION", s);
    }
    if let Some(p) = &args.prior {
        paths = paths.input("--prior", p);
    }
    paths = paths.output("--json", args.json.as_deref());
    paths.check()?;
    let prior = match &args.prior {
        Some(p) => Ball::read(p)?,
        None => Ball::built_in(),
    };
    let (f, ball) = fit(&args.sessions, &prior)?;
    // The fit's account is written whatever was determined.
    if let Some(p) = &args.json {
        crate::cli::json::write(p, &f)?;
    }
    if ball == prior {
        for (k, why) in &f.refused {
            eprintln!("fit-ball: {k} not determined by these sessions: {why}");
        }
        eprintln!(
            "fit-ball: nothing determined ({} flights, {} bounces): {} not written",
            f.flights,
            f.bounces.len(),
            args.out.display()
        );
        return Ok(crate::cli::Exit::Failure);
    }
    let text = to_toml(&ball);
    Ball::parse("the fitted ball (not written)", &text)?;
    std::fs::write(&args.out, &text).map_err(|e| anyhow::anyhow!("{}: {e}", args.out.display()))?;
    let stdout = crate::cli::json::is_stdout(args.json.as_deref());
    if !stdout {
        let slid = f.bounces.iter().filter(|b| b.slid).count();
        println!(
            "{} sessions, {} flights, {} bounces ({} slid)",
            f.sessions.len(),
            f.flights,
            f.bounces.len(),
            slid
        );
        if let Some(([e0, e1], [s0, s1], rms)) = f.e0_e1 {
            println!("  restitution e = e0 - e1 v_n: e0 {e0:.4} +- {s0:.4}, e1 {e1:.5} +- {s1:.5} per m/s, residual RMS {rms:.4}");
        }
        if let Some((m, se, rms)) = f.mu {
            println!("  friction mu {m:.4} +- {se:.4} (spread {rms:.4})");
        }
        if let Some((c, se, rms)) = f.c_d {
            println!("  drag C_D {c:.4} +- {se:.4} (residual RMS {rms:.3} m/s^2)");
        }
        println!(
            "  lift scale {} (kept from the prior)",
            ball.lift_scale.value
        );
        for (k, why) in &f.refused {
            println!("  {k}: not determined: {why}; the prior's value kept");
        }
        println!("wrote {}", args.out.display());
    }
    if f.refused.is_empty() {
        Ok(crate::cli::Exit::Success)
    } else {
        for (k, why) in &f.refused {
            eprintln!("fit-ball: {k} not determined by these sessions: {why}");
        }
        Ok(crate::cli::Exit::Failure)
    }
}
