//! Other tools' recordings into sessions (session-format.md).

pub mod csv;
pub mod lfg;
pub mod yaml;

use std::path::Path;

/// Why an import could not be made: the file and what is wrong with it,
/// or the request refused.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    #[error("{path}: {message}")]
    Invalid { path: String, message: String },
    /// What was asked cannot be done (the recordings, references and
    /// outputs named).
    #[error("{0}")]
    Refused(String),
    #[error(transparent)]
    Open(#[from] crate::session::reader::OpenError),
    #[error(transparent)]
    Write(#[from] crate::session::writer::WriteError),
    #[error(transparent)]
    Ball(#[from] crate::ball::BallError),
}

/// `path`: `message`.
fn invalid(path: impl AsRef<Path>, message: impl std::fmt::Display) -> ImportError {
    ImportError::Invalid {
        path: path.as_ref().display().to_string(),
        message: message.to_string(),
    }
}

/// `Err(e())` unless `cond`.
fn check(cond: bool, e: impl FnOnce() -> ImportError) -> Result<(), ImportError> {
    if cond {
        Ok(())
    } else {
        Err(e())
    }
}
