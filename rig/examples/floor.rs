//! The floor of the estimator's model family on a simulated session: the
//! session's shots drawn again from its seed and options (checked against
//! its /truth/bounce), then replayed fast through the rig's driver and
//! scorer with an oracle for a tracker, which predicts from each shot's
//! true state (sim/oracle.rs). Two oracles: with each shot's own constants
//! (the model family's floor) and with the built-in ball (the true state
//! alone), beside the factor graph with the built-in ball.
//!
//! `cargo run --release --example floor [SESSION] [--players N]`
//! (SESSION defaults to fixtures/default.mcap; the simulator's default
//! options otherwise, as `ballrig simulate` without them).

use rig::ball::{Ball, DEFAULT_BOUNCE};
use rig::replay::{machine_clock, Prepared, ReplayOptions};
use rig::sim::oracle::{Oracle, OracleBall};
use rig::sim::{shots::Profile, SimOptions};
use std::path::PathBuf;

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let mut session = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/default.mcap"
    ));
    let mut players = SimOptions::default().players;
    while let Some(a) = args.next() {
        match a.as_str() {
            "--players" => players = args.next().expect("--players N").parse()?,
            _ => session = PathBuf::from(a),
        }
    }
    let meta = rig::session::SessionReader::open(&session)?
        .metadata
        .clone();
    let get = |k: &str| {
        meta.get(k).ok_or_else(|| {
            anyhow::anyhow!(
                "{}: no `{k}` in its metadata: not simulated?",
                session.display()
            )
        })
    };
    let opts = SimOptions {
        shots: get("shots")?.parse()?,
        seed: get("seed")?.parse()?,
        detection_seed: meta.get("detection_seed").map(|d| d.parse()).transpose()?,
        profile: <Profile as clap::ValueEnum>::from_str(get("profile")?, true)
            .map_err(anyhow::Error::msg)?,
        players,
        ..SimOptions::default()
    };
    let shots = rig::sim::shots(&opts)?;
    let truth = rig::truth::SessionTruth::read(&session)?;
    for s in &shots {
        let recorded = truth.shots.get(&s.id).map(|t| t.bounces);
        let drawn = [0, 1].map(|i| s.flight.bounces.get(i).map(|b| b.p));
        let same = recorded.is_some_and(|r| {
            r.iter().zip(&drawn).all(|(a, b)| match (a, b) {
                (Some(a), Some(b)) => (a - b).norm() < 1e-4,
                (None, None) => true,
                _ => false,
            })
        });
        anyhow::ensure!(
            same,
            "{}: shot {} drawn again does not bounce where the session's truth says: other options?",
            session.display(),
            s.id
        );
    }
    let clock = machine_clock();
    let ropts = ReplayOptions::new(&session);
    let p = Prepared::new(&ropts, &clock)?;
    let built_in = Ball::built_in().params(DEFAULT_BOUNCE);
    let rows = [
        (
            "oracle, each shot's constants (floor)",
            Some(OracleBall::PerShot),
        ),
        (
            "oracle, the built-in ball",
            Some(OracleBall::Fixed(built_in)),
        ),
        ("fg, built-in ball, no spin prior", None),
    ];
    println!(
        "{} ({} shots, seed {}, {}): landing RMSE (m), mean over shots, stages 1-4",
        session.display(),
        opts.shots,
        opts.seed,
        opts.profile.name()
    );
    for (name, ball) in rows {
        let oracle = ball.map(|b| {
            Box::new(Oracle::new(shots.clone(), b))
                as Box<dyn ballrig_estimator::tracker::Tracker + Send>
        });
        let r = p.run_fast(&ropts, oracle, clock.clone(), |_| {})?;
        let f = |m: &[Option<f64>; 4]| {
            m.map(|x| x.map_or("-".into(), |x| format!("{x:.3}")))
                .join(" / ")
        };
        println!(
            "  {name:40} first {}   second {}",
            f(&r.landing_rmse_m.first.mean),
            f(&r.landing_rmse_m.second.mean)
        );
    }
    Ok(())
}
