//! The gate's budget TOML.
#![no_main]
use libfuzzer_sys::fuzz_target;
use rig::gate::budgets::BudgetFile;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = BudgetFile::parse(std::path::Path::new("fuzz.toml"), text);
    }
});
