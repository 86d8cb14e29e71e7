//! Physical constants of the ball and the air, after the paper's values.

use super::SlipBounce;

/// Which bounce the estimator's model applies (the factor graph's bounce
/// factor, its landing prediction and the AEKF alike).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Bounce {
    /// The paper's: the ball grips and leaves rolling (`bounce.rs`).
    Grip,
    /// Friction-limited: grips or slides (`slip.rs`).
    Slip(SlipBounce),
}

/// Constants of the estimator's model. All are configurable; the defaults are
/// the paper's (C_D 0.55, m 57.5 g, R 33.5 mm, R_1 30 mm, rho 1.21 kg/m^3).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BallParams {
    /// Drag coefficient C_D.
    pub c_d: f64,
    /// Scale of the Magnus lift's C_L(S) (1: Stepanek's curve as it is).
    pub lift_scale: f64,
    /// Mass, kg.
    pub mass: f64,
    /// Outer radius R, m.
    pub radius: f64,
    /// Inner radius R_1 of the shell, m (sets the grip constant k).
    pub inner_radius: f64,
    /// Air density, kg/m^3.
    pub rho: f64,
    /// Vertical coefficient of restitution e_z of the bounce.
    pub e_z: f64,
    /// Gravity, m/s^2 (positive; acts along -z).
    pub gravity: f64,
    /// Height of the court surface in the world frame, m.
    pub ground_z: f64,
    /// The bounce at the court.
    pub bounce: Bounce,
}

impl Default for BallParams {
    fn default() -> Self {
        Self {
            c_d: 0.55,
            lift_scale: 1.0,
            mass: 0.0575,
            radius: 0.0335,
            inner_radius: 0.030,
            rho: 1.21,
            e_z: 0.79,
            gravity: 9.81,
            ground_z: 0.0,
            bounce: Bounce::Grip,
        }
    }
}

impl BallParams {
    /// Cross-section area pi R^2.
    pub fn area(&self) -> f64 {
        std::f64::consts::PI * self.radius * self.radius
    }

    /// 1/2 rho A / m: the common factor of drag and lift accelerations.
    pub fn aero_factor(&self) -> f64 {
        0.5 * self.rho * self.area() / self.mass
    }

    /// The grip constant k = 1.5 R^2 / R_1^2 of the paper's bounce.
    pub fn grip_k(&self) -> f64 {
        1.5 * self.radius * self.radius / (self.inner_radius * self.inner_radius)
    }

    /// The court's constants (e_0, e_1, mu) of a friction-limited bounce;
    /// None for the grip bounce.
    pub fn court(&self) -> Option<super::Vec3> {
        match self.bounce {
            Bounce::Grip => None,
            Bounce::Slip(s) => Some(s.constants()),
        }
    }

    /// These constants with the court's (e_0, e_1, mu) replaced by `c`
    /// (the grip bounce has none: unchanged).
    pub fn with_court(&self, c: &super::Vec3) -> Self {
        match self.bounce {
            Bounce::Grip => *self,
            Bounce::Slip(s) => Self {
                bounce: Bounce::Slip(s.with_constants(c)),
                ..*self
            },
        }
    }

    /// Height of the ball centre at contact with the court.
    pub fn contact_z(&self) -> f64 {
        self.ground_z + self.radius
    }
}
