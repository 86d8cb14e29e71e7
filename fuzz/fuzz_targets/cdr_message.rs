//! Single CDR messages of each type the reader decodes: the first byte
//! picks the type, the rest is the payload. Calibration messages also go
//! through the conversions the reader applies.
#![no_main]
use libfuzzer_sys::fuzz_target;
use rig::session::calibration::{intrinsics_from, pose_from};
use rig::session::msgs::*;

fuzz_target!(|data: &[u8]| {
    let Some((&kind, payload)) = data.split_first() else {
        return;
    };
    match kind % 8 {
        0 => {
            let _ = BallDetection::from_cdr(payload);
        }
        1 => {
            if let Ok(info) = CameraInfo::from_cdr(payload) {
                let _ = intrinsics_from(&info);
            }
        }
        2 => {
            if let Ok(tf) = TfMessage::from_cdr(payload) {
                for t in &tf.transforms {
                    let _ = pose_from(t);
                }
            }
        }
        3 => {
            if let Ok(p) = PoseKeypoints::from_cdr(payload) {
                if let Some(layout) = ballrig_estimator::tcn::Layout::parse(&p.layout) {
                    let _ = ballrig_estimator::tcn::PoseSample::from_keypoints(
                        0.0, p.track_id, layout, &p.x, &p.y, &p.score,
                    );
                }
            }
        }
        4 => {
            let _ = ShotEvent::from_cdr(payload);
        }
        5 => {
            let _ = BallStateMsg::from_cdr(payload);
        }
        6 => {
            let _ = BallBounce::from_cdr(payload);
        }
        _ => {
            let _ = SpinLabel::from_cdr(payload);
        }
    }
});
