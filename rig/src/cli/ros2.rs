//! The options of a run on ROS 2 (`replay --dut-ros2`, `serve --ros2`,
//! `play`).

use crate::ros2::Ros2Options;
use std::time::Duration;

#[derive(clap::Args, Debug, Clone)]
pub struct Ros2Args {
    /// ROS_DOMAIN_ID; the environment's ROS_DOMAIN_ID, else 0, by default.
    #[arg(long)]
    pub domain: Option<u16>,
    /// Where the tracker publishes its `ballrig_msgs/LandingAnswer`s.
    #[arg(long, default_value = "/ballrig/prediction")]
    pub prediction_topic: String,
    /// Also publish `/clock` (rosgraph_msgs/Clock, every 10 ms) for nodes
    /// on sim time.
    #[arg(long)]
    pub clock: bool,
    /// Seconds a node has to subscribe to the detections (and publish its
    /// answers) before the run fails, naming the topic.
    #[arg(long, default_value_t = 30.0)]
    pub match_timeout_s: f64,
}

/// The domain asked for, else ROS_DOMAIN_ID, else 0.
pub fn domain(asked: Option<u16>) -> anyhow::Result<u16> {
    match asked {
        Some(d) => Ok(d),
        None => match std::env::var("ROS_DOMAIN_ID") {
            Ok(v) if !v.trim().is_empty() => v
                .trim()
                .parse()
                .map_err(|_| anyhow::anyhow!("ROS_DOMAIN_ID={v:?} is not a domain number")),
            _ => Ok(0),
        },
    }
}

impl Ros2Args {
    pub fn options(&self) -> anyhow::Result<Ros2Options> {
        if !(self.match_timeout_s.is_finite() && self.match_timeout_s > 0.0) {
            anyhow::bail!(
                "--match-timeout-s {}: must be positive",
                self.match_timeout_s
            );
        }
        if !self.prediction_topic.starts_with('/') {
            anyhow::bail!(
                "--prediction-topic {:?}: a ROS 2 topic starts with /",
                self.prediction_topic
            );
        }
        Ok(Ros2Options {
            domain: domain(self.domain)?,
            prediction_topic: self.prediction_topic.clone(),
            clock: self.clock,
            match_timeout: Duration::from_secs_f64(self.match_timeout_s),
            ..Ros2Options::default()
        })
    }
}
