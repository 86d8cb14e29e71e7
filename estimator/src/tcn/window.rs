//! Pose windows: what the TCN reads.
//!
//! From each AlphaPose frame only five keypoints are kept (both shoulders,
//! the right elbow and wrist, the hip centre); a window is the hitter's
//! last [`WINDOW`] frames up to the contact, resampled onto a regular grid
//! at the pose rate that ends at the contact itself (so the swing's timing
//! relative to the contact does not jitter with the frame phase), with the right shoulder, elbow and wrist relative to
//! the hip centre and divided by the torso length (hip centre to the
//! shoulders' midpoint, median over the window), so distance to the camera
//! does not matter. Image y points down; the window's y points up.
//!
//! Filling, as documented in the README:
//! - a keypoint scored below [`MIN_SCORE`] is missing; each keypoint's
//!   series is interpolated linearly in time between its valid samples
//!   (held at the ends), so a dropped frame or a missed wrist is bridged
//!   by its neighbours;
//! - a window with fewer than [`MIN_FRAMES`] frames, or a keypoint never
//!   seen, is refused (the shot gets the `none` prior).
//!
//! The hitter is the track id given, or else the person whose wrist
//! ranged furthest about the hip (RMS, in torso lengths) over the window:
//! online, the ball's origin is not known yet when the prior is needed, but
//! the swinging arm is.

/// Frames per window (the paper's 100).
pub const WINDOW: usize = 100;
/// Input channels: x and y of shoulder, elbow, wrist.
pub const CHANNELS: usize = 6;
/// Keypoints kept per frame.
pub const KEPT: usize = 5;
/// Below this keypoint score a keypoint is missing.
pub const MIN_SCORE: f32 = 0.3;
/// Fewest frames a window is built from.
pub const MIN_FRAMES: usize = 50;
/// Frames kept per person (more than a window at any pose rate's jitter).
const HISTORY: usize = 160;
/// People followed at once.
const PEOPLE: usize = 8;

// Indices into the kept keypoints.
const L_SHOULDER: usize = 0;
const R_SHOULDER: usize = 1;
const R_ELBOW: usize = 2;
const R_WRIST: usize = 3;
const HIP: usize = 4;

/// AlphaPose's keypoint orders. The first 17 of `halpe26` are `coco17`, so
/// the kept keypoints have the same indices in both.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    Halpe26,
    Coco17,
}

impl Layout {
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "halpe26" => Some(Layout::Halpe26),
            "coco17" => Some(Layout::Coco17),
            _ => None,
        }
    }
    /// Keypoints in the layout.
    pub fn keypoints(self) -> usize {
        match self {
            Layout::Halpe26 => 26,
            Layout::Coco17 => 17,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Layout::Halpe26 => "halpe26",
            Layout::Coco17 => "coco17",
        }
    }
}

/// One person in one pose frame: the kept keypoints as (u, v, score).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseSample {
    /// Capture time, s.
    pub t: f64,
    pub track: i32,
    pub kp: [[f32; 3]; KEPT],
}

impl PoseSample {
    /// Picks the kept keypoints out of a whole AlphaPose person; `None` if
    /// the arrays do not match the layout.
    pub fn from_keypoints(
        t: f64,
        track: i32,
        layout: Layout,
        x: &[f32],
        y: &[f32],
        score: &[f32],
    ) -> Option<Self> {
        let n = layout.keypoints();
        if x.len() != n || y.len() != n || score.len() != n {
            return None;
        }
        let at = |i: usize| [x[i], y[i], score[i]];
        let (lh, rh) = (at(11), at(12));
        let hip = [
            0.5 * (lh[0] + rh[0]),
            0.5 * (lh[1] + rh[1]),
            lh[2].min(rh[2]),
        ];
        Some(Self {
            t,
            track,
            kp: [at(5), at(6), at(8), at(10), hip],
        })
    }

    fn valid(&self, k: usize) -> bool {
        let p = self.kp[k];
        p[2] >= MIN_SCORE && p[0].is_finite() && p[1].is_finite()
    }
}

/// A window as the model takes it: channels first.
pub type Window = [[f32; WINDOW]; CHANNELS];

/// Why no window could be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum WindowError {
    #[error("no pose frames before the contact")]
    NoFrames,
    #[error("no pose frames of track {0} (the hitter asked for) before the contact")]
    NoTrack(i32),
    #[error("the hitter has {0} pose frames before the contact, fewer than {MIN_FRAMES}")]
    TooFewFrames(usize),
    #[error("keypoint {0} of the hitter is never seen in the window")]
    KeypointMissing(usize),
    #[error("the hitter's torso is under a pixel long")]
    Degenerate,
}

/// A person's recent frames, oldest first, in a fixed ring.
#[derive(Clone)]
struct Person {
    track: i32,
    frames: Box<[PoseSample; HISTORY]>,
    len: usize,
    head: usize,
    last_t: f64,
}

impl Person {
    fn get(&self, i: usize) -> &PoseSample {
        &self.frames[(self.head + i) % HISTORY]
    }
    fn push(&mut self, s: PoseSample) {
        if self.len < HISTORY {
            self.frames[(self.head + self.len) % HISTORY] = s;
            self.len += 1;
        } else {
            self.frames[self.head] = s;
            self.head = (self.head + 1) % HISTORY;
        }
        self.last_t = s.t;
    }
    /// Indices of the last `WINDOW` frames at or before `t`.
    fn span(&self, t: f64) -> std::ops::Range<usize> {
        let mut end = self.len;
        while end > 0 && self.get(end - 1).t > t {
            end -= 1;
        }
        end.saturating_sub(WINDOW)..end
    }
}

/// The recent pose frames of everyone in view. Preallocated: pushing a
/// frame allocates nothing.
pub struct PoseHistory {
    people: Vec<Person>,
    /// Newest capture time pushed, s.
    pub newest: f64,
}

impl Default for PoseHistory {
    fn default() -> Self {
        Self::new()
    }
}

impl PoseHistory {
    pub fn new() -> Self {
        let blank = PoseSample {
            t: f64::NEG_INFINITY,
            track: -1,
            kp: [[0.0; 3]; KEPT],
        };
        Self {
            people: (0..PEOPLE)
                .map(|_| Person {
                    track: i32::MIN,
                    frames: Box::new([blank; HISTORY]),
                    len: 0,
                    head: 0,
                    last_t: f64::NEG_INFINITY,
                })
                .collect(),
            newest: f64::NEG_INFINITY,
        }
    }

    pub fn clear(&mut self) {
        for p in &mut self.people {
            p.track = i32::MIN;
            p.len = 0;
            p.head = 0;
            p.last_t = f64::NEG_INFINITY;
        }
        self.newest = f64::NEG_INFINITY;
    }

    /// Adds a frame; a new person takes the slot of the one seen longest ago.
    pub fn push(&mut self, s: PoseSample) {
        self.newest = self.newest.max(s.t);
        let slot = match self.people.iter().position(|p| p.track == s.track) {
            Some(i) => i,
            None => {
                let i = (0..PEOPLE)
                    .min_by(|&a, &b| self.people[a].last_t.total_cmp(&self.people[b].last_t))
                    .expect("people");
                let p = &mut self.people[i];
                p.track = s.track;
                p.len = 0;
                p.head = 0;
                i
            }
        };
        self.people[slot].push(s);
    }

    /// The hitter's window up to `contact` (s): the given track, or the
    /// person whose wrist ranged furthest about the hip.
    pub fn window(&self, contact: f64, hitter: Option<i32>) -> Result<Window, WindowError> {
        let chosen = match hitter {
            Some(id) => self.people.iter().find(|p| p.track == id && p.len > 0),
            None => self
                .people
                .iter()
                .filter(|p| p.len > 0 && !p.span(contact).is_empty())
                .map(|p| (p, wrist_spread(p, contact)))
                .max_by(|a, b| a.1.total_cmp(&b.1))
                .map(|(p, _)| p),
        };
        let person = chosen.ok_or(match hitter {
            Some(id) => WindowError::NoTrack(id),
            None => WindowError::NoFrames,
        })?;
        let span = person.span(contact);
        if span.is_empty() {
            return Err(WindowError::NoFrames);
        }
        if span.len() < MIN_FRAMES {
            return Err(WindowError::TooFewFrames(span.len()));
        }
        let frames: Vec<PoseSample> = span.map(|i| *person.get(i)).collect();
        build(&frames, contact)
    }
}

/// How far the wrist ranges about the hip over the window: the RMS distance
/// of the hip-relative wrist from its mean, in torso lengths. Not the path
/// length: keypoint noise adds to a path at every frame, so a still
/// bystander far from the pose camera (small torso, so large noise in
/// torso lengths) out-travelled a swinging hitter in a third of the
/// simulated shots; noise adds only its own sigma to a spread.
fn wrist_spread(p: &Person, contact: f64) -> f64 {
    let frames = || p.span(contact).map(|i| p.get(i));
    let Some(torso) = torso_length(frames()) else {
        return 0.0;
    };
    let rel = || {
        frames()
            .filter(|f| f.valid(R_WRIST) && f.valid(HIP))
            .map(|f| {
                let (w, h) = (f.kp[R_WRIST], f.kp[HIP]);
                ((w[0] - h[0]) as f64, (w[1] - h[1]) as f64)
            })
    };
    let n = rel().count() as f64;
    if n == 0.0 || torso <= 0.0 {
        return 0.0;
    }
    let (sx, sy) = rel().fold((0.0, 0.0), |a, r| (a.0 + r.0, a.1 + r.1));
    let (mx, my) = (sx / n, sy / n);
    let var = rel()
        .map(|r| (r.0 - mx).powi(2) + (r.1 - my).powi(2))
        .sum::<f64>()
        / n;
    var.sqrt() / torso
}

/// Median distance from the hip centre to the shoulders' midpoint, px.
fn torso_length<'a>(frames: impl Iterator<Item = &'a PoseSample>) -> Option<f64> {
    let mut lengths: Vec<f64> = frames
        .filter(|f| f.valid(L_SHOULDER) && f.valid(R_SHOULDER) && f.valid(HIP))
        .map(|f| {
            let (l, r, h) = (f.kp[L_SHOULDER], f.kp[R_SHOULDER], f.kp[HIP]);
            let mx = 0.5 * (l[0] + r[0]) - h[0];
            let my = 0.5 * (l[1] + r[1]) - h[1];
            ((mx * mx + my * my) as f64).sqrt()
        })
        .collect();
    if lengths.is_empty() {
        return None;
    }
    lengths.sort_by(f64::total_cmp);
    Some(lengths[lengths.len() / 2])
}

/// Builds the window from one person's frames (oldest first, at most
/// [`WINDOW`], the last at or before the contact at `t_end`).
pub fn build(frames: &[PoseSample], t_end: f64) -> Result<Window, WindowError> {
    if frames.is_empty() {
        return Err(WindowError::NoFrames);
    }
    let torso = torso_length(frames.iter()).ok_or(WindowError::KeypointMissing(HIP))?;
    if torso < 1.0 {
        return Err(WindowError::Degenerate);
    }
    // The grid: WINDOW slots at the median frame interval, ending at the
    // contact (the last slots hold the newest frame).
    let mut dts: Vec<f64> = frames.windows(2).map(|w| w[1].t - w[0].t).collect();
    dts.sort_by(f64::total_cmp);
    let dt = dts.get(dts.len() / 2).copied().unwrap_or(0.0);
    let grid = |k: usize| t_end - (WINDOW - 1 - k) as f64 * dt;
    let mut series = [[[0f32; 2]; WINDOW]; KEPT];
    for (j, out) in series.iter_mut().enumerate() {
        let valid: Vec<(f64, f32, f32)> = frames
            .iter()
            .filter(|f| f.valid(j))
            .map(|f| (f.t, f.kp[j][0], f.kp[j][1]))
            .collect();
        if valid.is_empty() {
            return Err(WindowError::KeypointMissing(j));
        }
        let mut i = 0;
        for (k, o) in out.iter_mut().enumerate() {
            let t = grid(k);
            while i + 1 < valid.len() && valid[i + 1].0 <= t {
                i += 1;
            }
            let a = valid[i];
            *o = match valid.get(i + 1) {
                Some(b) if t > a.0 => {
                    let s = ((t - a.0) / (b.0 - a.0)) as f32;
                    [a.1 + s * (b.1 - a.1), a.2 + s * (b.2 - a.2)]
                }
                _ => [a.1, a.2],
            };
        }
    }
    let mut w = [[0f32; WINDOW]; CHANNELS];
    let inv = 1.0 / torso as f32;
    for k in 0..WINDOW {
        let hip = series[HIP][k];
        for (c, j) in [R_SHOULDER, R_ELBOW, R_WRIST].into_iter().enumerate() {
            w[2 * c][k] = (series[j][k][0] - hip[0]) * inv;
            w[2 * c + 1][k] = -(series[j][k][1] - hip[1]) * inv;
        }
    }
    Ok(w)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A person at `x0` px, torso 100 px, wrist circling with `amp` px.
    fn sample(t: f64, track: i32, x0: f32, amp: f32) -> PoseSample {
        let a = (t * 6.0) as f32;
        PoseSample {
            t,
            track,
            kp: [
                [x0 + 20.0, 300.0, 0.9],
                [x0 - 20.0, 300.0, 0.9],
                [x0 - 40.0, 350.0, 0.9],
                [x0 - 40.0 + amp * a.cos(), 380.0 + amp * a.sin(), 0.9],
                [x0, 400.0, 0.9],
            ],
        }
    }

    #[test]
    fn window_is_hip_centred_scaled_and_y_up() {
        let frames: Vec<_> = (0..100)
            .map(|i| sample(i as f64 / 60.0, 1, 500.0, 0.0))
            .collect();
        let w = build(&frames, 99.0 / 60.0).unwrap();
        // Right shoulder: 20 px left of the hip, 100 px above: (-0.2, 1.0).
        assert!((w[0][0] + 0.2).abs() < 1e-6 && (w[1][50] - 1.0).abs() < 1e-6);
        // Same person twice as close: same window.
        let near: Vec<_> = frames
            .iter()
            .map(|f| {
                let mut g = *f;
                for p in &mut g.kp {
                    p[0] *= 2.0;
                    p[1] *= 2.0;
                }
                g
            })
            .collect();
        let w2 = build(&near, 99.0 / 60.0).unwrap();
        for c in 0..CHANNELS {
            for k in 0..WINDOW {
                assert!((w[c][k] - w2[c][k]).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn dropped_frames_and_missed_keypoints_are_bridged() {
        let full: Vec<_> = (0..100)
            .map(|i| sample(i as f64 / 60.0, 1, 500.0, 50.0))
            .collect();
        let mut holed: Vec<_> = full.clone();
        holed.remove(40); // a dropped frame
        holed[60].kp[R_WRIST][2] = 0.05; // a missed wrist
        holed[60].kp[R_WRIST][0] += 300.0;
        let (a, b) = (
            build(&full, 99.0 / 60.0).unwrap(),
            build(&holed, 99.0 / 60.0).unwrap(),
        );
        for c in 0..CHANNELS {
            for k in 0..WINDOW {
                // Linear interpolation over one 1/60 s gap of a 6 rad/s arc.
                assert!((a[c][k] - b[c][k]).abs() < 0.01, "{c} {k}");
            }
        }
    }

    #[test]
    fn the_swinging_person_is_the_hitter_and_frames_after_contact_are_left_out() {
        let mut h = PoseHistory::new();
        for i in 0..150 {
            let t = i as f64 / 60.0;
            h.push(sample(t, 7, 900.0, 2.0)); // a bystander, nearly still
            h.push(sample(t, 3, 300.0, 60.0));
        }
        let contact = 2.0;
        let w = h.window(contact, None).unwrap();
        let mine: Vec<_> = (0..150)
            .map(|i| sample(i as f64 / 60.0, 3, 300.0, 60.0))
            .filter(|s| s.t <= contact)
            .collect();
        let n = mine.len();
        assert_eq!(w, build(&mine[n - WINDOW..], contact).unwrap());
        assert_ne!(w, h.window(contact, Some(7)).unwrap());
        assert_eq!(
            h.window(0.5, None),
            Err(WindowError::TooFewFrames(31)),
            "frames up to 0.5 s"
        );
    }

    #[test]
    fn a_far_jittery_bystander_does_not_outswing_the_hitter() {
        // The simulator's case: the bystander stands still, further from
        // the pose camera (torso 50 px), with 5 px keypoint noise; the
        // hitter's wrist sweeps 60 px. Summed path length picked the
        // bystander here (its noise adds up frame after frame).
        let mut h = PoseHistory::new();
        let mut state = 12345u32;
        let mut jitter = || {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 8) as f32 / (1u32 << 24) as f32 * 17.0 - 8.5
        };
        for i in 0..150 {
            let t = i as f64 / 60.0;
            let mut b = sample(t, 2, 900.0, 0.0);
            for p in &mut b.kp {
                // Half the size, then noise.
                p[0] = 900.0 + 0.5 * (p[0] - 900.0) + jitter();
                p[1] = 400.0 + 0.5 * (p[1] - 400.0) + jitter();
            }
            h.push(b);
            h.push(sample(t, 1, 300.0, 60.0));
        }
        let contact = 2.0;
        assert_eq!(
            h.window(contact, None).unwrap(),
            h.window(contact, Some(1)).unwrap()
        );
    }

    #[test]
    fn a_keypoint_never_seen_is_refused() {
        let mut frames: Vec<_> = (0..100)
            .map(|i| sample(i as f64 / 60.0, 1, 500.0, 0.0))
            .collect();
        for f in &mut frames {
            f.kp[R_ELBOW][2] = 0.0;
        }
        assert_eq!(
            build(&frames, 2.0),
            Err(WindowError::KeypointMissing(R_ELBOW))
        );
    }

    #[test]
    fn coco17_and_halpe26_pick_the_same_keypoints() {
        let xs: Vec<f32> = (0..26).map(|i| i as f32).collect();
        let sc = vec![0.9f32; 26];
        let a = PoseSample::from_keypoints(0.0, 1, Layout::Halpe26, &xs, &xs, &sc).unwrap();
        let b = PoseSample::from_keypoints(0.0, 1, Layout::Coco17, &xs[..17], &xs[..17], &sc[..17])
            .unwrap();
        assert_eq!(a, b);
        assert_eq!(a.kp[HIP][0], 11.5);
        assert!(PoseSample::from_keypoints(0.0, 1, Layout::Coco17, &xs, &xs, &sc).is_none());
    }
}
