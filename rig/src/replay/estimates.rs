//! The estimates file of a replay (`--out FILE.mcap`): plain ROS 2 MCAP with
//! the calibration (so Foxglove draws the camera frustums from camera_info
//! and /tf_static), the estimated ball state and landing statement after
//! every detection, its landing error where the session has the truth, and
//! 3D markers at 30 Hz of session time: the ball, its track, the predicted
//! path and the landing points.

use super::Event;
use crate::drive::Consumer;
use crate::session::calibration::{camera_info_of, frame_name, transform_of};
use crate::session::msgs::{BallStateMsg, Header, TfMessage};
use crate::session::viz::{
    LandingError, LandingPrediction, Marker, MarkerArray, LINE_STRIP, SPHERE, SPHERE_LIST,
};
use crate::session::SessionWriter;
use crate::truth::SessionTruth;
use ballrig_estimator::camera::Camera;
use ballrig_estimator::physics::{predict_path, BallParams};
use ballrig_timing::time::SessionTime;
use std::collections::BTreeMap;
use std::path::Path;

pub struct EstimatesWriter {
    w: SessionWriter,
    truth: SessionTruth,
    params: BallParams,
    track: Vec<[f64; 3]>,
    last_marker_ns: Option<i64>,
    last_shot: Option<u32>,
    pub written: u64,
    /// The first write that failed: nothing is written after it.
    failed: Option<anyhow::Error>,
}

impl EstimatesWriter {
    pub fn create(
        path: &Path,
        cams: &[Camera],
        truth: &SessionTruth,
        params: BallParams,
        meta: BTreeMap<String, String>,
    ) -> anyhow::Result<Self> {
        let mut m = meta;
        m.insert("source".into(), "replay".into());
        let mut w = SessionWriter::create(path, &m)?;
        let t0 = truth.epoch_ns;
        let tf = TfMessage {
            transforms: cams.iter().map(|c| transform_of(c, t0)).collect(),
        };
        w.write("/tf_static", t0 as u64, t0 as u64, &tf)?;
        for c in cams {
            let topic = format!("/{}/camera_info", frame_name(c.id));
            w.write(&topic, t0 as u64, t0 as u64, &camera_info_of(c, t0))?;
        }
        Ok(Self {
            w,
            truth: truth.clone(),
            params,
            track: Vec::new(),
            last_marker_ns: None,
            last_shot: None,
            written: 0,
            failed: None,
        })
    }

    /// Whether a write has failed (the file then reads up to it).
    pub fn failed(&self) -> bool {
        self.failed.is_some()
    }

    fn write_event(&mut self, e: &Event) -> anyhow::Result<()> {
        let Some(e) = e.fed() else {
            return Ok(());
        };
        let Some(est) = e.estimate else {
            return Ok(());
        };
        let epoch = self.truth.epoch_ns;
        let t = SessionTime::from_secs(est.t);
        let stamp = t.stamp(epoch);
        let log = (e.delivery.arrival + e.compute_ns).stamp(epoch) as u64;
        let shot = self.truth.shot_at(t).map(|s| s.id).unwrap_or(u32::MAX);
        if self.last_shot != Some(shot) {
            self.track.clear();
            self.last_shot = Some(shot);
        }
        let s = &est.state;
        self.w.write(
            "/estimate/ball",
            log,
            log,
            &BallStateMsg {
                header: Header::new(stamp, "world"),
                shot_id: shot,
                position: s.p.into(),
                velocity: s.v.into(),
                spin: s.w.into(),
            },
        )?;
        let land = |l: Option<ballrig_estimator::tracker::LandingEstimate>| {
            l.map(|l| {
                (
                    [l.p.x, l.p.y, l.p.z],
                    SessionTime::from_secs(l.t).stamp(epoch),
                    l.observed,
                )
            })
        };
        self.w.write(
            "/estimate/landing",
            log,
            log,
            &LandingPrediction {
                header: Header::new(stamp, "world"),
                shot_id: shot,
                bounces_seen: est.bounces,
                first: land(est.first),
                second: land(est.second),
            },
        )?;
        self.written += 2;
        if let Some(truth) = self.truth.shot_at(t) {
            let stated = |l: Option<ballrig_estimator::tracker::LandingEstimate>| l.map(|l| l.p);
            self.w.write(
                "/estimate/landing_error",
                log,
                log,
                &LandingError {
                    header: Header::new(stamp, "world"),
                    shot_id: shot,
                    first_m: crate::scoring::landing_error(stated(est.first), truth.bounces[0]),
                    second_m: crate::scoring::landing_error(stated(est.second), truth.bounces[1]),
                },
            )?;
            self.written += 1;
        }
        if self.track.len() < 4096 {
            self.track.push(s.p.into());
        }
        if self.last_marker_ns.is_none_or(|t| stamp - t >= 33_000_000) {
            self.last_marker_ns = Some(stamp);
            let h = Header::new(stamp, "world");
            let life = 200_000_000;
            let path: Vec<[f64; 3]> = predict_path(s, &self.params, 0.02, 4.0)
                .into_iter()
                .map(Into::into)
                .collect();
            let landings: Vec<[f64; 3]> = [est.first, est.second]
                .iter()
                .flatten()
                .map(|l| l.p.into())
                .collect();
            // Drawn a few times their size, to be seen across a court.
            let markers = vec![
                Marker {
                    header: h.clone(),
                    ns: "ball".into(),
                    id: 0,
                    kind: SPHERE,
                    position: s.p.into(),
                    scale: [0.25; 3],
                    color: [1.0, 0.9, 0.1, 1.0],
                    lifetime_ns: life,
                    points: vec![],
                },
                Marker {
                    header: h.clone(),
                    ns: "track".into(),
                    id: 1,
                    kind: LINE_STRIP,
                    scale: [0.06, 0.0, 0.0],
                    color: [0.2, 0.8, 1.0, 1.0],
                    lifetime_ns: life,
                    points: self.track.clone(),
                    ..Default::default()
                },
                Marker {
                    header: h.clone(),
                    ns: "predicted".into(),
                    id: 2,
                    kind: LINE_STRIP,
                    scale: [0.05, 0.0, 0.0],
                    color: [1.0, 0.4, 0.2, 0.8],
                    lifetime_ns: life,
                    points: path,
                    ..Default::default()
                },
                Marker {
                    header: h,
                    ns: "landing".into(),
                    id: 3,
                    kind: SPHERE_LIST,
                    scale: [0.4; 3],
                    color: [1.0, 0.1, 0.1, 1.0],
                    lifetime_ns: life,
                    points: landings,
                    ..Default::default()
                },
            ];
            self.w
                .write("/viz/markers", log, log, &MarkerArray { markers })?;
            self.written += 1;
        }
        Ok(())
    }

    /// Closes the file; `complete` is false after an interruption.
    /// Closes the file; after a failed write, that write's error (the
    /// file left as it was, readable up to it).
    pub fn finish(mut self, complete: bool) -> anyhow::Result<()> {
        if let Some(e) = self.failed {
            return Err(e);
        }
        let mut meta = BTreeMap::new();
        meta.insert("complete".to_string(), complete.to_string());
        meta.insert("messages".to_string(), self.written.to_string());
        self.w.write_metadata("ballrig.replay", meta)?;
        self.w.finish()?;
        Ok(())
    }
}

impl Consumer for EstimatesWriter {
    fn on_event(&mut self, e: &Event) {
        if self.failed.is_none() {
            if let Err(err) = self.write_event(e) {
                self.failed = Some(err);
            }
        }
    }
}
