//! The TCN spin prior: pose windows from AlphaPose keypoints, and the
//! network that turns one into a prior on the spin just after the hit.

#[cfg(feature = "tcn")]
pub mod model;
pub mod window;

#[cfg(feature = "tcn")]
pub use model::{SpinTcn, TcnError};
pub use window::{Layout, PoseHistory, PoseSample, Window, WindowError};
