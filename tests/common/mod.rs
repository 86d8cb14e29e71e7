//! Helpers the end-to-end tests share.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

pub fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_ballrig")
}

/// A path in this test process's own folder under the temp dir.
pub fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ballrig-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// A short simulated session (2 shots, ~9 s), made once.
pub fn short() -> &'static Path {
    static P: OnceLock<PathBuf> = OnceLock::new();
    P.get_or_init(|| {
        let p = tmp("short.mcap");
        let ok = Command::new(bin())
            .args(["simulate", "--shots", "2", "--seed", "11", "--out"])
            .arg(&p)
            .status()
            .unwrap();
        assert!(ok.success());
        p
    })
}
