//! One camera host's stream: unsynchronised ~140 Hz frames, jitter, its own
//! clock, 3-5 ms detection time, pixel noise, bursty dropouts (a
//! Gilbert-Elliott channel), false positives, and losses out of view or
//! behind the net.

use super::rig::{behind_net, SimCamera};
use super::shots::Shot;
use crate::session::calibration::frame_name;
use crate::session::msgs::{BallDetection, Header};
use ballrig_estimator::physics::Vec3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Noise and loss settings shared by the cameras.
#[derive(Clone, Copy, Debug)]
pub struct StreamOptions {
    pub rate_hz: f64,
    pub pixel_sigma: f64,
    pub dropout: (f64, f64),
    pub false_positive: (f64, f64),
    pub clock_offset_sigma: f64,
    pub detect_time: (f64, f64),
    pub frame_jitter: f64,
    pub network_latency: f64,
}

impl Default for StreamOptions {
    fn default() -> Self {
        Self {
            rate_hz: 140.0,
            pixel_sigma: 1.0,
            dropout: (0.03, 0.25),
            false_positive: (0.005, 0.01),
            clock_offset_sigma: 0.2e-3,
            detect_time: (3e-3, 5e-3),
            frame_jitter: 20e-6,
            network_latency: 1e-3,
        }
    }
}

/// A detection as recorded: times in s from the session start.
pub struct Emitted {
    pub log_time: f64,
    pub publish_time: f64,
    pub camera: u8,
    pub det: BallDetection,
    pub false_positive: bool,
}

/// Counters for the simulator's report.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct StreamStats {
    pub frames: u64,
    pub frames_in_view: u64,
    pub dropped: u64,
    pub detections: u64,
    pub false_positives: u64,
    pub out_of_view: u64,
    pub behind_net: u64,
}

pub struct CameraStream {
    pub cam: SimCamera,
    period: f64,
    phase: f64,
    /// Host clock minus central clock, s.
    pub clock_offset: f64,
    frame: u64,
    bad: bool,
    p_good_to_bad: f64,
    p_bad_to_good: f64,
    pub dropout_rate: f64,
    pub fp_rate: f64,
    opts: StreamOptions,
    rng: ChaCha8Rng,
    pub stats: StreamStats,
}

impl CameraStream {
    pub fn new(cam: SimCamera, opts: StreamOptions, mut rng: ChaCha8Rng) -> Self {
        let period =
            1.0 / (opts.rate_hz * (1.0 + Normal::new(0.0, 5e-4).unwrap().sample(&mut rng)));
        let phase = rng.random_range(0.0..period);
        let clock_offset = Normal::new(0.0, opts.clock_offset_sigma.max(1e-12))
            .unwrap()
            .sample(&mut rng);
        let dropout_rate = rng.random_range(opts.dropout.0..=opts.dropout.1);
        let burst = rng.random_range(2.0..6.0);
        // Stationary loss L with mean burst B: P(g->b) = L / (B (1 - L)).
        let p_bad_to_good = 1.0 / burst;
        let p_good_to_bad = (dropout_rate / (burst * (1.0 - dropout_rate))).min(1.0);
        let fp_rate = rng.random_range(opts.false_positive.0..=opts.false_positive.1);
        Self {
            cam,
            period,
            phase,
            clock_offset,
            frame: 0,
            bad: false,
            p_good_to_bad,
            p_bad_to_good,
            dropout_rate,
            fp_rate,
            opts,
            rng,
            stats: StreamStats::default(),
        }
    }

    /// The frames exposed in [t_a, t_b), with what the detector reported.
    pub fn frames(
        &mut self,
        t_a: f64,
        t_b: f64,
        shot: Option<&Shot>,
        to_ns: impl Fn(f64) -> i64,
        out: &mut Vec<Emitted>,
    ) {
        let o = &self.opts;
        let jitter = Normal::new(0.0, o.frame_jitter.max(1e-12)).unwrap();
        let pix = Normal::new(0.0, o.pixel_sigma.max(1e-12)).unwrap();
        let cam = self.cam.truth;
        let (w, h) = (cam.intrinsics.width as f64, cam.intrinsics.height as f64);
        loop {
            let t_nom = self.phase + self.frame as f64 * self.period;
            if t_nom >= t_b {
                break;
            }
            let frame = self.frame;
            self.frame += 1;
            if t_nom < t_a {
                continue;
            }
            self.stats.frames += 1;
            let t_exp = t_nom + jitter.sample(&mut self.rng);
            // Channel state evolves every frame, seen or not.
            self.bad = if self.bad {
                !self.rng.random_bool(self.p_bad_to_good)
            } else {
                self.rng.random_bool(self.p_good_to_bad)
            };
            let mut emit =
                |rng: &mut ChaCha8Rng, u: f64, v: f64, radius: f64, conf: f64, fp: bool| {
                    let send = t_exp + rng.random_range(o.detect_time.0..o.detect_time.1);
                    let log = send + o.network_latency + rng.random_range(0.0..30e-6);
                    out.push(Emitted {
                        log_time: log,
                        publish_time: send + self.clock_offset,
                        camera: cam.id,
                        det: BallDetection {
                            header: Header::new(
                                to_ns(t_exp + self.clock_offset),
                                frame_name(cam.id),
                            ),
                            frame: frame as u32,
                            u,
                            v,
                            radius: radius as f32,
                            confidence: conf as f32,
                        },
                        false_positive: fp,
                    });
                };
            if let Some(state) = shot.and_then(|s| s.flight.state_at(t_exp)) {
                let p: Vec3 = state.p;
                match cam.project(&p).filter(|px| cam.in_image(px)) {
                    None => self.stats.out_of_view += 1,
                    Some(_) if behind_net(&cam.center, &p) => self.stats.behind_net += 1,
                    Some(px) => {
                        self.stats.frames_in_view += 1;
                        if self.bad {
                            self.stats.dropped += 1;
                        } else {
                            let u = px[0] + pix.sample(&mut self.rng);
                            let v = px[1] + pix.sample(&mut self.rng);
                            if cam.in_image(&[u, v]) {
                                let depth = cam.to_camera(&p).z;
                                let r = cam.intrinsics.fx * 0.0335 / depth;
                                let conf = self.rng.random_range(0.6..0.99);
                                emit(&mut self.rng, u, v, r, conf, false);
                                self.stats.detections += 1;
                            }
                        }
                    }
                }
            }
            if self.rng.random_bool(self.fp_rate) {
                let u = self.rng.random_range(0.0..w - 1.0);
                let v = self.rng.random_range(0.0..h - 1.0);
                let r = self.rng.random_range(2.0..8.0);
                let conf = self.rng.random_range(0.3..0.8);
                emit(&mut self.rng, u, v, r, conf, true);
                self.stats.false_positives += 1;
            }
        }
    }
}
