//! The results file (results-format.md): what a replay writes and gates and
//! reports read. Keys are a contract; more may be added.

use crate::scoring::LandingRmse;
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct Pct {
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
}

impl From<ballrig_timing::histogram::Percentiles> for Pct {
    fn from(p: ballrig_timing::histogram::Percentiles) -> Self {
        Pct {
            p50: p.p50,
            p99: p.p99,
            max: p.max,
        }
    }
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct LatencyBlock {
    pub compute: Option<Pct>,
    pub end_to_end: Option<Pct>,
    pub pacing_error: Option<Pct>,
}

#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct DetectionCounts {
    pub received: u64,
    pub used: u64,
    pub rejected: u64,
    pub late: u64,
    /// Beyond the spec: kept while a track started, gated as outliers,
    /// dropped as network duplicates, lost by the injected network.
    #[serde(default)]
    pub buffered: u64,
    #[serde(default)]
    pub gated: u64,
    #[serde(default)]
    pub duplicates: u64,
    #[serde(default)]
    pub lost_in_network: u64,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct StageBlock {
    pub mean: [Option<f64>; 4],
    pub std: [Option<f64>; 4],
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct LandingBlock {
    pub first: StageBlock,
    pub second: StageBlock,
}

impl From<&LandingRmse> for LandingBlock {
    fn from(l: &LandingRmse) -> Self {
        LandingBlock {
            first: StageBlock {
                mean: l.first.mean,
                std: l.first.std,
            },
            second: StageBlock {
                mean: l.second.mean,
                std: l.second.std,
            },
        }
    }
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Results {
    pub ballrig_results: u32,
    pub session: String,
    pub estimator: String,
    pub spin_prior: String,
    pub mode: String,
    pub shots: u64,
    pub detections: DetectionCounts,
    pub latency_us: LatencyBlock,
    pub deadline_misses: u64,
    pub landing_rmse_m: LandingBlock,
    pub spin_prior_rmse_hz: Option<f64>,
    /// `"session"` or `"hindsight"`.
    pub truth: String,
    /// False when the replay was stopped (Ctrl-C, SIGTERM) before the end.
    pub complete: bool,
    /// Tracks reset by a failed solve, with the reason.
    #[serde(default)]
    pub track_resets: Vec<String>,
    /// Problems the session reader found (counted, skipped).
    #[serde(default)]
    pub session_problems: std::collections::BTreeMap<String, u64>,
    /// Wall time of the replay, s, and its speed against the session.
    #[serde(default)]
    pub wall_s: f64,
    #[serde(default)]
    pub speed_x: f64,
    /// With the udp transport: what the field service received.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub serve: Option<crate::serve::ServeCounters>,
    /// CPU time the hypervisor took from this machine during a real-time
    /// run, ms (Linux /proc/stat): stalls no pacing can avoid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub steal_ms: Option<f64>,
    /// Real time: the deepest the tracker's queue got, deliveries processed
    /// out of their arrival order, and whether the replayer had FIFO priority.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub queue_depth_max: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub out_of_order: Option<u64>,
    /// Per shot, for reports: truth, stated landings by stage, error curves.
    #[serde(default)]
    pub shots_detail: Vec<crate::scoring::ShotDetail>,
    /// Compute, end-to-end and pacing CDFs: (quantile, us).
    #[serde(default)]
    pub latency_cdf_us: std::collections::BTreeMap<String, Vec<(f64, f64)>>,
}

/// Quantiles at which CDFs are kept.
pub const CDF_QUANTILES: [f64; 14] = [
    0.01, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99, 0.999,
];

pub fn cdf(h: &ballrig_timing::histogram::Latency) -> Option<Vec<(f64, f64)>> {
    (!h.is_empty()).then(|| {
        CDF_QUANTILES
            .iter()
            .copied()
            .zip(h.quantiles(&CDF_QUANTILES))
            .collect()
    })
}

impl Results {
    /// Writes the file atomically (temp + rename), so it is always complete.
    pub fn write(&self, path: &std::path::Path) -> anyhow::Result<()> {
        let tmp = path.with_extension("json.partial");
        std::fs::write(&tmp, serde_json::to_string_pretty(self)? + "\n")
            .map_err(|e| anyhow::anyhow!("{}: {e}", tmp.display()))?;
        std::fs::rename(&tmp, path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        Ok(())
    }
}
