//! Why a solve failed (the smoother's, the fold's, the batch's).

/// Why a solve failed; the track is then reset.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SolveError {
    NotPositiveDefinite,
    NonFinite,
    BehindCamera,
}

impl SolveError {
    pub fn reason(self) -> &'static str {
        match self {
            SolveError::NotPositiveDefinite => "system not positive definite",
            SolveError::NonFinite => "non-finite estimate",
            SolveError::BehindCamera => "state behind a camera (diverged)",
        }
    }
}
