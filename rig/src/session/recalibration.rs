//! A session read as if recalibrated: other cameras, each camera's clock
//! shifted, the world moved. `calibrate` writes its output this way, and
//! tracks each round's calibration by reading the recorded session through
//! one in memory (`SessionFile::recalibrated`), record for record what the
//! written file would read as, with no file between the rounds.

use super::calibration::{camera_index, camera_info_of, transform_of};
use super::reader::Payload;
use ballrig_estimator::camera::Camera;
use ballrig_estimator::physics::Vec3;
use ballrig_timing::time::ns;
use nalgebra::UnitQuaternion;
use std::collections::BTreeMap;

#[derive(Clone, Debug)]
pub struct Recalibration {
    pub cams: Vec<Camera>,
    /// Subtracted from each camera's detection stamps, s.
    pub offsets: BTreeMap<u8, f64>,
    /// The recorded world to this one.
    pub frame: (UnitQuaternion<f64>, Vec3),
    /// Set in the session's metadata: the calibration it replaces, and
    /// what made this one.
    pub metadata: BTreeMap<String, String>,
}

impl Recalibration {
    /// `cams` etc. in place of `recorded` (kept in the metadata as
    /// `calibration_previous`); `note` says what made them.
    pub fn new(
        recorded: &[Camera],
        cams: &[Camera],
        offsets: &BTreeMap<u8, f64>,
        frame: &(UnitQuaternion<f64>, Vec3),
        note: &str,
    ) -> Self {
        let previous: BTreeMap<String, serde_json::Value> = recorded
            .iter()
            .map(|c| {
                let q = c.rotation.quaternion();
                (
                    format!("camera_{}", c.id),
                    serde_json::json!({"center": [c.center.x, c.center.y, c.center.z], "rotation_xyzw": [q.i, q.j, q.k, q.w]}),
                )
            })
            .collect();
        let metadata = BTreeMap::from([
            (
                "calibration_previous".to_string(),
                // A map of JSON values always serialises.
                serde_json::to_string(&previous).unwrap_or_default(),
            ),
            ("calibrated".to_string(), note.to_string()),
            // The moved world's court is z = 0.
            ("ground_z".to_string(), "0".to_string()),
        ]);
        Self {
            cams: cams.to_vec(),
            offsets: offsets.clone(),
            frame: *frame,
            metadata,
        }
    }

    /// The session's metadata as recalibrated.
    pub fn apply_metadata(&self, meta: &mut BTreeMap<String, String>) {
        meta.extend(self.metadata.clone());
    }

    /// One record's payload as recalibrated: the cameras' transforms and
    /// intrinsics (the focal length as refined; everything else as
    /// recorded), detection stamps by their clock's offset, the truth
    /// moved with the world.
    pub fn apply(&self, payload: &mut Payload) {
        let (q, o) = &self.frame;
        let moved = |p: [f64; 3]| {
            let v = q * (Vec3::from(p) - o);
            [v.x, v.y, v.z]
        };
        let turned = |p: [f64; 3]| {
            let v = q * Vec3::from(p);
            [v.x, v.y, v.z]
        };
        let cam = |id: u8| self.cams.iter().find(|c| c.id == id);
        match payload {
            Payload::Tf(tf) => {
                for t in &mut tf.transforms {
                    if let Some(c) = camera_index(&t.child_frame_id).and_then(cam) {
                        *t = transform_of(c, t.header.stamp_ns);
                    }
                }
            }
            Payload::CameraInfo { camera, info } => {
                if let Some(c) = cam(*camera) {
                    let fresh = camera_info_of(c, info.header.stamp_ns);
                    info.k = fresh.k;
                    info.p = fresh.p;
                }
            }
            Payload::Detection { camera, det } => {
                if let Some(off) = self.offsets.get(camera) {
                    det.header.stamp_ns -= ns(*off);
                }
            }
            Payload::TruthBall(b) => {
                b.position = moved(b.position);
                b.velocity = turned(b.velocity);
                b.spin = turned(b.spin);
            }
            Payload::TruthBounce(b) => b.position = moved(b.position),
            Payload::TruthSpin(s) => s.spin = turned(s.spin),
            _ => {}
        }
    }
}
