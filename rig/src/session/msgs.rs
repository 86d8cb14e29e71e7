//! The messages of a session (session-format.md), with their CDR layouts.

use super::cdr::{CdrError, CdrReader, CdrWriter};
use ballrig_timing::time::NS_PER_S;

/// A ROS 2 message ballrig writes.
pub trait RosEncode {
    /// Schema name, `pkg/msg/Type`.
    const TYPE: &'static str;
    fn encode(&self, w: &mut CdrWriter);

    fn to_cdr(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.encode(&mut w);
        w.finish()
    }
}

/// A ROS 2 message ballrig also reads.
pub trait RosMessage: RosEncode + Sized {
    fn decode(r: &mut CdrReader) -> Result<Self, CdrError>;

    fn from_cdr(payload: &[u8]) -> Result<Self, CdrError> {
        Self::decode(&mut CdrReader::new(payload)?)
    }
}

/// `std_msgs/Header`, with the stamp as ns.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Header {
    pub stamp_ns: i64,
    pub frame_id: String,
}

impl Header {
    pub fn new(stamp_ns: i64, frame_id: impl Into<String>) -> Self {
        Self {
            stamp_ns,
            frame_id: frame_id.into(),
        }
    }
    pub(crate) fn encode(&self, w: &mut CdrWriter) {
        let sec = self.stamp_ns.div_euclid(NS_PER_S);
        let nsec = self.stamp_ns.rem_euclid(NS_PER_S);
        w.i32(sec as i32);
        w.u32(nsec as u32);
        w.string(&self.frame_id);
    }
    pub(crate) fn decode(r: &mut CdrReader) -> Result<Self, CdrError> {
        let sec = r.i32("header.stamp.sec")? as i64;
        let nsec = r.u32("header.stamp.nanosec")? as i64;
        if nsec >= NS_PER_S {
            return Err(CdrError::Invalid {
                field: "header.stamp.nanosec",
                detail: format!("{nsec} is not below 1e9"),
            });
        }
        Ok(Self {
            stamp_ns: sec * NS_PER_S + nsec,
            frame_id: r.string("header.frame_id")?,
        })
    }
}

fn put_vec3(w: &mut CdrWriter, v: &[f64; 3]) {
    w.f64_array(v);
}

#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct BallDetection {
    pub header: Header,
    pub frame: u32,
    pub u: f64,
    pub v: f64,
    pub radius: f32,
    pub confidence: f32,
}

impl RosEncode for BallDetection {
    const TYPE: &'static str = "ballrig_msgs/msg/BallDetection";
    fn encode(&self, w: &mut CdrWriter) {
        self.header.encode(w);
        w.u32(self.frame);
        w.f64(self.u);
        w.f64(self.v);
        w.f32(self.radius);
        w.f32(self.confidence);
    }
}

impl RosMessage for BallDetection {
    fn decode(r: &mut CdrReader) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::decode(r)?,
            frame: r.u32("frame")?,
            u: r.f64("u")?,
            v: r.f64("v")?,
            radius: r.f32("radius")?,
            confidence: r.f32("confidence")?,
        })
    }
}

#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct PoseKeypoints {
    pub header: Header,
    pub layout: String,
    pub track_id: i32,
    pub box_score: f32,
    pub x: Vec<f32>,
    pub y: Vec<f32>,
    pub score: Vec<f32>,
}

impl RosEncode for PoseKeypoints {
    const TYPE: &'static str = "ballrig_msgs/msg/PoseKeypoints";
    fn encode(&self, w: &mut CdrWriter) {
        self.header.encode(w);
        w.string(&self.layout);
        w.i32(self.track_id);
        w.f32(self.box_score);
        w.f32_seq(&self.x);
        w.f32_seq(&self.y);
        w.f32_seq(&self.score);
    }
}

impl RosMessage for PoseKeypoints {
    fn decode(r: &mut CdrReader) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::decode(r)?,
            layout: r.string("layout")?,
            track_id: r.i32("track_id")?,
            box_score: r.f32("box_score")?,
            x: r.f32_seq("x")?,
            y: r.f32_seq("y")?,
            score: r.f32_seq("score")?,
        })
    }
}

#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct ShotEvent {
    pub header: Header,
    pub shot_id: u32,
    pub hitter: String,
}

impl RosEncode for ShotEvent {
    const TYPE: &'static str = "ballrig_msgs/msg/ShotEvent";
    fn encode(&self, w: &mut CdrWriter) {
        self.header.encode(w);
        w.u32(self.shot_id);
        w.string(&self.hitter);
    }
}

impl RosMessage for ShotEvent {
    fn decode(r: &mut CdrReader) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::decode(r)?,
            shot_id: r.u32("shot_id")?,
            hitter: r.string("hitter")?,
        })
    }
}

#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct BallStateMsg {
    pub header: Header,
    pub shot_id: u32,
    pub position: [f64; 3],
    pub velocity: [f64; 3],
    pub spin: [f64; 3],
}

impl RosEncode for BallStateMsg {
    const TYPE: &'static str = "ballrig_msgs/msg/BallState";
    fn encode(&self, w: &mut CdrWriter) {
        self.header.encode(w);
        w.u32(self.shot_id);
        put_vec3(w, &self.position);
        put_vec3(w, &self.velocity);
        put_vec3(w, &self.spin);
    }
}

impl RosMessage for BallStateMsg {
    fn decode(r: &mut CdrReader) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::decode(r)?,
            shot_id: r.u32("shot_id")?,
            position: r.f64_array("position")?,
            velocity: r.f64_array("velocity")?,
            spin: r.f64_array("spin")?,
        })
    }
}

#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct BallBounce {
    pub header: Header,
    pub shot_id: u32,
    pub index: u32,
    pub position: [f64; 3],
}

impl RosEncode for BallBounce {
    const TYPE: &'static str = "ballrig_msgs/msg/BallBounce";
    fn encode(&self, w: &mut CdrWriter) {
        self.header.encode(w);
        w.u32(self.shot_id);
        w.u32(self.index);
        put_vec3(w, &self.position);
    }
}

impl RosMessage for BallBounce {
    fn decode(r: &mut CdrReader) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::decode(r)?,
            shot_id: r.u32("shot_id")?,
            index: r.u32("index")?,
            position: r.f64_array("position")?,
        })
    }
}

#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct SpinLabel {
    pub header: Header,
    pub shot_id: u32,
    pub spin: [f64; 3],
    pub source: String,
}

impl RosEncode for SpinLabel {
    const TYPE: &'static str = "ballrig_msgs/msg/SpinLabel";
    fn encode(&self, w: &mut CdrWriter) {
        self.header.encode(w);
        w.u32(self.shot_id);
        put_vec3(w, &self.spin);
        w.string(&self.source);
    }
}

impl RosMessage for SpinLabel {
    fn decode(r: &mut CdrReader) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::decode(r)?,
            shot_id: r.u32("shot_id")?,
            spin: r.f64_array("spin")?,
            source: r.string("source")?,
        })
    }
}

/// `sensor_msgs/CameraInfo`.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct CameraInfo {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub distortion_model: String,
    pub d: Vec<f64>,
    pub k: [f64; 9],
    pub r: [f64; 9],
    pub p: [f64; 12],
    pub binning_x: u32,
    pub binning_y: u32,
    /// x_offset, y_offset, height, width, do_rectify.
    pub roi: (u32, u32, u32, u32, bool),
}

impl RosEncode for CameraInfo {
    const TYPE: &'static str = "sensor_msgs/msg/CameraInfo";
    fn encode(&self, w: &mut CdrWriter) {
        self.header.encode(w);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.distortion_model);
        w.f64_seq(&self.d);
        w.f64_array(&self.k);
        w.f64_array(&self.r);
        w.f64_array(&self.p);
        w.u32(self.binning_x);
        w.u32(self.binning_y);
        w.u32(self.roi.0);
        w.u32(self.roi.1);
        w.u32(self.roi.2);
        w.u32(self.roi.3);
        w.bool(self.roi.4);
    }
}

impl RosMessage for CameraInfo {
    fn decode(r: &mut CdrReader) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::decode(r)?,
            height: r.u32("height")?,
            width: r.u32("width")?,
            distortion_model: r.string("distortion_model")?,
            d: r.f64_seq("d")?,
            k: r.f64_array("k")?,
            r: r.f64_array("r")?,
            p: r.f64_array("p")?,
            binning_x: r.u32("binning_x")?,
            binning_y: r.u32("binning_y")?,
            roi: (
                r.u32("roi.x_offset")?,
                r.u32("roi.y_offset")?,
                r.u32("roi.height")?,
                r.u32("roi.width")?,
                r.bool("roi.do_rectify")?,
            ),
        })
    }
}

/// `geometry_msgs/TransformStamped`; rotation as x, y, z, w.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub translation: [f64; 3],
    pub rotation: [f64; 4],
}

/// `tf2_msgs/TFMessage`.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}

impl RosEncode for TfMessage {
    const TYPE: &'static str = "tf2_msgs/msg/TFMessage";
    fn encode(&self, w: &mut CdrWriter) {
        w.u32(self.transforms.len() as u32);
        for t in &self.transforms {
            t.header.encode(w);
            w.string(&t.child_frame_id);
            w.f64_array(&t.translation);
            w.f64_array(&t.rotation);
        }
    }
}

impl RosMessage for TfMessage {
    fn decode(r: &mut CdrReader) -> Result<Self, CdrError> {
        // Each transform takes at least 8 + 4 + 4 + 56 bytes.
        let n = r.struct_seq_len("transforms", 72)?;
        let mut transforms = Vec::with_capacity(n);
        for _ in 0..n {
            transforms.push(TransformStamped {
                header: Header::decode(r)?,
                child_frame_id: r.string("transforms.child_frame_id")?,
                translation: r.f64_array("transforms.transform.translation")?,
                rotation: r.f64_array("transforms.transform.rotation")?,
            });
        }
        Ok(Self { transforms })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips() {
        let d = BallDetection {
            header: Header::new(1_767_225_600_123_456_789, "camera_3"),
            frame: 42,
            u: 700.25,
            v: 512.5,
            radius: 4.0,
            confidence: 0.9,
        };
        assert_eq!(BallDetection::from_cdr(&d.to_cdr()).unwrap(), d);
        let c = CameraInfo {
            header: Header::new(5, "camera_0"),
            height: 1080,
            width: 1440,
            distortion_model: "plumb_bob".into(),
            d: vec![0.1, -0.2, 0.0, 0.0, 0.01],
            k: [1.0; 9],
            roi: (1, 2, 3, 4, true),
            ..Default::default()
        };
        assert_eq!(CameraInfo::from_cdr(&c.to_cdr()).unwrap(), c);
        let tf = TfMessage {
            transforms: vec![TransformStamped {
                header: Header::new(-3, "world"),
                child_frame_id: "camera_1".into(),
                translation: [1.0, 2.0, 3.0],
                rotation: [0.0, 0.0, 0.0, 1.0],
            }],
        };
        assert_eq!(TfMessage::from_cdr(&tf.to_cdr()).unwrap(), tf);
        let cut = &d.to_cdr()[..30];
        assert!(BallDetection::from_cdr(cut).is_err());
    }
}
