//! Sessions on disk (session-format.md): CDR messages in ROS 2 MCAP.

pub mod alphapose;
pub mod calibration;
pub mod cdr;
mod decode;
pub mod guard;
pub mod msgdef;
pub mod msgs;
pub mod problems;
pub mod qos;
pub mod reader;
pub mod recalibration;
mod scan;
pub mod summary;
pub mod topic;
pub mod viz;
pub mod writer;

pub use problems::{Problem, ProblemKind, Problems};
pub use reader::{Payload, Record, SessionFile, SessionReader, Topic};
pub use writer::SessionWriter;
