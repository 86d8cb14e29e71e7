//! ballrig's estimators: the shared ball physics, cameras, the factor-graph
//! tracker and (as they land) the EKF/AEKF baselines and the TCN spin prior.

pub mod baseline;
pub mod camera;
#[cfg(test)]
mod fd;
pub mod fg;
pub mod physics;
pub mod tcn;
pub mod tracker;
