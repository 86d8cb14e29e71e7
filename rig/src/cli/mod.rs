//! The subcommands of the `ballrig` binary, one file each.

pub mod info;
pub mod replay;
pub mod serve;
pub mod simulate;
