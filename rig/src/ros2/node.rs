//! The rig's DDS participant: writers for the session's topics, a reader
//! for the tracker's answers, and the waits for a node to match them.

use super::names::{dds_topic, dds_type};
use super::raw::{Cdr, Raw};
use crate::session::qos::{Durability, Qos, Reliability};
use rustdds::no_key::{DataReader, DataWriter};
use rustdds::policy;
use rustdds::{
    DomainParticipant, DomainParticipantBuilder, QosPolicies, QosPolicyBuilder, TopicKind,
};
use std::time::{Duration, Instant};

/// How the rig joins ROS 2.
#[derive(Clone, Debug)]
pub struct Ros2Options {
    /// ROS_DOMAIN_ID.
    pub domain: u16,
    /// Where the tracker under test publishes its `LandingAnswer`s.
    pub prediction_topic: String,
    /// Publish `/clock` (rosgraph_msgs/Clock) for nodes on sim time.
    pub clock: bool,
    /// How long a node has to match the rig's topics before the run fails.
    pub match_timeout: Duration,
    /// After every topic matched: how long the rig waits before the clock
    /// starts, for the node's side of discovery to match the rig's writers
    /// too (matching is not a handshake: a writer can see its reader before
    /// the reader sees it, and a volatile sample sent then is lost).
    pub settle: Duration,
}

impl Default for Ros2Options {
    fn default() -> Self {
        Self {
            domain: 0,
            prediction_topic: "/ballrig/prediction".into(),
            clock: false,
            match_timeout: Duration::from_secs(30),
            settle: Duration::from_millis(300),
        }
    }
}

/// A node that did not match the rig's topics in time: the run ran and
/// found a failure (exit 1), as a tracker that stated nothing.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct Unmatched(pub String);

/// A session topic's writer.
pub struct Writer {
    pub topic: String,
    pub qos: Qos,
    pub dds: DataWriter<Cdr, Raw>,
}

pub struct Node {
    participant: DomainParticipant,
    publisher: rustdds::Publisher,
    subscriber: rustdds::Subscriber,
}

/// rmw's mapping of a ROS 2 profile to DDS policies.
pub fn dds_qos(q: &Qos) -> QosPolicies {
    QosPolicyBuilder::new()
        .history(policy::History::KeepLast {
            depth: q.depth as i32,
        })
        .reliability(match q.reliability {
            Reliability::Reliable => policy::Reliability::Reliable {
                max_blocking_time: rustdds::Duration::from_millis(100),
            },
            Reliability::BestEffort => policy::Reliability::BestEffort,
        })
        .durability(match q.durability {
            Durability::TransientLocal => policy::Durability::TransientLocal,
            Durability::Volatile => policy::Durability::Volatile,
        })
        .build()
}

impl Node {
    pub fn new(domain: u16) -> anyhow::Result<Self> {
        let participant = DomainParticipantBuilder::new(domain)
            .build()
            .map_err(|e| anyhow::anyhow!("ROS 2 domain {domain}: DDS participant: {e:?}"))?;
        let none = QosPolicies::qos_none();
        let publisher = participant
            .create_publisher(&none)
            .map_err(|e| anyhow::anyhow!("DDS publisher: {e:?}"))?;
        let subscriber = participant
            .create_subscriber(&none)
            .map_err(|e| anyhow::anyhow!("DDS subscriber: {e:?}"))?;
        Ok(Self {
            participant,
            publisher,
            subscriber,
        })
    }

    fn topic(
        &self,
        ros_topic: &str,
        ros_type: &str,
        qos: &QosPolicies,
    ) -> anyhow::Result<rustdds::Topic> {
        let ty = dds_type(ros_type)
            .ok_or_else(|| anyhow::anyhow!("{ros_topic}: type {ros_type:?} is not pkg/msg/Type"))?;
        self.participant
            .create_topic(dds_topic(ros_topic), ty, qos, TopicKind::NoKey)
            .map_err(|e| anyhow::anyhow!("{ros_topic}: DDS topic: {e:?}"))
    }

    /// A writer on `ros_topic` offering `qos`.
    pub fn writer(&self, ros_topic: &str, ros_type: &str, qos: Qos) -> anyhow::Result<Writer> {
        let q = dds_qos(&qos);
        let t = self.topic(ros_topic, ros_type, &q)?;
        let dds = self
            .publisher
            .create_datawriter_no_key::<Cdr, Raw>(&t, Some(q))
            .map_err(|e| anyhow::anyhow!("{ros_topic}: DDS writer: {e:?}"))?;
        Ok(Writer {
            topic: ros_topic.into(),
            qos,
            dds,
        })
    }

    /// A reader on `ros_topic` requesting `qos`.
    pub fn reader(
        &self,
        ros_topic: &str,
        ros_type: &str,
        qos: Qos,
    ) -> anyhow::Result<DataReader<Cdr, Raw>> {
        let q = dds_qos(&qos);
        let t = self.topic(ros_topic, ros_type, &q)?;
        self.subscriber
            .create_datareader_no_key::<Cdr, Raw>(&t, Some(q))
            .map_err(|e| anyhow::anyhow!("{ros_topic}: DDS reader: {e:?}"))
    }

    /// Whether a writer other than the rig's publishes on `ros_topic` a
    /// QoS the answers' reader (requesting `requested`) accepts.
    pub fn has_publisher(&self, ros_topic: &str, requested: &Qos) -> bool {
        let name = dds_topic(ros_topic);
        let req = dds_qos(requested);
        self.participant.discovered_writers().iter().any(|w| {
            w.publication_topic_data.topic_name == name
                && w.publication_topic_data
                    .qos()
                    .compliance_failure_wrt(&req)
                    .is_none()
        })
    }

    /// The node's readers on `w`'s topic: whether one matches the rig's
    /// offer, and otherwise the first policy that failed, by name.
    fn matched(&self, w: &Writer) -> Result<(), Option<String>> {
        let name = dds_topic(&w.topic);
        let offered = dds_qos(&w.qos);
        let mut why = None;
        for r in self.participant.discovered_readers() {
            let t = &r.subscription_topic_data;
            if t.topic_name() != &name {
                continue;
            }
            match offered.compliance_failure_wrt(&t.qos()) {
                None => return Ok(()),
                Some(p) => why = Some(format!("{p:?}")),
            }
        }
        Err(why)
    }

    /// Waits until each writer has a matched reader and the answer topic a
    /// publisher, or fails naming what did not match and how long it waited.
    pub fn wait_matched(
        &self,
        writers: &[&Writer],
        answers: Option<(&str, &Qos)>,
        timeout: Duration,
    ) -> anyhow::Result<Duration> {
        let began = Instant::now();
        loop {
            let unmatched: Vec<(&&Writer, Option<String>)> = writers
                .iter()
                .filter_map(|w| self.matched(w).err().map(|why| (w, why)))
                .collect();
            let answering = answers.is_none_or(|(t, q)| self.has_publisher(t, q));
            if unmatched.is_empty() && answering {
                return Ok(began.elapsed());
            }
            if began.elapsed() >= timeout {
                let waited = began.elapsed().as_secs_f64();
                if let Some((w, Some(why))) = unmatched.iter().find(|(_, why)| why.is_some()) {
                    return Err(Unmatched(format!(
                        "{}: a node subscribes but requests a QoS the session's topic does not offer ({why}: the rig offers {}, depth {}); waited {waited:.1} s",
                        w.topic,
                        w.qos.describe(),
                        w.qos.depth
                    ))
                    .into());
                }
                if let Some((w, _)) = unmatched.first() {
                    return Err(Unmatched(format!(
                        "{}: no ROS 2 node subscribed in {waited:.1} s (domain {}; {} of {} session topics unmatched)",
                        w.topic,
                        self.participant.domain_id(),
                        unmatched.len(),
                        writers.len()
                    ))
                    .into());
                }
                let answers = answers.map_or("", |a| a.0);
                return Err(Unmatched(format!(
                    "{answers}: no ROS 2 node published the answers in {waited:.1} s (domain {}; --prediction-topic names another)",
                    self.participant.domain_id()
                ))
                .into());
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}
