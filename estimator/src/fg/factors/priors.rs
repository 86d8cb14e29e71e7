//! Unary priors: on the spin of a segment (r = W - mu, the TCN, label or
//! none prior on W_0; a weak one keeps not-yet-observed segments
//! well-posed) and on a state (r = x - x0, from the track's
//! initialisation).

use crate::physics::Vec3;

pub fn spin(w: &Vec3, mean: &Vec3) -> Vec3 {
    w - mean
}
