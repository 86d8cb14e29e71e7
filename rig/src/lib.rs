//! ballrig: sessions, the simulator, replay, scoring, gates and reports.
//!
//! The layers, each using only those above it:
//!
//! 1. **Data**: `session` (MCAP, CDR, the streaming reader and writer),
//!    `datagram` (the wire format), `truth` (a session's shots, labels and
//!    bounces), `observed` (bounces from the detections alone, for
//!    recordings without truth), `import` (other tools' recordings into
//!    sessions), `ball` (ball files: the model's ball and court constants),
//!    `sim` (sessions made up), `udp` (a socket's receive buffer and
//!    kernel drops).
//! 2. **Driver**: `drive` takes deliveries (detections, shot events, pose
//!    frames) in arrival order, feeds the tracker and emits one event
//!    stream.
//! 3. **Consumers of the stream**: `scoring` (landing error by stage, spin
//!    prior error), `tally` (what became of the detections), `results` (the
//!    results file they fill), `paired` (two releases' results compared shot
//!    by shot).
//! 4. **Runners**: `replay` (a prepared session, its schedule and injected
//!    network, fast or in real time, the estimates MCAP and the trace) and
//!    `serve` (the field service on datagrams; the replay's udp transport
//!    runs it), `ros2` (ROS 2 on DDS: the publishing plan, the answer,
//!    `serve --ros2`).
//! 5. **Commands**: `calibrate`, `fit_ball`, `label`, `gate`, `corpus`, `report`
//!    and `cli`.

pub mod ball;
pub mod calibrate;
pub mod cli;
pub mod corpus;
pub mod datagram;
pub mod drive;
pub mod fit_ball;
pub mod gate;
pub mod import;
pub mod label;
pub mod observed;
pub mod paired;
pub mod replay;
pub mod report;
pub mod results;
pub mod ros2;
pub mod scoring;
pub mod serve;
pub mod session;
pub mod sim;
pub mod tally;
pub mod truth;
pub mod udp;
