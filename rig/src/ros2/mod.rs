//! ROS 2 over DDS, without a ROS install: the session's topics published
//! with ROS 2's names and types, and the answers of a tracker under test
//! that is a ROS 2 node (docs/protocol.md, "ROS 2"). RustDDS is the DDS;
//! the messages are the session's own CDR, passed through as bytes.

pub mod answer;
pub mod names;
pub mod node;
pub mod plan;
pub mod raw;
pub mod serve;

pub use answer::LandingAnswer;
pub use node::{Node, Ros2Options};
pub use plan::Plan;
