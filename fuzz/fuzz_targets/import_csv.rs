//! `ballrig import csv`'s parsers: the detections CSV (either format) and
//! the generic calibration JSON. Any bytes give rows and the numbers of
//! the lines refused, or an error naming the file; never a panic or a
//! hang, and every row kept is within the ranges the session holds.
#![no_main]
use libfuzzer_sys::fuzz_target;
use rig::cli::import::{generic_cameras_from, parse_csv, CsvFormat};
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    for format in [CsvFormat::Generic, CsvFormat::Mcf4ball] {
        let (rows, bad) = parse_csv(&text, format);
        assert!(rows.len() + bad.len() <= text.lines().count());
        for (t, camera, u, v) in rows {
            assert!(t >= 0 && camera < 255 && u.is_finite() && v.is_finite());
        }
    }
    let _ = generic_cameras_from(&text, Path::new("fuzz.json"));
});
