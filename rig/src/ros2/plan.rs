//! What a ROS 2 replay publishes, read from the session before the clock
//! starts: each spec topic (never `/truth/*`) with its type and the QoS its
//! channel records, the latched messages (calibration), and every streamed
//! message's CDR by what identifies it in a delivery, so the replayer's
//! per-message work is a lookup and a write.

use super::raw::Cdr;
use crate::drive::{Delivery, Kind};
use crate::session::msgs::{Header, RosEncode};
use crate::session::qos::{self, Qos};
use crate::session::reader::Topic;
use crate::session::{Payload, SessionFile};
use ballrig_timing::time::SessionTime;
use std::collections::{BTreeMap, HashMap};

/// A topic the replay publishes.
#[derive(Clone, Debug)]
pub struct PlanTopic {
    pub name: String,
    pub ros_type: String,
    pub qos: Qos,
    pub latched: bool,
}

/// A detection as a delivery names it.
type DetKey = (u8, i64, u32, u64);

pub struct Plan {
    pub epoch_ns: i64,
    pub topics: Vec<PlanTopic>,
    /// Published before the clock starts: (topic, message).
    pub latched: Vec<(usize, Cdr)>,
    detections: HashMap<DetKey, (usize, Cdr, Header)>,
    poses: HashMap<(i32, u64), (usize, Cdr)>,
    shots: HashMap<u32, (usize, Cdr)>,
    /// Spec topics the session has that are not published, with why.
    pub skipped: Vec<(String, String)>,
}

fn det_key(camera: u8, stamp: SessionTime, frame: u32, u: f64) -> DetKey {
    (camera, stamp.ns(), frame, u.to_bits())
}

impl Plan {
    /// Reads `file` through; refuses a session whose spec topic was refused
    /// by the reader (its type has no usable definition in the file),
    /// naming it, before anything is published.
    pub fn read(file: &SessionFile, epoch_ns: i64) -> anyhow::Result<Self> {
        let mut reader = file.reader()?;
        let mut names: BTreeMap<String, usize> = BTreeMap::new();
        let mut plan = Plan {
            epoch_ns,
            topics: Vec::new(),
            latched: Vec::new(),
            detections: HashMap::new(),
            poses: HashMap::new(),
            shots: HashMap::new(),
            skipped: Vec::new(),
        };
        for st in reader.channels.values() {
            let kind = Topic::parse(&st.topic);
            let spec = kind.schema();
            match (st.kind, spec) {
                (_, None) => plan
                    .skipped
                    .push((st.topic.clone(), "not a session-format topic".into())),
                (None, Some(_)) => anyhow::bail!(
                    "{}: {}: the topic's type ({}) has no usable definition in the file; nothing was published",
                    file.path().display(),
                    st.topic,
                    if st.schema.is_empty() { "none" } else { &st.schema }
                ),
                (Some(Topic::TruthBall | Topic::TruthBounce | Topic::TruthSpin), _) => plan
                    .skipped
                    .push((st.topic.clone(), "truth is never published".into())),
                (Some(k), Some(ty)) => {
                    let qos = st
                        .offered_qos
                        .as_deref()
                        .and_then(Qos::parse_offered)
                        .unwrap_or_else(|| qos::for_topic(&st.topic));
                    names.insert(st.topic.clone(), plan.topics.len());
                    plan.topics.push(PlanTopic {
                        name: st.topic.clone(),
                        ros_type: ty.into(),
                        qos,
                        latched: matches!(k, Topic::TfStatic | Topic::CameraInfo(_)),
                    });
                }
            }
        }
        while let Some(rec) = reader.next() {
            let Some(&t) = names.get(&rec.topic()) else {
                continue;
            };
            let cdr = |m: &dyn Fn() -> Vec<u8>| Cdr::from_payload(&m());
            match &rec.payload {
                Payload::Detection { camera, det } => {
                    let stamp = SessionTime::of_stamp(det.header.stamp_ns, epoch_ns);
                    plan.detections
                        .entry(det_key(*camera, stamp, det.frame, det.u))
                        .or_insert_with(|| (t, cdr(&|| det.to_cdr()), det.header.clone()));
                }
                Payload::Pose(p) => {
                    let s = SessionTime::of_stamp(p.header.stamp_ns, epoch_ns).secs();
                    plan.poses
                        .entry((p.track_id, s.to_bits()))
                        .or_insert_with(|| (t, cdr(&|| p.to_cdr())));
                }
                Payload::Shot(s) => {
                    plan.shots
                        .entry(s.shot_id)
                        .or_insert_with(|| (t, cdr(&|| s.to_cdr())));
                }
                Payload::CameraInfo { info, .. } => plan.latched.push((t, cdr(&|| info.to_cdr()))),
                Payload::Tf(tf) => plan.latched.push((t, cdr(&|| tf.to_cdr()))),
                Payload::TruthBall(_) | Payload::TruthBounce(_) | Payload::TruthSpin(_) => {}
            }
        }
        Ok(plan)
    }

    /// The topic and message a delivery publishes.
    pub fn message(&self, d: &Delivery) -> Option<(usize, &Cdr)> {
        match d.kind {
            Kind::Detection { .. } => self.detection(d).map(|(t, c, _)| (*t, c)),
            Kind::Pose { sample, .. } => self
                .poses
                .get(&(sample.track, sample.t.to_bits()))
                .map(|(t, c)| (*t, c)),
            Kind::Shot { id, .. } => self.shots.get(&id).map(|(t, c)| (*t, c)),
        }
    }

    /// The header a detection delivery was published with.
    pub fn header(&self, d: &Delivery) -> Option<&Header> {
        self.detection(d).map(|(_, _, h)| h)
    }

    fn detection(&self, d: &Delivery) -> Option<&(usize, Cdr, Header)> {
        match d.kind {
            Kind::Detection {
                camera,
                stamp,
                frame,
                u,
                ..
            } => self.detections.get(&det_key(camera, stamp, frame, u)),
            _ => None,
        }
    }

    /// The detection topics, which a tracker under test must subscribe.
    pub fn detection_topics(&self) -> impl Iterator<Item = usize> + '_ {
        self.topics
            .iter()
            .enumerate()
            .filter(|(_, t)| matches!(Topic::parse(&t.name), Topic::Ball(_)))
            .map(|(i, _)| i)
    }
}
