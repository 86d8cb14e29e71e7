//! Each channel's `offered_qos_profiles`, as rosbag2 writes it, so that
//! `ros2 bag play` republishes a topic the way its publisher offered it: the
//! static transforms and the calibration latched (a tf2 listener or rviz2
//! that joins late still gets them), the camera and pose streams as sensor
//! data, the rest with ROS 2's default profile.
//!
//! The policies are written as integers, rosbag2's YAML up to its metadata
//! version 8: Humble reads only that, and Jazzy reads it for a file without
//! a newer rosbag2 metadata record (ballrig writes none).

/// A QoS profile's policies that matter to a subscriber's compatibility
/// and to late joiners.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Qos {
    pub history: History,
    pub depth: u32,
    pub reliability: Reliability,
    pub durability: Durability,
}

/// rmw's enum values, as rosbag2 stores them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum History {
    KeepLast = 1,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reliability {
    Reliable = 1,
    BestEffort = 2,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Durability {
    TransientLocal = 1,
    Volatile = 2,
}

/// Latched: one message a topic, kept for whoever subscribes later.
pub const LATCHED: Qos = Qos {
    history: History::KeepLast,
    depth: 1,
    reliability: Reliability::Reliable,
    durability: Durability::TransientLocal,
};

/// rclcpp's `SensorDataQoS` (rmw_qos_profile_sensor_data).
pub const SENSOR_DATA: Qos = Qos {
    history: History::KeepLast,
    depth: 5,
    reliability: Reliability::BestEffort,
    durability: Durability::Volatile,
};

/// rclcpp's default profile (rmw_qos_profile_default).
pub const DEFAULT: Qos = Qos {
    history: History::KeepLast,
    depth: 10,
    reliability: Reliability::Reliable,
    durability: Durability::Volatile,
};

/// The profile a topic's publisher offers.
pub fn for_topic(topic: &str) -> Qos {
    let camera = |suffix: &str| {
        topic
            .strip_prefix("/camera_")
            .and_then(|t| t.strip_suffix(suffix))
            .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
    };
    if topic == "/tf_static" || camera("/camera_info") {
        LATCHED
    } else if camera("/ball") || topic == "/pose/keypoints" {
        SENSOR_DATA
    } else {
        DEFAULT
    }
}

/// rmw's infinite duration, as rosbag2 writes deadline, lifespan and the
/// liveliness lease when they are unset.
const INFINITE: &str = "\n    sec: 9223372036\n    nsec: 854775807";

impl Qos {
    /// rosbag2's YAML for a list of one offered profile.
    pub fn yaml(&self) -> String {
        format!(
            "- history: {}\n  depth: {}\n  reliability: {}\n  durability: {}\n  deadline:{INFINITE}\n  lifespan:{INFINITE}\n  liveliness: 1\n  liveliness_lease_duration:{INFINITE}\n  avoid_ros_namespace_conventions: false\n",
            self.history as u8, self.depth, self.reliability as u8, self.durability as u8
        )
    }
}

impl Qos {
    /// "reliable, transient local" and the like: how the rig names a profile.
    pub fn describe(&self) -> String {
        let r = match self.reliability {
            Reliability::Reliable => "reliable",
            Reliability::BestEffort => "best effort",
        };
        let d = match self.durability {
            Durability::TransientLocal => "transient local",
            Durability::Volatile => "volatile",
        };
        format!("{r}, {d}")
    }

    /// The first profile of a channel's `offered_qos_profiles`: rosbag2's
    /// integers (metadata up to version 8) or its names (Jazzy's version
    /// 9). `None` where a policy is missing or one ballrig cannot offer
    /// (keep all, system default): the caller falls back to [`for_topic`].
    pub fn parse_offered(yaml: &str) -> Option<Qos> {
        let mut q = (None, None, None, None);
        for (i, line) in yaml.lines().enumerate() {
            let line = line.trim_end();
            let item = line.starts_with("- ");
            if item && i > 0 && q != (None, None, None, None) {
                break;
            }
            let Some((k, v)) = line.trim_start_matches("- ").trim().split_once(':') else {
                continue;
            };
            let v = v.trim();
            match k.trim() {
                "history" => q.0 = Some(matches!(v, "1" | "keep_last")),
                "depth" => q.1 = v.parse::<u32>().ok(),
                "reliability" => {
                    q.2 = match v {
                        "1" | "reliable" => Some(Reliability::Reliable),
                        "2" | "best_effort" => Some(Reliability::BestEffort),
                        _ => None,
                    }
                }
                "durability" => {
                    q.3 = match v {
                        "1" | "transient_local" => Some(Durability::TransientLocal),
                        "2" | "volatile" => Some(Durability::Volatile),
                        _ => None,
                    }
                }
                _ => {}
            }
        }
        match q {
            (Some(true), Some(depth), Some(reliability), Some(durability)) => Some(Qos {
                history: History::KeepLast,
                depth: depth.max(1),
                reliability,
                durability,
            }),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latched_sensor_and_default_topics() {
        assert_eq!(for_topic("/tf_static"), LATCHED);
        assert_eq!(for_topic("/camera_3/camera_info"), LATCHED);
        assert_eq!(for_topic("/camera_12/ball"), SENSOR_DATA);
        assert_eq!(for_topic("/pose/keypoints"), SENSOR_DATA);
        for t in [
            "/shots",
            "/truth/ball",
            "/estimate/landing",
            "/viz/markers",
            "/camera_x/ball",
        ] {
            assert_eq!(for_topic(t), DEFAULT, "{t}");
        }
        for q in [LATCHED, SENSOR_DATA, DEFAULT] {
            assert_eq!(Qos::parse_offered(&q.yaml()), Some(q));
        }
        let jazzy = "- history: keep_last\n  depth: 1\n  reliability: reliable\n  durability: transient_local\n  deadline:\n    sec: 9223372036\n";
        assert_eq!(Qos::parse_offered(jazzy), Some(LATCHED));
        assert_eq!(
            Qos::parse_offered("- history: 2\n  depth: 0\n  reliability: 1\n  durability: 1\n"),
            None
        );
        assert_eq!(Qos::parse_offered(""), None);
        let y = LATCHED.yaml();
        assert!(
            y.starts_with("- history: 1\n  depth: 1\n  reliability: 1\n  durability: 1\n"),
            "{y}"
        );
    }
}
