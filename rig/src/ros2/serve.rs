//! `ballrig serve --ros2`: the rig's tracker as a ROS 2 node. It subscribes
//! to the cameras' detections, the shot events and the pose frames, feeds
//! each to the field service exactly as a datagram would be (so over ROS 2
//! it states what it states over UDP), and publishes a `LandingAnswer`
//! after each detection it used, its header the detection's.

use super::answer::LandingAnswer;
use super::node::Node;
use super::raw::Cdr;
use crate::datagram::{encode_no_track, encode_prediction, Datagram, Payload, Prediction};
use crate::drive::Event;
use crate::serve::Service;
use crate::session::calibration::camera_index;
use crate::session::cdr::CdrError;
use crate::session::msgs::{
    BallDetection, Header, PoseKeypoints, RosEncode, RosMessage, ShotEvent,
};
use crate::session::qos::{self, Durability, History, Qos, Reliability};
use ballrig_estimator::tcn::{Layout, PoseSample};
use ballrig_timing::time::SessionTime;
use rustdds::mio::{Events, Poll, PollOpt, Ready, Token};
use std::collections::{BTreeMap, HashMap};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// What the node reads: best effort (it matches any writer), deep enough
/// for a burst of six cameras while a solve runs.
const INPUT: Qos = Qos {
    history: History::KeepLast,
    depth: 256,
    reliability: Reliability::BestEffort,
    durability: Durability::Volatile,
};

/// The answers: reliable, as ROS 2's default profile, deeper.
const OUTPUT: Qos = Qos {
    depth: 1000,
    ..qos::DEFAULT
};

enum Input {
    Ball(u8),
    Shots,
    Pose,
}

/// What the node counted beside the service's counters.
#[derive(Debug, Default, serde::Serialize)]
pub struct NodeCounts {
    pub samples: u64,
    /// Samples that did not decode, by kind.
    pub malformed: BTreeMap<String, u64>,
    pub answers: u64,
    pub answer_errors: u64,
    /// Samples fed after one written later (on another topic, read in an
    /// earlier wakeup): the tracker saw them out of order, as a late
    /// network delivers them, so its estimates may differ from a replay's.
    pub out_of_order: u64,
}

/// A sample's decoding failure by kind, for the counts (`cdr_truncated`, ...).
pub(crate) fn kind(e: &CdrError) -> &'static str {
    match e {
        CdrError::NoHeader(_) | CdrError::Truncated { .. } => "cdr_truncated",
        CdrError::Encapsulation(..) => "cdr_encapsulation",
        CdrError::BadString { .. } | CdrError::BadLength { .. } => "cdr_bad_field",
        CdrError::Invalid { .. } => "cdr_invalid_value",
    }
}

/// Serves until `stop`; `on_event` sees the driver's events.
pub fn run(
    node: &Node,
    service: &mut Service,
    cameras: &[u8],
    prediction_topic: &str,
    reorder_window: Duration,
    stop: &AtomicBool,
    mut on_event: impl FnMut(&Event),
) -> anyhow::Result<NodeCounts> {
    let mut inputs = Vec::new();
    for &c in cameras {
        let t = format!("/camera_{c}/ball");
        inputs.push((Input::Ball(c), node.reader(&t, BallDetection::TYPE, INPUT)?));
    }
    inputs.push((Input::Shots, node.reader("/shots", ShotEvent::TYPE, INPUT)?));
    inputs.push((
        Input::Pose,
        node.reader("/pose/keypoints", PoseKeypoints::TYPE, INPUT)?,
    ));
    let out = node.writer(prediction_topic, LandingAnswer::TYPE, OUTPUT)?;
    let poll = Poll::new()?;
    for (i, (_, r)) in inputs.iter().enumerate() {
        poll.register(r, Token(i), Ready::readable(), PollOpt::edge())?;
    }
    let mut events = Events::with_capacity(64);
    let mut counts = NodeCounts::default();
    // The header of each detection fed and not yet answered, by the
    // sequence number the node gave it.
    let mut headers: HashMap<u64, Header> = HashMap::with_capacity(64);
    let mut seq = 0u64;
    let mut fed = Vec::with_capacity(8);
    // What one wakeup found on all the inputs, put back in the order it
    // was written (the writers' source timestamps): drained reader by
    // reader, six cameras' detections would be fed out of order.
    let mut batch: Vec<(Option<rustdds::Timestamp>, usize, Cdr)> = Vec::with_capacity(256);
    // What the reorder window still holds, in write order.
    let mut held: Vec<(Option<rustdds::Timestamp>, usize, Cdr)> = Vec::with_capacity(256);
    let window = rustdds::Duration::from_std(reorder_window);
    let mut newest: Option<rustdds::Timestamp> = None;
    while !stop.load(Ordering::Relaxed) {
        // A short timeout: a wakeup can come before its sample is readable
        // (seen here: without it, answers waited for the next sample, 32 ms
        // at the median); a signal interrupts the poll.
        let _ = poll.poll(&mut events, Some(Duration::from_millis(1)));
        batch.clear();
        for (i, (_, reader)) in inputs.iter_mut().enumerate() {
            loop {
                match reader.take_next_sample() {
                    Ok(Some(s)) => {
                        let at = s.sample_info().source_timestamp();
                        batch.push((at, i, s.into_value()));
                    }
                    Ok(None) => break,
                    Err(_) => *counts.malformed.entry("dds_read".into()).or_default() += 1,
                }
            }
        }
        held.append(&mut batch);
        held.sort_by_key(|b| b.0);
        // Due: written at least the window ago (a sample without a source
        // timestamp at once).
        let due_before = rustdds::Timestamp::now() - window;
        let due = held.partition_point(|b| b.0.is_none_or(|t| t <= due_before));
        batch.extend(held.drain(..due));
        for (at, i, sample) in batch.drain(..) {
            counts.samples += 1;
            if at < newest {
                counts.out_of_order += 1;
            }
            newest = newest.max(at);
            let payload = match decode(&inputs[i].0, &sample) {
                Ok(p) => p,
                Err(k) => {
                    *counts.malformed.entry(k.into()).or_default() += 1;
                    continue;
                }
            };
            let Some((payload, header)) = payload else {
                continue;
            };
            seq += 1;
            if let Some(h) = header {
                headers.insert(seq, h);
            }
            let bytes = Datagram {
                seq,
                wire_ns: 0,
                copy: 0,
                payload,
            }
            .encode();
            fed.clear();
            service.handle(&bytes, None, &mut |e| {
                if let Some(p) = e.fed() {
                    fed.push((p.delivery.seq, p.estimate));
                }
                on_event(&e);
            });
            let epoch = service.epoch_ns().unwrap_or(0);
            for &(s, est) in &fed {
                let Some(h) = headers.remove(&s) else {
                    continue;
                };
                let b = match &est {
                    Some(e) => encode_prediction(s, e).to_vec(),
                    None => encode_no_track(s).to_vec(),
                };
                let p = Prediction::decode(&b).expect("the rig's own encoding");
                let a = LandingAnswer::from_prediction(&p, h, epoch);
                match out.dds.write(
                    Cdr::from_payload(&a.to_cdr()),
                    Some(rustdds::Timestamp::now()),
                ) {
                    Ok(()) => counts.answers += 1,
                    Err(_) => counts.answer_errors += 1,
                }
            }
            // Deferred work, once the answer is out.
            service.driver.idle();
        }
    }
    Ok(counts)
}

/// A sample as the field service's datagram payload, with the header an
/// answer names; `Ok(None)` for what is not fed (a pose of no layout).
#[allow(clippy::type_complexity)]
fn decode(input: &Input, s: &Cdr) -> Result<Option<(Payload, Option<Header>)>, &'static str> {
    let bytes = s.payload();
    Ok(match input {
        Input::Ball(camera) => {
            let d = BallDetection::from_cdr(&bytes).map_err(|e| kind(&e))?;
            Some((
                Payload::Detection {
                    camera: *camera,
                    stamp_ns: d.header.stamp_ns,
                    frame: d.frame,
                    u: d.u,
                    v: d.v,
                    radius: d.radius,
                    confidence: d.confidence,
                },
                Some(d.header),
            ))
        }
        Input::Shots => {
            let e = ShotEvent::from_cdr(&bytes).map_err(|e| kind(&e))?;
            Some((
                Payload::Shot {
                    id: e.shot_id,
                    contact_ns: e.header.stamp_ns,
                },
                None,
            ))
        }
        Input::Pose => {
            let p = PoseKeypoints::from_cdr(&bytes).map_err(|e| kind(&e))?;
            let Some(layout) = Layout::parse(&p.layout) else {
                return Ok(None);
            };
            let t = SessionTime(0).secs();
            let Some(sample) =
                PoseSample::from_keypoints(t, p.track_id, layout, &p.x, &p.y, &p.score)
            else {
                return Ok(None);
            };
            let camera = camera_index(&p.header.frame_id).unwrap_or(255);
            Some((
                Payload::Pose {
                    camera,
                    stamp_ns: p.header.stamp_ns,
                    track: sample.track,
                    kp: sample.kp,
                },
                None,
            ))
        }
    })
}
