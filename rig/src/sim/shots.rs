//! Shots from the far baseline toward the robot's side, and the swing model
//! that gives each its spin.
//!
//! The swing model (what the TCN has to learn from the pose):
//! - path angle theta (deg, positive low-to-high), wrist speed s (m/s) at
//!   contact, forearm pronation p (deg), drawn per shot around the player's
//!   style;
//! - topspin (Hz) = 3.2 s sin(theta), about the horizontal axis
//!   z x d (d the direction of travel), so low-to-high gives topspin and
//!   high-to-low backspin (slice);
//! - sidespin (Hz) = 1.5 s sin(p), about +z;
//! - plus N(0, 2 Hz) per component for the contact's randomness; |spin|
//!   capped at the profile's maximum (60 Hz for heavy-spin);
//! - ball speed = 1.15 s + N(0, 1) m/s, within the profile's range.
//!
//! The launch direction is then found by shooting: the elevation is bisected
//! (with the truth model) so the first bounce lands at a target drawn in the
//! robot's half; shots that cannot reach it are drawn again.

use super::rig::HALF_LENGTH;
use ballrig_estimator::physics::truth::{Flight, TruthParams, World};
use ballrig_estimator::physics::{BallParams, BallState, Vec3, HZ};
use rand::Rng;
use rand_distr::{Distribution, Normal};

/// Who is hitting: sets speeds, spins and pose noise.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Profile {
    Novice,
    Competitive,
    HeavySpin,
    /// A ball machine: flat, 14-20 m/s, under 3 Hz of spin (the mcf4ball
    /// recording's shots are a machine's).
    Launcher,
}

impl Profile {
    pub fn name(self) -> &'static str {
        match self {
            Profile::Novice => "novice",
            Profile::Competitive => "competitive",
            Profile::HeavySpin => "heavy-spin",
            Profile::Launcher => "launcher",
        }
    }
    /// Ball speed range, m/s.
    fn speed(self) -> (f64, f64) {
        match self {
            Profile::Novice => (12.0, 22.0),
            Profile::Competitive => (18.0, 36.0),
            Profile::HeavySpin => (20.0, 40.0),
            Profile::Launcher => (14.0, 20.0),
        }
    }
    /// Mean and std of the path angle, deg.
    fn path(self) -> (f64, f64) {
        match self {
            Profile::Novice => (8.0, 12.0),
            Profile::Competitive => (18.0, 14.0),
            Profile::HeavySpin => (32.0, 16.0),
            Profile::Launcher => (0.0, 1.5),
        }
    }
    fn max_spin_hz(self) -> f64 {
        match self {
            Profile::Novice => 30.0,
            Profile::Competitive => 50.0,
            Profile::HeavySpin => 60.0,
            Profile::Launcher => 3.0,
        }
    }
    /// Keypoint noise, px.
    pub fn keypoint_noise(self) -> f64 {
        match self {
            Profile::Novice => 5.0,
            Profile::Competitive => 3.0,
            Profile::HeavySpin => 2.0,
            Profile::Launcher => 3.0,
        }
    }
}

/// A player's style: offsets that persist over their shots.
#[derive(Clone, Debug)]
pub struct Player {
    pub name: String,
    pub profile: Profile,
    pub path_bias_deg: f64,
    pub speed_scale: f64,
    pub pronation_deg: f64,
    pub keypoint_noise: f64,
    /// Body height, m.
    pub height: f64,
}

impl Player {
    pub fn draw(profile: Profile, index: usize, rng: &mut impl Rng) -> Self {
        Self {
            name: format!("{}-{}", profile.name(), (b'A' + index as u8) as char),
            profile,
            path_bias_deg: rng.random_range(-6.0..6.0),
            speed_scale: rng.random_range(0.9..1.1),
            pronation_deg: rng.random_range(-10.0..10.0),
            keypoint_noise: profile.keypoint_noise() * rng.random_range(0.8..1.2),
            height: rng.random_range(1.65..1.95),
        }
    }
}

/// The swing that made a shot; the pose is drawn from it.
#[derive(Clone, Copy, Debug)]
pub struct Swing {
    pub path_deg: f64,
    /// Wrist speed at contact, m/s.
    pub wrist_speed: f64,
    pub pronation_deg: f64,
}

/// A planned shot: who, how, and the launch.
#[derive(Clone, Debug)]
pub struct Shot {
    pub id: u32,
    pub player: usize,
    pub swing: Swing,
    /// Hitter's hip centre on the ground (z = 0).
    pub hitter_pos: Vec3,
    pub contact_time: f64,
    pub launch: BallState,
    pub truth: TruthParams,
    pub flight: Flight,
    pub lob: bool,
}

/// Spin of the swing model, rad/s, for travel direction `dir`.
pub fn swing_spin(swing: &Swing, dir: &Vec3, noise: &Vec3) -> Vec3 {
    let s = swing.wrist_speed;
    let top = 3.2 * s * swing.path_deg.to_radians().sin();
    let side = 1.5 * s * swing.pronation_deg.to_radians().sin();
    let h = Vec3::new(dir.x, dir.y, 0.0).normalize();
    let axis_top = Vec3::z().cross(&h);
    (top * axis_top + side * Vec3::z() + noise) * HZ
}

/// Samples flight up to its second bounce (or 4 s).
pub fn fly(truth: &TruthParams, launch: BallState, t0: f64, dt: f64) -> Flight {
    Flight::simulate(truth, launch, t0, t0 + 4.0, dt, 2, |s| {
        s.p.x > super::rig::WALL_X || s.p.y.abs() > 12.0
    })
}

/// Plans shot `id` at `contact_time`; None when the draw cannot land in.
pub fn plan_shot(
    id: u32,
    player_idx: usize,
    player: &Player,
    contact_time: f64,
    base: BallParams,
    world: &World,
    rng: &mut impl Rng,
) -> Option<Shot> {
    let p = player.profile;
    let lob = rng.random_bool(0.1);
    let (smin, smax) = p.speed();
    let speed = if lob {
        rng.random_range(12.0..17.0)
    } else {
        rng.random_range(smin..smax) * player.speed_scale
    };
    let (pm, ps) = p.path();
    let n = Normal::new(0.0, 1.0).unwrap();
    let path = if lob {
        5.0 + 5.0 * n.sample(rng)
    } else {
        pm + player.path_bias_deg + ps * n.sample(rng)
    };
    let swing = Swing {
        path_deg: path.clamp(-40.0, 60.0),
        wrist_speed: (speed - Normal::new(0.0, 1.0).unwrap().sample(rng)) / 1.15,
        pronation_deg: player.pronation_deg + 8.0 * n.sample(rng),
    };
    let hitter_pos = Vec3::new(
        -HALF_LENGTH - rng.random_range(0.0..1.2),
        rng.random_range(-3.0..3.0),
        0.0,
    );
    // Contact in front of the hitter, to their right (-y when facing +x).
    let contact = hitter_pos + Vec3::new(0.45, -0.55, rng.random_range(0.7..1.2));
    let target = if lob {
        Vec3::new(
            rng.random_range(7.0..11.0),
            rng.random_range(-3.5..3.5),
            0.0,
        )
    } else {
        Vec3::new(
            rng.random_range(2.0..11.0),
            rng.random_range(-4.0..4.0),
            0.0,
        )
    };
    let truth = TruthParams::sample(base, world, rng);
    let dir_h = Vec3::new(target.x - contact.x, target.y - contact.y, 0.0).normalize();
    let spin_noise = Vec3::new(
        2.0 * n.sample(rng),
        2.0 * n.sample(rng),
        2.0 * n.sample(rng),
    );
    let mut spin = swing_spin(&swing, &dir_h, &spin_noise);
    let max = p.max_spin_hz() * HZ;
    if spin.norm() > max {
        spin *= max / spin.norm();
    }
    let launch_at = |elev: f64| BallState {
        p: contact,
        v: speed * (dir_h * elev.cos() + Vec3::z() * elev.sin()),
        w: spin,
    };
    let first_x = |elev: f64| {
        let f = fly(&truth, launch_at(elev), 0.0, 0.002);
        f.bounces.first().map(|b| b.p.x).unwrap_or(f64::INFINITY)
    };
    let (mut lo, mut hi) = if lob {
        (12f64.to_radians(), 40f64.to_radians())
    } else {
        (-3f64.to_radians(), 15f64.to_radians())
    };
    if first_x(lo) > target.x || first_x(hi) < target.x {
        return None;
    }
    for _ in 0..30 {
        let mid = 0.5 * (lo + hi);
        if first_x(mid) < target.x {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let launch = launch_at(0.5 * (lo + hi));
    let flight = fly(&truth, launch, contact_time, 0.0005);
    // Must clear the net with the ball's radius to spare and bounce twice.
    let clears = flight
        .segments
        .first()
        .map(|(_, s)| {
            s.windows(2)
                .all(|w| !(w[0].p.x < 0.0 && w[1].p.x >= 0.0) || w[1].p.z > 1.07 + base.radius)
        })
        .unwrap_or(false);
    if !clears || flight.bounces.len() < 2 {
        return None;
    }
    Some(Shot {
        id,
        player: player_idx,
        swing,
        hitter_pos,
        contact_time,
        launch,
        truth,
        flight,
        lob,
    })
}
