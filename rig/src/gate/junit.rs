//! JUnit XML for CI: one testsuite, one testcase per check.

use super::checks::Check;
use std::fmt::Write;

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

pub fn render(profile: &str, checks: &[Check], errors: &[(String, String)]) -> String {
    let failures = checks.iter().filter(|c| !c.pass).count();
    let tests = checks.len() + errors.len();
    let mut s = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let _ = writeln!(s, "<testsuites name=\"ballrig gate\" tests=\"{tests}\" failures=\"{failures}\" errors=\"{}\">", errors.len());
    let _ = writeln!(
        s,
        "  <testsuite name=\"ballrig gate ({})\" tests=\"{tests}\" failures=\"{failures}\" errors=\"{}\">",
        esc(profile),
        errors.len()
    );
    for c in checks {
        let name = esc(&format!("{} {} {}", c.name, c.op, c.limit));
        let _ = write!(
            s,
            "    <testcase classname=\"{}\" name=\"{name}\"",
            esc(&c.run)
        );
        if c.pass {
            s.push_str("/>\n");
        } else {
            let m = c
                .measured
                .map(|m| format!("measured {m}"))
                .unwrap_or_else(|| "not measured".into());
            let _ = writeln!(
                s,
                ">\n      <failure message=\"{}\"/>\n    </testcase>",
                esc(&format!("{m}, limit {} {}", c.op, c.limit))
            );
        }
    }
    for (run, e) in errors {
        let _ = writeln!(s, "    <testcase classname=\"{}\" name=\"run\">\n      <error message=\"{}\"/>\n    </testcase>", esc(run), esc(e));
    }
    s.push_str("  </testsuite>\n</testsuites>\n");
    s
}
