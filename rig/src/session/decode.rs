//! A message's bytes to a [`Record`]: its channel's topic and schema, the
//! CDR decoded and checked, problems counted.

use super::calibration::{camera_index, intrinsics_from, pose_from};
use super::msgs::*;
use super::problems::{ProblemKind, Problems};
use super::reader::{Payload, Record, SessionReader, MAX_GAP_NS};
use super::topic::Topic;
use mcap::records::MessageHeader;

impl SessionReader {
    pub(super) fn handle(&mut self, h: &MessageHeader, data: &[u8]) -> Option<Record> {
        let Some(stats) = self.channels.get_mut(&h.channel_id) else {
            self.problems.add(
                ProblemKind::Incomplete,
                None,
                Some(h.log_time),
                format!(
                    "message on channel id {}, which the file does not define where this reader looks (the summary, or the data section before it): skipped",
                    h.channel_id
                ),
            );
            return None;
        };
        stats.messages += 1;
        let kind = stats.kind?;
        let topic = stats.topic.clone();
        let t = h.log_time;
        let decode_err = |problems: &mut Problems, e: super::cdr::CdrError| {
            problems.add(
                ProblemKind::Decode,
                Some(&topic),
                Some(t),
                format!("message does not decode: {e}"),
            );
            None
        };
        let payload = match kind {
            Topic::Other => return None,
            Topic::Ball(camera) => {
                let det = match BallDetection::from_cdr(data) {
                    Ok(d) => d,
                    Err(e) => return decode_err(&mut self.problems, e),
                };
                if !(det.u.is_finite() && det.v.is_finite()) {
                    self.problems.add(
                        ProblemKind::NonFinite,
                        Some(&topic),
                        Some(t),
                        format!(
                            "detection frame {} has pixel ({}, {})",
                            det.frame, det.u, det.v
                        ),
                    );
                    return None;
                }
                Payload::Detection { camera, det }
            }
            Topic::CameraInfo(camera) => {
                let info = match CameraInfo::from_cdr(data) {
                    Ok(d) => d,
                    Err(e) => return decode_err(&mut self.problems, e),
                };
                Payload::CameraInfo {
                    camera,
                    info: Box::new(info),
                }
            }
            Topic::TfStatic => {
                let tf = match TfMessage::from_cdr(data) {
                    Ok(d) => d,
                    Err(e) => return decode_err(&mut self.problems, e),
                };
                Payload::Tf(tf)
            }
            Topic::Pose => match PoseKeypoints::from_cdr(data) {
                Ok(p) => Payload::Pose(p),
                Err(e) => return decode_err(&mut self.problems, e),
            },
            Topic::Shots => match ShotEvent::from_cdr(data) {
                Ok(p) => Payload::Shot(p),
                Err(e) => return decode_err(&mut self.problems, e),
            },
            Topic::TruthBall => match BallStateMsg::from_cdr(data) {
                Ok(p) => Payload::TruthBall(p),
                Err(e) => return decode_err(&mut self.problems, e),
            },
            Topic::TruthBounce => match BallBounce::from_cdr(data) {
                Ok(p) => Payload::TruthBounce(p),
                Err(e) => return decode_err(&mut self.problems, e),
            },
            Topic::TruthSpin => match SpinLabel::from_cdr(data) {
                Ok(p) => Payload::TruthSpin(p),
                Err(e) => return decode_err(&mut self.problems, e),
            },
        };
        // Read as recalibrated (calibrate's rounds), before the cameras
        // are taken from it.
        let mut payload = payload;
        if let Some(r) = &self.recalibration {
            r.apply(&mut payload);
        }
        if !self.register(&payload, &topic, t) {
            return None;
        }
        let stamp = match &payload {
            Payload::Detection { det, .. } => Some(det.header.stamp_ns),
            Payload::Pose(p) => Some(p.header.stamp_ns),
            Payload::Shot(s) => Some(s.header.stamp_ns),
            _ => None,
        };
        if let Some(stamp) = stamp {
            let off = i128::from(stamp) - i128::from(t);
            if off.unsigned_abs() > u128::from(MAX_GAP_NS) {
                self.problems.add(
                    ProblemKind::BadStamp,
                    Some(&topic),
                    Some(t),
                    format!("stamp {stamp} ns is more than an hour from the log time; skipped"),
                );
                return None;
            }
        }
        Some(Record {
            log_time: h.log_time,
            publish_time: h.publish_time,
            payload,
        })
    }

    /// The cameras as the records give them (each transform and camera_info
    /// taken, a bad one counted), and a detection kept only from a camera
    /// calibrated by then: whether the record is delivered.
    fn register(&mut self, payload: &Payload, topic: &str, t: u64) -> bool {
        match payload {
            Payload::Detection { camera, .. } => {
                let calibrated = self
                    .cameras
                    .get(camera)
                    .is_some_and(|c| c.intrinsics.is_some() && c.pose.is_some());
                if !calibrated {
                    self.problems.add(
                        ProblemKind::NoCalibration,
                        Some(topic),
                        Some(t),
                        format!("camera_{camera} has no calibration (camera_info and /tf_static) before this detection"),
                    );
                    return false;
                }
            }
            Payload::CameraInfo { camera, info } => match intrinsics_from(info) {
                Ok(k) => self.cameras.entry(*camera).or_default().intrinsics = Some(k),
                Err(e) => {
                    self.problems
                        .add(ProblemKind::BadCalibration, Some(topic), Some(t), e);
                    return false;
                }
            },
            Payload::Tf(tf) => {
                for tr in &tf.transforms {
                    let Some(cam) = camera_index(&tr.child_frame_id) else {
                        continue;
                    };
                    if tr.header.frame_id != "world" {
                        self.problems.add(
                            ProblemKind::BadCalibration,
                            Some(topic),
                            Some(t),
                            format!(
                                "transform to {} is from `{}`, expected `world`",
                                tr.child_frame_id, tr.header.frame_id
                            ),
                        );
                        continue;
                    }
                    match pose_from(tr) {
                        Ok(p) => self.cameras.entry(cam).or_default().pose = Some(p),
                        Err(e) => self.problems.add(
                            ProblemKind::BadCalibration,
                            Some(topic),
                            Some(t),
                            format!("{}: {e}", tr.child_frame_id),
                        ),
                    }
                }
            }
            _ => {}
        }
        true
    }
}
