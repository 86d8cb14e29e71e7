//! The subcommands of the `ballrig` binary, one file each.

pub mod calibrate;
pub mod gate;
pub mod import;
pub mod info;
pub mod label;
pub mod replay;
pub mod report;
pub mod serve;
pub mod simulate;
