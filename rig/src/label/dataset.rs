//! The TCN's dataset from labelled sessions (`ballrig label`):
//! DIR/dataset.npz and DIR/dataset.json.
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

use super::{label_session, npz};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(serde::Serialize)]
pub struct ShotMeta {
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
pub struct Dataset {
    ballrig_dataset: u32,
    sessions: Vec<BTreeMap<String, String>>,
    profiles: Vec<String>,
    shots: Vec<ShotMeta>,
    unlabelled: Vec<(usize, u32, String)>,
    pub label_rmse_hz: Option<f64>,
    pub label_rmse_hz_by_profile: BTreeMap<String, f64>,
}

fn rmse(errs: &[f64]) -> Option<f64> {
    (!errs.is_empty()).then(|| (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt())
}

/// What a dataset written holds.
pub struct Written {
    /// Shots with a window (the arrays' N).
    pub windows: usize,
    pub npz: PathBuf,
    pub dataset: Dataset,
    /// Shots whose label was checked against /truth/spin.
    pub checked: usize,
}

/// Labels every session (`hitter_track` as `label --hitter-track`), runs
/// the TCN at `predict` on each window if given, and writes the dataset
/// into `out`; `on_session` hears each session's path, shots labelled,
/// those with a window, and shots not labelled.
pub fn write(
    sessions: &[PathBuf],
    hitter_track: Option<i32>,
    predict: Option<&Path>,
    out: &Path,
    mut on_session: impl FnMut(&Path, usize, usize, usize),
) -> anyhow::Result<Written> {
    std::fs::create_dir_all(out)?;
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
    let tcn = match predict {
        Some(p) => Some(ballrig_estimator::tcn::SpinTcn::load(p)?),
        None => None,
    };
    let (mut raw, mut pred_hz) = (Vec::new(), Vec::new());
    let mut errs: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for (si, path) in sessions.iter().enumerate() {
        let l = label_session(path, hitter_track)?;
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
        on_session(path, l.shots.len(), windowed, l.unlabelled.len());
    }
    let all: Vec<f64> = errs.values().flatten().copied().collect();
    ds.label_rmse_hz = rmse(&all);
    for (p, e) in &errs {
        if let Some(r) = rmse(e) {
            ds.label_rmse_hz_by_profile.insert(p.clone(), r);
        }
    }
    let n = profile_ix.len();
    let npz_path = out.join("dataset.npz");
    let tmp = out.join("dataset.npz.partial");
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
        out.join("dataset.json"),
        serde_json::to_string_pretty(&ds)? + "\n",
    )?;
    Ok(Written {
        windows: n,
        npz: npz_path,
        dataset: ds,
        checked: all.len(),
    })
}
