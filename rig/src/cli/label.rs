//! `ballrig label SESSIONS --out DIR`: spin labels by iteration and the
//! TCN's dataset (the format: `label::dataset`).

use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Sessions with /shots events (simulated: with /truth/spin too).
    #[arg(required = true)]
    pub sessions: Vec<PathBuf>,
    /// Folder for dataset.npz and dataset.json.
    #[arg(long)]
    pub out: PathBuf,
    /// The hitter's AlphaPose track id (default: the person whose wrist
    /// ranges furthest about the hip before the contact).
    #[arg(long)]
    pub hitter_track: Option<i32>,
    /// Also run this TCN (ONNX) on every window with tract and store its
    /// raw output as `tcn_raw` (N, 3) and its spin as `tcn_hz` (N, 3, the
    /// model's frame): for cross-checks against other runtimes.
    #[arg(long)]
    pub predict: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<crate::cli::Exit> {
    for s in &args.sessions {
        crate::cli::paths::regular_input("SESSIONS", s)?;
    }
    let mut paths = crate::cli::paths::Paths::new()
        .inputs("SESSIONS", &args.sessions)
        .output_dir("--out", Some(&args.out));
    if let Some(m) = &args.predict {
        paths = paths.input("--predict", m);
    }
    paths.check()?;
    let w = crate::label::dataset::write(
        &args.sessions,
        args.hitter_track,
        args.predict.as_deref(),
        &args.out,
        |path, shots, windowed, not| {
            eprintln!(
                "{}: {shots} shots labelled ({windowed} with a pose window), {not} not",
                path.display()
            )
        },
    )?;
    let ds = &w.dataset;
    println!(
        "{} windows in {}; labels vs /truth/spin: RMSE {} Hz over {} shots",
        w.windows,
        w.npz.display(),
        ds.label_rmse_hz
            .map(|r| format!("{r:.2}"))
            .unwrap_or_else(|| "-".into()),
        w.checked
    );
    for (p, r) in &ds.label_rmse_hz_by_profile {
        println!("  {p}: {r:.2} Hz");
    }
    Ok(crate::cli::Exit::Success)
}
