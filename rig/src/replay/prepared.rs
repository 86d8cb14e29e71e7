//! A prepared run: the session opened once, its cameras, truth and shots
//! read in one pass, the truth to score against (hindsight truth for a
//! field recording) and the TCN loaded, before anything is replayed.

use super::ReplayOptions;
use crate::drive::make_tracker;
use crate::drive::{Driver, SpinPriorMode, SpinPriors};
use crate::results::TruthKind;
use crate::session::SessionFile;
use crate::truth::SessionTruth;
use ballrig_estimator::camera::Camera;
use ballrig_estimator::tcn::SpinTcn;
use ballrig_estimator::tracker::Tracker;
use ballrig_timing::clock::Clock;
use std::path::Path;
use std::sync::Arc;

pub struct Prepared {
    pub file: SessionFile,
    /// The calibration at the head of the session (before its first
    /// detection).
    pub cameras: Vec<Camera>,
    /// The session's own truth.
    pub session_truth: SessionTruth,
    /// The truth scored against: the session's, or hindsight truth.
    pub truth: SessionTruth,
    pub truth_kind: TruthKind,
    /// Landings the truth could not fix (observed truth), with why.
    pub unscored: Vec<crate::observed::Unscored>,
    pub tcn: Option<Arc<SpinTcn>>,
    /// The session's metadata record (its `ball`, when it carries one).
    pub metadata: std::collections::BTreeMap<String, String>,
}

impl Prepared {
    /// Opens the session and reads it once. The truth scored against
    /// (`opts.truth`): the session's own where it has bounces (`reference`
    /// when its metadata says they come from other code's trajectory);
    /// otherwise, or when asked, observed truth (the detections read once
    /// more, `observed`). Hindsight truth, which replays the session, is
    /// [`Prepared::new`]'s (replay/hindsight.rs).
    pub fn open(opts: &ReplayOptions) -> anyhow::Result<Self> {
        let file = SessionFile::open(&opts.session)?.recalibrated(opts.recalibration.clone());
        let mut r = file.reader()?;
        let mut at_first = None;
        let truth = SessionTruth::collect(&mut r, |r| at_first = Some(r.cameras()));
        let cameras: Vec<Camera> = at_first
            .unwrap_or_else(|| r.cameras())
            .into_values()
            .collect();
        if cameras.is_empty() {
            anyhow::bail!(
                "{}: no camera has a calibration (camera_info and /tf_static): nothing to replay",
                opts.session.display()
            );
        }
        let tcn = match opts.spin_prior {
            SpinPriorMode::Tcn => Some(load_tcn(opts.tcn_model.as_deref())?),
            _ => None,
        };
        let mut p = Prepared {
            file,
            cameras,
            session_truth: truth.clone(),
            truth,
            truth_kind: match r
                .metadata
                .get(crate::truth::TRUTH_SOURCE_KEY)
                .map(String::as_str)
            {
                Some("reference") => TruthKind::Reference,
                _ => TruthKind::Session,
            },
            // A reference's landings its import could not fix.
            unscored: r
                .metadata
                .get(crate::truth::UNSCORED_KEY)
                .and_then(|j| serde_json::from_str(j).ok())
                .unwrap_or_default(),
            tcn,
            metadata: r.metadata.clone(),
        };
        use crate::results::TruthChoice;
        let observe = match opts.truth {
            TruthChoice::Auto => !p.truth.has_bounces(),
            TruthChoice::Observed => true,
            TruthChoice::Hindsight => false,
        };
        if observe {
            let court_z = p
                .metadata
                .get("ground_z")
                .and_then(|z| z.parse::<f64>().ok())
                .filter(|z| z.is_finite())
                .unwrap_or(0.0);
            let o = crate::observed::observe(
                &mut p.file.reader()?,
                &p.cameras,
                &p.session_truth,
                court_z,
            );
            p.truth = o.truth;
            p.unscored = o.unscored;
            p.truth_kind = TruthKind::Observed;
        }
        Ok(p)
    }

    /// The driver of a run: the tracker, the spin priors from the truth
    /// scored against, the excluded cameras and the TCN.
    pub fn driver<T: Tracker + ?Sized>(
        &self,
        opts: &ReplayOptions,
        tracker: Box<T>,
        clock: Arc<dyn Clock>,
    ) -> Driver<T> {
        let labels = self
            .truth
            .shots
            .iter()
            .filter_map(|(id, s)| s.spin.map(|w| (*id, w)))
            .collect();
        let d = Driver::new(tracker, SpinPriors::new(opts.spin_prior, labels), clock)
            .exclude(&opts.exclude_cameras);
        match &self.tcn {
            Some(t) => d.with_tcn(t.clone()),
            None => d,
        }
    }

    /// The tracker `opts` names, for these cameras.
    pub fn tracker(&self, opts: &ReplayOptions) -> Box<dyn Tracker + Send> {
        make_tracker(opts.estimator, &self.cameras, opts.fg, opts.baseline)
    }
}

/// The committed TCN, built into the binary so `--spin-prior tcn` works
/// anywhere.
const BUILTIN_TCN: &[u8] = include_bytes!("../../../fixtures/models/spin_tcn.onnx");
const BUILTIN_TCN_META: &str = include_str!("../../../fixtures/models/spin_tcn.json");

/// The TCN at `path`, or the built-in one (loaded and optimised once per
/// process).
pub fn load_tcn(path: Option<&Path>) -> anyhow::Result<Arc<SpinTcn>> {
    static BUILTIN: std::sync::OnceLock<Arc<SpinTcn>> = std::sync::OnceLock::new();
    match path {
        Some(p) => Ok(Arc::new(SpinTcn::load(p)?)),
        None => {
            if let Some(m) = BUILTIN.get() {
                return Ok(m.clone());
            }
            let m = Arc::new(SpinTcn::from_bytes(
                BUILTIN_TCN,
                BUILTIN_TCN_META,
                Path::new("fixtures/models/spin_tcn.onnx"),
            )?);
            Ok(BUILTIN.get_or_init(|| m).clone())
        }
    }
}
