//! Results files (`report`, `gate`, `report merge`): one that reads has
//! every figure within its range, and the report's tables and plots are
//! made from it in bounded time and memory (a results file once made the
//! report hang, growing past 855 MB).
#![no_main]
use libfuzzer_sys::fuzz_target;
use std::collections::BTreeMap;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(r) = rig::report::read_results(std::path::Path::new("fuzz.json"), text) else {
        return;
    };
    let runs = BTreeMap::from([("a".to_string(), r.clone())]);
    let old = BTreeMap::from([("a".to_string(), r)]);
    let base = rig::report::Baseline::of(&runs, &old, 0.1);
    let md = rig::report::markdown(&runs, &base);
    let html = rig::report::html(&runs, &base);
    assert!(md.len() < 64 << 20 && html.len() < 64 << 20);
});
