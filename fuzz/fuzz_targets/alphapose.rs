//! AlphaPose's result file and the frame-times file, as
//! `ballrig import alphapose` reads them. The input is split at the first
//! NUL: frame times before it, the results JSON after.
#![no_main]
use libfuzzer_sys::fuzz_target;
use rig::session::alphapose::{parse, FrameTimes};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let (times, results) = text.split_once('\0').unwrap_or(("0\n1\n2\n", text));
    let Ok(ft) = FrameTimes::parse(times, "times") else {
        return;
    };
    if let Ok((ok, refused)) = parse(results, "results.json", &ft, 6) {
        let _ = (ok.len(), refused.len());
    }
});
