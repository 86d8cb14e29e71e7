//! The injected network between the camera hosts and the tracker, as netem
//! would shape it: a one-way delay (1 ms, the rig's Ethernet), seeded
//! jitter, loss, reordering (an extra delay for some datagrams) and
//! duplication. Each datagram's fate is a pure function of the seed and its
//! sequence number, so fast and real-time replays inject the same network.

use serde::Serialize;

#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct NetworkOptions {
    pub latency_ns: i64,
    /// Std of a normal jitter added to the delay (never below zero delay).
    pub jitter_ns: i64,
    pub loss: f64,
    /// Probability that a datagram is held back by `reorder_delay_ns`.
    pub reorder: f64,
    pub reorder_delay_ns: i64,
    pub duplicate: f64,
    pub seed: u64,
}

impl Default for NetworkOptions {
    fn default() -> Self {
        Self {
            latency_ns: 1_000_000,
            jitter_ns: 0,
            loss: 0.0,
            reorder: 0.0,
            reorder_delay_ns: 5_000_000,
            duplicate: 0.0,
            seed: 1,
        }
    }
}

/// SplitMix64 of (seed, seq, lane): independent uniform draws per datagram.
fn uniform(seed: u64, seq: u64, lane: u64) -> f64 {
    let mut z =
        seed ^ seq.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ lane.wrapping_mul(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

/// What the network does to one datagram: `None` lost, else the delays of
/// its copies (one, or two when duplicated).
pub fn fate(o: &NetworkOptions, seq: u64) -> Option<(i64, Option<i64>)> {
    if uniform(o.seed, seq, 1) < o.loss {
        return None;
    }
    let delay = |lane: u64| {
        let mut d = o.latency_ns as f64;
        if o.jitter_ns > 0 {
            // Box-Muller from two lanes.
            let (u1, u2) = (
                uniform(o.seed, seq, lane).max(1e-300),
                uniform(o.seed, seq, lane + 1),
            );
            d += o.jitter_ns as f64 * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
        }
        if uniform(o.seed, seq, lane + 2) < o.reorder {
            d += o.reorder_delay_ns as f64;
        }
        d.max(0.0) as i64
    };
    let first = delay(10);
    let dup = (uniform(o.seed, seq, 2) < o.duplicate).then(|| delay(20));
    Some((first, dup))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_are_as_asked_and_fates_repeat() {
        let o = NetworkOptions {
            loss: 0.2,
            duplicate: 0.1,
            jitter_ns: 100_000,
            ..Default::default()
        };
        let n = 20_000;
        let fates: Vec<_> = (0..n).map(|s| fate(&o, s)).collect();
        let lost = fates.iter().filter(|f| f.is_none()).count() as f64 / n as f64;
        let dup = fates
            .iter()
            .filter(|f| matches!(f, Some((_, Some(_)))))
            .count() as f64
            / n as f64;
        assert!((lost - 0.2).abs() < 0.015, "{lost}");
        assert!((dup - 0.08).abs() < 0.015, "{dup}");
        let mean = fates.iter().flatten().map(|f| f.0 as f64).sum::<f64>()
            / fates.iter().flatten().count() as f64;
        assert!((mean - 1e6).abs() < 5e3, "{mean}");
        assert_eq!(fates, (0..n).map(|s| fate(&o, s)).collect::<Vec<_>>());
    }
}
