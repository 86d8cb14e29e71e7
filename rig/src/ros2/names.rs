//! ROS 2's names on DDS (the rmw convention every ROS 2 DDS layer follows):
//! topic `/a/b` is `rt/a/b`, type `pkg/msg/T` is `pkg::msg::dds_::T_`.

/// The DDS topic of a ROS 2 topic.
pub fn dds_topic(ros: &str) -> String {
    format!("rt/{}", ros.trim_start_matches('/'))
}

/// The DDS type name of a ROS 2 message type (`pkg/msg/Type`), or `None`
/// where the name is not of that form.
pub fn dds_type(ros: &str) -> Option<String> {
    let mut parts = ros.split('/');
    let (pkg, kind, name) = (parts.next()?, parts.next()?, parts.next()?);
    if parts.next().is_some() || pkg.is_empty() || kind.is_empty() || name.is_empty() {
        return None;
    }
    Some(format!("{pkg}::{kind}::dds_::{name}_"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ros_names_become_the_rmw_dds_names() {
        assert_eq!(dds_topic("/camera_1/ball"), "rt/camera_1/ball");
        assert_eq!(dds_topic("/tf_static"), "rt/tf_static");
        assert_eq!(
            dds_type("ballrig_msgs/msg/BallDetection").as_deref(),
            Some("ballrig_msgs::msg::dds_::BallDetection_")
        );
        assert_eq!(
            dds_type("tf2_msgs/msg/TFMessage").as_deref(),
            Some("tf2_msgs::msg::dds_::TFMessage_")
        );
        for bad in ["", "BallDetection", "a/b", "a//c", "a/b/c/d"] {
            assert_eq!(dds_type(bad), None, "{bad:?}");
        }
    }
}
