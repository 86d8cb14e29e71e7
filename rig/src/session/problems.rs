//! What a session reader found wrong, counted by kind, with the first
//! examples kept for the message.

use std::collections::BTreeMap;
use std::fmt;

/// Kinds of bad input in a session file.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum ProblemKind {
    /// The file ends early (no summary, cut record).
    Truncated,
    /// Header profile is not `ros2`.
    Profile,
    /// A channel's message encoding is not `cdr` or its schema's not `ros2msg`.
    Encoding,
    /// A schema does not parse or does not match the type's layout.
    Schema,
    /// A message does not decode.
    Decode,
    /// A detection with a non-finite pixel.
    NonFinite,
    /// A detection from a camera with no (usable) calibration.
    NoCalibration,
    /// A camera_info or transform that cannot be used.
    BadCalibration,
    /// Metadata missing or unreadable.
    Metadata,
    /// Messages the file holds (by its statistics or its data section)
    /// that the reader could not deliver.
    Incomplete,
    /// Consecutive messages more than [`crate::session::reader::MAX_GAP_NS`]
    /// apart in log time (a clock that jumped); a replay closes the gap.
    TimeGap,
    /// A stamp (exposure, capture, contact) more than an hour from its
    /// message's log time: the message is skipped.
    BadStamp,
}

impl ProblemKind {
    /// The kind's name, as the JSON outputs key it.
    pub fn name(self) -> &'static str {
        match self {
            ProblemKind::Truncated => "truncated",
            ProblemKind::Profile => "profile",
            ProblemKind::Encoding => "encoding",
            ProblemKind::Schema => "schema",
            ProblemKind::Decode => "decode",
            ProblemKind::NonFinite => "non_finite",
            ProblemKind::NoCalibration => "no_calibration",
            ProblemKind::BadCalibration => "bad_calibration",
            ProblemKind::Metadata => "metadata",
            ProblemKind::Incomplete => "incomplete",
            ProblemKind::TimeGap => "time_gap",
            ProblemKind::BadStamp => "bad_stamp",
        }
    }

    /// Whether this kind alone makes the session unreplayable.
    pub fn fatal(self) -> bool {
        matches!(self, ProblemKind::Profile)
    }
}

/// One problem: where and what.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Problem {
    pub kind: ProblemKind,
    pub channel: Option<String>,
    pub log_time: Option<u64>,
    pub detail: String,
}

/// All problems of one file.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Problems {
    pub file: String,
    pub counts: BTreeMap<ProblemKind, u64>,
    /// The first problems of each kind (at most `KEEP` per kind).
    pub examples: Vec<Problem>,
}

const KEEP: u64 = 5;

impl Problems {
    pub fn new(file: &str) -> Self {
        Self {
            file: file.to_string(),
            ..Default::default()
        }
    }

    pub fn add(
        &mut self,
        kind: ProblemKind,
        channel: Option<&str>,
        log_time: Option<u64>,
        detail: impl Into<String>,
    ) {
        let n = self.counts.entry(kind).or_insert(0);
        *n += 1;
        if *n <= KEEP {
            self.examples.push(Problem {
                kind,
                channel: channel.map(str::to_string),
                log_time,
                detail: detail.into(),
            });
        }
    }

    pub fn total(&self) -> u64 {
        self.counts.values().sum()
    }

    pub fn count(&self, kind: ProblemKind) -> u64 {
        self.counts.get(&kind).copied().unwrap_or(0)
    }

    pub fn any_fatal(&self) -> bool {
        self.counts.keys().any(|k| k.fatal())
    }

    /// One line per example, naming file, channel and log time.
    pub fn lines(&self) -> Vec<String> {
        self.examples.iter().map(|p| self.describe(p)).collect()
    }

    pub fn describe(&self, p: &Problem) -> String {
        let mut s = self.file.clone();
        if let Some(c) = &p.channel {
            s.push_str(&format!(": channel {c}"));
        }
        if let Some(t) = p.log_time {
            s.push_str(&format!(" at log time {t} ns"));
        }
        format!("{s}: {}: {}", p.kind, p.detail)
    }
}

impl fmt::Display for ProblemKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl fmt::Display for Problems {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for l in self.lines() {
            writeln!(f, "{l}")?;
        }
        Ok(())
    }
}
