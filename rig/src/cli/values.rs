//! Parsers for the command line's numbers: each option is range-checked
//! where it is read, so an absurd value is refused naming the option
//! (clap, exit 2) instead of saturating or wrapping later in a sum.

/// The longest duration any option takes: a day. Sums of a session's
/// times (hours) and such durations stay far inside i64 nanoseconds.
pub const MAX_DURATION_NS: i64 = 86_400_000_000_000;

/// "1ms", "250us", "2.5ms", "1s", "300ns" or plain ns; 0 to a day.
pub fn duration_ns(s: &str) -> Result<i64, String> {
    let s = s.trim();
    let (num, mult) = if let Some(n) = s.strip_suffix("ms") {
        (n, 1e6)
    } else if let Some(n) = s.strip_suffix("us") {
        (n, 1e3)
    } else if let Some(n) = s.strip_suffix("ns") {
        (n, 1.0)
    } else if let Some(n) = s.strip_suffix('s') {
        (n, ballrig_timing::time::NS_PER_S as f64)
    } else {
        (s, 1.0)
    };
    let v: f64 = num
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a duration (e.g. 1ms, 250us)"))?;
    let ns = v * mult;
    if !(0.0..=MAX_DURATION_NS as f64).contains(&ns) {
        return Err(format!("`{s}`: a duration is between 0 and 24 h"));
    }
    Ok(ns.round() as i64)
}

fn number(s: &str) -> Result<f64, String> {
    s.trim()
        .parse::<f64>()
        .map_err(|_| format!("`{s}` is not a number"))
}

/// A number in `lo..=hi` (`open_lo`: above `lo`).
fn within(s: &str, lo: f64, hi: f64, open_lo: bool) -> Result<f64, String> {
    let v = number(s)?;
    let ok = v <= hi && if open_lo { v > lo } else { v >= lo };
    if !ok {
        let l = if open_lo { "above" } else { "from" };
        return Err(format!("`{s}`: {l} {lo} to {hi}"));
    }
    Ok(v)
}

/// A fraction, 0 to 1.
pub fn fraction(s: &str) -> Result<f64, String> {
    within(s, 0.0, 1.0, false)
}

/// A replay speed factor, above 0 to 1000.
pub fn speed(s: &str) -> Result<f64, String> {
    within(s, 0.0, 1000.0, true)
}

/// A frame rate, above 0 to 10 kHz.
pub fn hz(s: &str) -> Result<f64, String> {
    within(s, 0.0, 10_000.0, true)
}

/// Pixel noise std, 0 to 100 px.
pub fn pixels(s: &str) -> Result<f64, String> {
    within(s, 0.0, 100.0, false)
}

/// A prior's rotation std, above 0 to 180 degrees.
pub fn degrees(s: &str) -> Result<f64, String> {
    within(s, 0.0, 180.0, true)
}

/// A prior's position std, above 0 to 100 m.
pub fn metres(s: &str) -> Result<f64, String> {
    within(s, 0.0, 100.0, true)
}

/// A height, -100 to 100 m.
pub fn height_m(s: &str) -> Result<f64, String> {
    let v = number(s)?;
    if !(-100.0..=100.0).contains(&v) {
        return Err(format!("`{s}`: from -100 to 100 m"));
    }
    Ok(v)
}

/// A relative std or tolerance, above 0 to 10.
pub fn relative(s: &str) -> Result<f64, String> {
    within(s, 0.0, 10.0, true)
}

/// Seconds, 0 to a day.
pub fn seconds(s: &str) -> Result<f64, String> {
    within(s, 0.0, MAX_DURATION_NS as f64 / 1e9, false)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_past_a_day_and_numbers_out_of_range_are_refused() {
        assert_eq!(duration_ns("1ms"), Ok(1_000_000));
        assert_eq!(duration_ns("2.5us"), Ok(2_500));
        assert!(duration_ns("24h").is_err(), "no hours suffix");
        assert_eq!(duration_ns("86400s"), Ok(MAX_DURATION_NS));
        for bad in [
            "1e300s",
            "86401s",
            "-1ms",
            "NaN",
            "inf",
            "1 parsec",
            "9223372036854775807",
        ] {
            assert!(duration_ns(bad).is_err(), "{bad}");
        }
        assert!(fraction("1.0").is_ok() && fraction("1.01").is_err() && fraction("NaN").is_err());
        assert!(speed("0").is_err() && speed("1e300").is_err() && speed("2").is_ok());
        assert!(hz("140").is_ok() && hz("inf").is_err());
        assert!(relative("0.1").is_ok() && relative("-0.1").is_err());
    }
}
