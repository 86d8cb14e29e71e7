//! `ballrig label SESSIONS --out DIR`: spin labels by iteration and the
//! TCN's dataset (DIR/dataset.npz, DIR/dataset.json).
//!
//! dataset.npz, read by `numpy.load` (and so by training/train.py):
//! - `windows` f32 (N, 6, 100): the pose windows, channels first;
//! - `labels_hz` f32 (N, 3): the iterated batch smoother's spin, Hz, world;
//! - `truth_hz` f32 (N, 3): the session's /truth/spin, NaN where none;
//! - `profile` i32 (N): index into dataset.json's `profiles`;
//! - `heading` f32 (N): atan2(vy, vx) of the ball just after the hit, rad
//!   (the TCN learns the spin in the shot's frame, rotated by it);
//! - `session` i32 (N), `shot_id` i32 (N), `iterations` i32 (N).
//!
//! Shots without a window (no pose, too few frames) keep their label in
//! dataset.json but are left out of the arrays.

use crate::label::{label_session, npz};
use std::collections::BTreeMap;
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

#[derive(serde::Serialize)]
struct ShotMeta {
    session: usize,
    shot_id: u32,
    hitter: String,
    profile: String,
    label_hz: [f64; 3],
    truth_hz: Option<[f64; 3]>,
    iterations: usize,
    /// Why the shot has no window, if it has none.
    window_error: Option<String>,
}

#[derive(serde::Serialize)]
struct Dataset {
    ballrig_dataset: u32,
    sessions: Vec<BTreeMap<String, String>>,
    profiles: Vec<String>,
    shots: Vec<ShotMeta>,
    unlabelled: Vec<(usize, u32, String)>,
    label_rmse_hz: Option<f64>,
    label_rmse_hz_by_profile: BTreeMap<String, f64>,
}

fn rmse(errs: &[f64]) -> Option<f64> {
    (!errs.is_empty()).then(|| (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt())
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
    std::fs::create_dir_all(&args.out)?;
    let mut ds = Dataset {
        ballrig_dataset: 1,
        sessions: Vec::new(),
        profiles: Vec::new(),
        shots: Vec::new(),
        unlabelled: Vec::new(),
        label_rmse_hz: None,
        label_rmse_hz_by_profile: BTreeMap::new(),
    };
    let (mut windows, mut labels, mut truths) = (Vec::new(), Vec::new(), Vec::new());
    let (mut profile_ix, mut session_ix, mut shot_ix, mut iters) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut headings = Vec::new();
    let tcn = match &args.predict {
        Some(p) => Some(ballrig_estimator::tcn::SpinTcn::load(p)?),
        None => None,
    };
    let (mut raw, mut pred_hz) = (Vec::new(), Vec::new());
    let mut errs: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for (si, path) in args.sessions.iter().enumerate() {
        let l = label_session(path, args.hitter_track)?;
        let mut meta = l.metadata.clone();
        meta.insert("path".into(), path.display().to_string());
        let profile = meta
            .get("profile")
            .cloned()
            .unwrap_or_else(|| "unknown".into());
        let pi = match ds.profiles.iter().position(|p| *p == profile) {
            Some(i) => i,
            None => {
                ds.profiles.push(profile.clone());
                ds.profiles.len() - 1
            }
        };
        ds.sessions.push(meta);
        let mut windowed = 0;
        for s in &l.shots {
            if let Some(t) = s.truth_hz {
                let e = (s.label_hz - t).norm();
                errs.entry(profile.clone()).or_default().push(e);
            }
            if let Ok(w) = &s.window {
                windowed += 1;
                for ch in w {
                    windows.extend_from_slice(ch);
                }
                labels.extend(s.label_hz.iter().map(|x| *x as f32));
                match s.truth_hz {
                    Some(t) => truths.extend(t.iter().map(|x| *x as f32)),
                    None => truths.extend([f32::NAN; 3]),
                }
                profile_ix.push(pi as i32);
                session_ix.push(si as i32);
                shot_ix.push(s.shot_id as i32);
                iters.push(s.iterations as i32);
                headings.push(s.heading as f32);
                if let Some(m) = &tcn {
                    let hz = m.infer_hz(w)?;
                    raw.extend(hz.iter().map(|h| h / m.meta.output_scale_hz));
                    pred_hz.extend(hz);
                }
            }
            ds.shots.push(ShotMeta {
                session: si,
                shot_id: s.shot_id,
                hitter: s.hitter.clone(),
                profile: profile.clone(),
                label_hz: [s.label_hz.x, s.label_hz.y, s.label_hz.z],
                truth_hz: s.truth_hz.map(|t| [t.x, t.y, t.z]),
                iterations: s.iterations,
                window_error: s.window.as_ref().err().map(|e| e.to_string()),
            });
        }
        for (id, why) in &l.unlabelled {
            ds.unlabelled.push((si, *id, why.clone()));
        }
        eprintln!(
            "{}: {} shots labelled ({} with a pose window), {} not",
            path.display(),
            l.shots.len(),
            windowed,
            l.unlabelled.len()
        );
    }
    let all: Vec<f64> = errs.values().flatten().copied().collect();
    ds.label_rmse_hz = rmse(&all);
    for (p, e) in &errs {
        if let Some(r) = rmse(e) {
            ds.label_rmse_hz_by_profile.insert(p.clone(), r);
        }
    }
    let n = profile_ix.len();
    let npz_path = args.out.join("dataset.npz");
    let tmp = args.out.join("dataset.npz.partial");
    {
        let f = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
        let mut arrays = vec![
            npz::Array::F32("windows", vec![n, 6, 100], &windows),
            npz::Array::F32("labels_hz", vec![n, 3], &labels),
            npz::Array::F32("truth_hz", vec![n, 3], &truths),
            npz::Array::F32("heading", vec![n], &headings),
            npz::Array::I32("profile", vec![n], &profile_ix),
            npz::Array::I32("session", vec![n], &session_ix),
            npz::Array::I32("shot_id", vec![n], &shot_ix),
            npz::Array::I32("iterations", vec![n], &iters),
        ];
        if tcn.is_some() {
            arrays.push(npz::Array::F32("tcn_raw", vec![n, 3], &raw));
            arrays.push(npz::Array::F32("tcn_hz", vec![n, 3], &pred_hz));
        }
        npz::write(f, &arrays)?;
    }
    std::fs::rename(&tmp, &npz_path)?;
    std::fs::write(
        args.out.join("dataset.json"),
        serde_json::to_string_pretty(&ds)? + "\n",
    )?;
    println!(
        "{n} windows in {}; labels vs /truth/spin: RMSE {} Hz over {} shots",
        npz_path.display(),
        ds.label_rmse_hz
            .map(|r| format!("{r:.2}"))
            .unwrap_or_else(|| "-".into()),
        all.len()
    );
    for (p, r) in &ds.label_rmse_hz_by_profile {
        println!("  {p}: {r:.2} Hz");
    }
    Ok(crate::cli::Exit::Success)
}
