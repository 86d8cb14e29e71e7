//! Other tools' recordings into sessions (session-format.md).

pub mod csv;
pub mod lfg;
pub mod yaml;
