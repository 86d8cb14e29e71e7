//! The factors of the graph, one per file, each with its formula and a
//! Jacobian check against finite differences. Residuals here are raw;
//! whitening (noise) and reweighting (kernel) happen where factors are
//! assembled ([`super::system`]).

pub mod aerodynamic;
pub mod bounce;
pub mod location;
pub mod priors;
pub mod projection;
