//! The simulated rig: six cameras on the back walls, 5.5 m up, three per
//! side, 1440x1080 sensors; and a telephoto pose camera facing the hitter.
//!
//! Each camera has a true pose (what the simulator projects through) and a
//! recorded calibration that differs from it by a few mm and hundredths of a
//! degree, as a careful calibration would.

use ballrig_estimator::camera::{Camera, Distortion, Intrinsics};
use ballrig_estimator::physics::Vec3;
use nalgebra::UnitQuaternion;
use rand::Rng;
use rand_distr::{Distribution, Normal};

/// Court geometry (ITF), metres; origin at the centre of the net line.
pub const HALF_LENGTH: f64 = 11.885;
pub const HALF_WIDTH_DOUBLES: f64 = 5.485;
pub const NET_HEIGHT_CENTRE: f64 = 0.914;
pub const NET_HEIGHT_POST: f64 = 1.07;
pub const NET_HALF_SPAN: f64 = 6.4;
/// Back walls, where the cameras hang.
pub const WALL_X: f64 = 18.0;
pub const CAMERA_Z: f64 = 5.5;

/// Id of the pose camera (no ball detections).
pub const POSE_CAMERA: u8 = 6;

/// A camera as it is and as it was calibrated.
#[derive(Clone, Copy, Debug)]
pub struct SimCamera {
    pub truth: Camera,
    pub recorded: Camera,
}

pub struct RigOptions {
    pub cameras: usize,
    pub distortion: bool,
    /// Std of the recorded centre's error per axis, m.
    pub calib_pos_sigma: f64,
    /// Std of the recorded rotation's error per axis, rad.
    pub calib_rot_sigma: f64,
}

impl Default for RigOptions {
    fn default() -> Self {
        Self {
            cameras: 6,
            distortion: true,
            calib_pos_sigma: 0.003,
            calib_rot_sigma: 0.02f64.to_radians(),
        }
    }
}

fn intrinsics(f: f64, distortion: Distortion) -> Intrinsics {
    Intrinsics {
        width: 1440,
        height: 1080,
        fx: f,
        fy: f,
        cx: 719.5,
        cy: 539.5,
        distortion,
    }
}

fn perturb(cam: &Camera, opts: &RigOptions, rng: &mut impl Rng) -> Camera {
    let np = Normal::new(0.0, opts.calib_pos_sigma).unwrap();
    let nr = Normal::new(0.0, opts.calib_rot_sigma).unwrap();
    let dc = Vec3::new(np.sample(rng), np.sample(rng), np.sample(rng));
    let dr =
        UnitQuaternion::from_scaled_axis(Vec3::new(nr.sample(rng), nr.sample(rng), nr.sample(rng)));
    Camera {
        center: cam.center + dc,
        rotation: dr * cam.rotation,
        ..*cam
    }
}

/// The ball cameras, numbered 0..n: 0-2 on the wall behind the hitter
/// (x = -18), 3-5 behind the robot (x = +18), each trio at y = -4, 0, 4.
pub fn ball_cameras(opts: &RigOptions, rng: &mut impl Rng) -> Vec<SimCamera> {
    let mut out = Vec::new();
    for i in 0..opts.cameras {
        let side = if (i / 3) % 2 == 0 { -1.0 } else { 1.0 };
        let y = [-4.0, 0.0, 4.0][i % 3] + 1.5 * (i / 6) as f64;
        let center = Vec3::new(side * WALL_X, y, CAMERA_Z);
        // Aim past the net so the far baseline and the near one both fit.
        let target = Vec3::new(side * 1.0, 0.55 * y, 0.3);
        let f = if i % 3 == 1 { 1000.0 } else { 1100.0 } + rng.random_range(-40.0..40.0);
        let d = if opts.distortion {
            Distortion::PlumbBob([
                rng.random_range(-0.14..-0.06),
                rng.random_range(0.02..0.08),
                rng.random_range(-5e-4..5e-4),
                rng.random_range(-5e-4..5e-4),
                0.0,
            ])
        } else {
            Distortion::None
        };
        let truth = Camera::looking_at(i as u8, intrinsics(f, d), center, target);
        let recorded = perturb(&truth, opts, rng);
        out.push(SimCamera { truth, recorded });
    }
    out
}

/// The pose camera: behind the robot, low, long lens on the hitter.
pub fn pose_camera(opts: &RigOptions, rng: &mut impl Rng) -> SimCamera {
    let truth = Camera::looking_at(
        POSE_CAMERA,
        intrinsics(3000.0, Distortion::None),
        Vec3::new(WALL_X - 2.0, 0.0, 2.0),
        Vec3::new(-HALF_LENGTH, 0.0, 1.0),
    );
    let recorded = perturb(&truth, opts, rng);
    SimCamera { truth, recorded }
}

/// Whether the net hides `p` from a camera at `c`: the sight line crosses
/// the net plane x = 0 below the net's top, within its span.
pub fn behind_net(c: &Vec3, p: &Vec3) -> bool {
    if c.x.signum() == p.x.signum() || (p.x - c.x).abs() < 1e-9 {
        return false;
    }
    let s = -c.x / (p.x - c.x);
    let y = c.y + s * (p.y - c.y);
    let z = c.z + s * (p.z - c.z);
    let top = NET_HEIGHT_CENTRE
        + (NET_HEIGHT_POST - NET_HEIGHT_CENTRE) * (y.abs() / NET_HALF_SPAN).min(1.0);
    y.abs() <= NET_HALF_SPAN && z < top
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn every_point_of_the_court_is_seen_by_at_least_two_cameras() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let cams = ball_cameras(&RigOptions::default(), &mut rng);
        for ix in -12..=12 {
            for iy in -5..=5 {
                for z in [0.1, 1.0, 2.5] {
                    let p = Vec3::new(ix as f64, iy as f64, z);
                    let n = cams
                        .iter()
                        .filter(|c| {
                            c.truth.project(&p).is_some_and(|px| c.truth.in_image(&px))
                                && !behind_net(&c.truth.center, &p)
                        })
                        .count();
                    assert!(n >= 2, "{p:?} seen by {n}");
                }
            }
        }
    }

    #[test]
    fn net_occludes_low_balls_on_the_far_side_only() {
        let c = Vec3::new(18.0, 0.0, 5.5);
        assert!(behind_net(&c, &Vec3::new(-1.0, 0.0, 0.1)));
        assert!(!behind_net(&c, &Vec3::new(-1.0, 0.0, 3.0)));
        assert!(!behind_net(&c, &Vec3::new(3.0, 0.0, 0.1)));
    }
}
