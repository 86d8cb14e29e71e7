//! Whole session files: open (summary or linear fallback) and read every
//! record; every problem must be reported, never panic or hang.
#![no_main]
use libfuzzer_sys::fuzz_target;
use rig::session::SessionReader;
use std::io::Write;

fuzz_target!(|data: &[u8]| {
    // The reader takes a path: a per-process file on tmpfs.
    let path = std::env::temp_dir().join(format!("ballrig-fuzz-{}.mcap", std::process::id()));
    std::fs::File::create(&path).unwrap().write_all(data).unwrap();
    if let Ok(mut r) = SessionReader::open(&path) {
        let mut n = 0u64;
        while r.next().is_some() {
            n += 1;
        }
        let _ = (n, r.problems.total(), r.cameras());
    }
});
