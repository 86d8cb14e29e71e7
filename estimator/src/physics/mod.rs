//! The ball physics, in one place: the estimator's model (drag, Magnus lift,
//! gravity, the paper's spin-coupled bounce and the friction-limited one,
//! `slip.rs`), its analytic Jacobians, the
//! flight between two instants (`flight.rs`: RK4, the court crossing, the
//! bounce models), the landing prediction, and — beside them — the
//! simulator's richer truth model.
//!
//! The factor graph, the EKF/AEKF baselines and the simulator all call these
//! functions, so a change to the model is a change everywhere at once.

mod aero;
mod bounce;
mod flight;
mod params;
mod predict;
mod slip;
pub mod truth;

pub use aero::{
    acceleration, acceleration_coefficient_jacobian, acceleration_jacobians, acceleration_with,
    AeroJacobians, Mat3x2,
};
pub use bounce::{bounce, bounce_jacobians, grip_jacobians, BounceJacobians};
pub use flight::{crosses_court, rk4_step, time_to_contact, BounceModel};
pub use params::{BallParams, Bounce};
pub use predict::{predict_landings, predict_path, Landing, LandingPrediction, PredictOptions};
pub use slip::{SlipBounce, SLIP_SMOOTH};

/// Three-vector in the world frame (m, m/s, rad/s).
pub type Vec3 = nalgebra::Vector3<f64>;
/// 3x3 block (Jacobians).
pub type Mat3 = nalgebra::Matrix3<f64>;

/// The cross-product matrix: `skew(a) * b == a.cross(&b)`.
pub fn skew(a: &Vec3) -> Mat3 {
    Mat3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// Ball state at one instant: position of the centre, velocity, spin.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BallState {
    pub p: Vec3,
    pub v: Vec3,
    pub w: Vec3,
}

/// rev/s to rad/s.
pub const HZ: f64 = std::f64::consts::TAU;
