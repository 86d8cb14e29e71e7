//! What a session topic carries, from its name (session-format.md).

use super::calibration::camera_index;
use super::msgs::*;

/// What a topic carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Topic {
    Ball(u8),
    CameraInfo(u8),
    TfStatic,
    Pose,
    Shots,
    TruthBall,
    TruthBounce,
    TruthSpin,
    /// Not in the spec: ignored.
    Other,
}

impl Topic {
    pub fn parse(topic: &str) -> Topic {
        match topic {
            "/tf_static" => return Topic::TfStatic,
            "/pose/keypoints" => return Topic::Pose,
            "/shots" => return Topic::Shots,
            "/truth/ball" => return Topic::TruthBall,
            "/truth/bounce" => return Topic::TruthBounce,
            "/truth/spin" => return Topic::TruthSpin,
            _ => {}
        }
        let mut parts = topic.trim_start_matches('/').splitn(2, '/');
        match (parts.next().and_then(camera_index), parts.next()) {
            (Some(n), Some("ball")) => Topic::Ball(n),
            (Some(n), Some("camera_info")) => Topic::CameraInfo(n),
            _ => Topic::Other,
        }
    }

    /// The schema the spec gives this topic.
    pub fn schema(self) -> Option<&'static str> {
        Some(match self {
            Topic::Ball(_) => BallDetection::TYPE,
            Topic::CameraInfo(_) => CameraInfo::TYPE,
            Topic::TfStatic => TfMessage::TYPE,
            Topic::Pose => PoseKeypoints::TYPE,
            Topic::Shots => ShotEvent::TYPE,
            Topic::TruthBall => BallStateMsg::TYPE,
            Topic::TruthBounce => BallBounce::TYPE,
            Topic::TruthSpin => SpinLabel::TYPE,
            Topic::Other => return None,
        })
    }
}
