//! Latency histograms (HdrHistogram, 3 significant digits, 1 ns to 60 s).

use hdrhistogram::Histogram;

/// Percentiles in microseconds, as the results file states them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Percentiles {
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
}

pub struct Latency {
    h: Histogram<u64>,
}

impl Default for Latency {
    fn default() -> Self {
        Self::new()
    }
}

impl Latency {
    pub fn new() -> Self {
        Self {
            h: Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("valid bounds"),
        }
    }

    /// Records a duration in ns (clamped into the histogram's range).
    pub fn record(&mut self, ns: i64) {
        let v = ns.clamp(1, 60_000_000_000) as u64;
        self.h.saturating_record(v);
    }

    pub fn len(&self) -> u64 {
        self.h.len()
    }

    pub fn is_empty(&self) -> bool {
        self.h.is_empty()
    }

    /// p50, p99, max in us; None when empty.
    pub fn percentiles(&self) -> Option<Percentiles> {
        if self.h.is_empty() {
            return None;
        }
        Some(Percentiles {
            p50: self.h.value_at_quantile(0.5) as f64 / 1e3,
            p99: self.h.value_at_quantile(0.99) as f64 / 1e3,
            max: self.h.max() as f64 / 1e3,
        })
    }

    /// Values at the given quantiles, us (for CDF plots).
    pub fn quantiles(&self, qs: &[f64]) -> Vec<f64> {
        qs.iter()
            .map(|&q| self.h.value_at_quantile(q) as f64 / 1e3)
            .collect()
    }

    /// How many recorded values exceed `ns`.
    pub fn count_above(&self, ns: u64) -> u64 {
        self.h.len() - self.h.count_between(1, ns)
    }

    pub fn merge(&mut self, other: &Latency) {
        let _ = self.h.add(&other.h);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_a_known_distribution() {
        let mut l = Latency::new();
        for us in 1..=1000 {
            l.record(us * 1000);
        }
        let p = l.percentiles().unwrap();
        assert!((p.p50 - 500.0).abs() < 1.0, "{p:?}");
        assert!((p.p99 - 990.0).abs() < 1.5, "{p:?}");
        assert!((p.max - 1000.0).abs() < 1.0, "{p:?}");
        assert!(Latency::new().percentiles().is_none());
    }
}
