//! The factor-graph tracker of the paper, made incremental.
//!
//! It minimises, over the states x_k = (L_k, V_k) of a shot (one per
//! detection) and the spins W_j of its bounce segments,
//!
//!   sum_k rho(|pi_i(L_k) - z_k|^2 / s_px^2)                 projection
//! + sum_k |L_{k+1} - L_k - V_k dt - a dt^2 / 2|^2 / s_L^2    location
//! + sum_k |V_{k+1} - V_k - a(V_k, W_j) dt|^2 / s_V^2         aerodynamic
//! + sum_b |[V_{b+1}, W_{j+1}] - bounce(V_b, W_j)|^2_S        bounce
//! + |W_0 - mu|^2 / s_W^2                                     spin prior
//! + |c - c_0|^2_P                                            court prior
//!
//! with rho a robust kernel and c = (e0, e1, mu) the court's bounce
//! constants, a variable where the graph learns them (`Model::court_sigma`;
//! c_0 and P the ball file's values and sigmas, then the session's last
//! flight's posterior), held otherwise. Modules: `factors` (one file per term),
//! `robust` (kernels), `system` (noise, whitening, assembly), `arrow` (the
//! block-tridiagonal-plus-border solver), `smoother` (fixed-lag window with
//! Schur marginalisation), `fold` (its re-folds), `error` (why a solve failed), `init` (RANSAC start), `batch` (Levenberg-
//! Marquardt over a whole shot), `poses` (the same with the camera poses
//! X_i as variables under priors on their calibration), `tracker` (the
//! [`crate::tracker::Tracker`]).
//!
//! Camera poses are held fixed at their calibration in the online tracker
//! (their priors are tight: a few mm; as variables they would widen the
//! border from 12 to 48); `ballrig calibrate` refines them offline. Per-camera clock offsets (~0.2 ms, i.e. ~0.3 px at 30 m/s) are
//! applied from the session's calibration where known, not estimated online.

pub mod arrow;
pub mod batch;
pub mod dense;
pub mod error;
pub mod factors;
mod fold;
pub mod init;
pub mod poses;
pub mod robust;
pub mod smoother;
pub mod system;
pub mod tracker;

pub use tracker::{FgConfig, FgTracker, TrackRecord};
