//! The hitter's body, as AlphaPose's `halpe26` keypoints would see it.
//!
//! A rigid standing skeleton (scaled to the player's height) whose torso
//! turns with the swing, and a right arm whose wrist travels an arc around
//! the shoulder: backswing to -150 deg, forward swing accelerating to the
//! contact (angle 0) with the swing's wrist speed, follow-through to +120 deg.
//! The arc climbs with the path angle (low-to-high = topspin), and the elbow
//! swings about the shoulder-wrist line with the pronation, so all three
//! swing parameters show in shoulder, elbow and wrist.

use super::shots::Swing;
use ballrig_estimator::physics::Vec3;

/// Number of keypoints in `halpe26`.
pub const HALPE26: usize = 26;

/// Rest positions relative to the hip centre, body frame (x forward, y
/// left, z up), for a 1.80 m person.
const REST: [[f64; 3]; HALPE26] = [
    [0.08, 0.0, 0.72],     // 0 nose
    [0.07, 0.03, 0.75],    // 1 left eye
    [0.07, -0.03, 0.75],   // 2 right eye
    [0.0, 0.07, 0.73],     // 3 left ear
    [0.0, -0.07, 0.73],    // 4 right ear
    [0.0, 0.19, 0.50],     // 5 left shoulder
    [0.0, -0.19, 0.50],    // 6 right shoulder
    [0.05, 0.25, 0.22],    // 7 left elbow
    [0.15, -0.25, 0.22],   // 8 right elbow (replaced by the swing)
    [0.20, 0.22, 0.05],    // 9 left wrist
    [0.35, -0.20, 0.05],   // 10 right wrist (replaced by the swing)
    [0.0, 0.10, 0.0],      // 11 left hip
    [0.0, -0.10, 0.0],     // 12 right hip
    [0.05, 0.11, -0.45],   // 13 left knee
    [0.05, -0.11, -0.45],  // 14 right knee
    [0.0, 0.12, -0.88],    // 15 left ankle
    [0.0, -0.12, -0.88],   // 16 right ankle
    [0.02, 0.0, 0.85],     // 17 head
    [0.0, 0.0, 0.55],      // 18 neck
    [0.0, 0.0, 0.0],       // 19 hip
    [0.15, 0.13, -0.93],   // 20 left big toe
    [0.15, -0.13, -0.93],  // 21 right big toe
    [0.13, 0.17, -0.93],   // 22 left small toe
    [0.13, -0.17, -0.93],  // 23 right small toe
    [-0.05, 0.12, -0.93],  // 24 left heel
    [-0.05, -0.12, -0.93], // 25 right heel
];

const ARM: f64 = 0.62;
const BACK: f64 = -150.0;
const FOLLOW: f64 = 120.0;

/// Wrist arc angle (rad) at time `dt` = t - contact, and the forward-swing
/// duration, from the swing's wrist speed.
fn arc_angle(swing: &Swing, dt: f64) -> f64 {
    let back = BACK.to_radians();
    // beta = back (1 - tau^2)... reaches 0 at tau = 1 with speed 2|back|/D.
    let d = 2.0 * back.abs() * ARM / swing.wrist_speed.max(3.0);
    let prep = 0.9; // backswing takes this long before the forward swing
    if dt < -(d + prep + 0.4) {
        (-30f64).to_radians() // ready position
    } else if dt < -(d + prep) {
        let s = (dt + d + prep + 0.4) / 0.4;
        (-30f64).to_radians() * (1.0 - s) + back * s * 0.3
    } else if dt < -d {
        let s = (dt + d + prep) / prep;
        back * (0.3 + 0.7 * (s * (2.0 - s)))
    } else if dt <= 0.0 {
        let tau = (dt + d) / d;
        back * (1.0 - tau * tau)
    } else {
        // Decelerate from the contact speed to rest at FOLLOW.
        let w0 = 2.0 * back.abs() / d;
        let follow = FOLLOW.to_radians();
        let t_stop = 2.0 * follow / w0;
        let t = dt.min(t_stop);
        w0 * t - 0.5 * (w0 / t_stop) * t * t
    }
}

/// World positions of the 26 keypoints at `dt` from contact, for a hitter
/// at `hip_ground` (on the ground) facing +x, `height` tall.
pub fn hitter_keypoints(swing: &Swing, hip_ground: &Vec3, height: f64, dt: f64) -> [Vec3; HALPE26] {
    let scale = height / 1.80;
    let beta = arc_angle(swing, dt);
    // The torso turns with the arm, a third as far.
    let yaw = beta / 3.0;
    let (sy, cy) = yaw.sin_cos();
    let hip = hip_ground + Vec3::new(0.0, 0.0, 0.95 * scale);
    let world = |b: [f64; 3]| {
        let (x, y, z) = (b[0] * scale, b[1] * scale, b[2] * scale);
        hip + Vec3::new(cy * x - sy * y, sy * x + cy * y, z)
    };
    let mut out = [Vec3::zeros(); HALPE26];
    for (i, b) in REST.iter().enumerate() {
        out[i] = world(*b);
    }
    let shoulder = out[6];
    // Arc in the body frame: angle 0 points forward-right; climbs with path.
    let theta = swing.path_deg.to_radians();
    // A circle about the shoulder: back and to the right (-y) in the
    // backswing, forward at contact, across the body in the follow-through.
    let dir = Vec3::new(beta.cos(), beta.sin(), 0.0);
    let h = Vec3::new(cy * dir.x - sy * dir.y, sy * dir.x + cy * dir.y, 0.0);
    let climb = (theta.tan() * beta).clamp(-1.2, 1.2) * 0.5;
    let reach = ARM * scale;
    let wrist = shoulder + reach * (h * (1.0 - 0.25 * climb.abs()) + Vec3::z() * (climb - 0.35));
    // Elbow: bent outward from the shoulder-wrist midpoint, rotated about
    // that line by the pronation.
    let axis = (wrist - shoulder).normalize();
    let out_dir = axis.cross(&Vec3::z()).normalize();
    let up = out_dir.cross(&axis);
    let p = swing.pronation_deg.to_radians() * 2.0;
    let bend = 0.12 * scale * (out_dir * p.cos() + up * p.sin());
    out[8] = 0.5 * (shoulder + wrist) + bend;
    out[10] = wrist;
    out
}

/// A bystander (the ball feeder at the back): standing, slight sway.
pub fn bystander_keypoints(at: &Vec3, t: f64) -> [Vec3; HALPE26] {
    let sway = 0.03 * (t * 1.3).sin();
    let hip = at + Vec3::new(0.0, sway, 0.95);
    let mut out = [Vec3::zeros(); HALPE26];
    for (i, b) in REST.iter().enumerate() {
        out[i] = hip + Vec3::new(b[0], b[1], b[2]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrist_moves_at_the_swing_speed_at_contact_and_rises_with_topspin() {
        let swing = Swing {
            path_deg: 30.0,
            wrist_speed: 22.0,
            pronation_deg: 0.0,
        };
        let at = Vec3::new(-12.0, 0.0, 0.0);
        let h = 1e-4;
        let a = hitter_keypoints(&swing, &at, 1.8, -h)[10];
        let b = hitter_keypoints(&swing, &at, 1.8, h)[10];
        let speed = (b - a).norm() / (2.0 * h);
        // The torso turn adds to the arm's own speed.
        assert!(speed > 15.0 && speed < 45.0, "{speed}");
        assert!(b.z > a.z, "low-to-high");
        let flat = Swing {
            path_deg: -20.0,
            ..swing
        };
        let a = hitter_keypoints(&flat, &at, 1.8, -h)[10];
        let b = hitter_keypoints(&flat, &at, 1.8, h)[10];
        assert!(b.z < a.z, "high-to-low for a slice");
    }
}
