//! JUnit XML for CI servers: one testsuite, one testcase per check.
//!
//! What GitHub's and GitLab's JUnit readers use: a testcase's `classname`
//! (the run) and `name` (`run.check`, stable when a limit is edited, so a
//! server's history of the check survives), its `time`, the failure's text
//! inside `<failure>` (GitLab shows only that), the limit and the
//! measurement in the message and in `<properties>`, and the gate's
//! summary table in the suite's `<system-out>`.

use super::checks::Check;
use std::collections::BTreeMap;
use std::fmt::Write;

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// What one gate run wrote: its checks, the runs that could not run (with
/// why), each run's wall time (s) and the summary the gate printed.
pub struct Report<'a> {
    pub profile: &'a str,
    pub checks: &'a [Check],
    pub errors: &'a [(String, String)],
    pub seconds: &'a BTreeMap<String, f64>,
    pub summary: &'a str,
}

pub fn render(r: &Report) -> String {
    let failures = r.checks.iter().filter(|c| !c.pass).count();
    let tests = r.checks.len() + r.errors.len();
    let total: f64 = r.seconds.values().sum();
    let mut s = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let _ = writeln!(
        s,
        "<testsuites name=\"ballrig gate\" tests=\"{tests}\" failures=\"{failures}\" errors=\"{}\" time=\"{total:.3}\">",
        r.errors.len()
    );
    let _ = writeln!(
        s,
        "  <testsuite name=\"ballrig gate ({})\" tests=\"{tests}\" failures=\"{failures}\" errors=\"{}\" time=\"{total:.3}\">",
        esc(r.profile),
        r.errors.len()
    );
    // A run's time is shared by its checks, so the suite's sum is the gate's.
    let mut per_run: BTreeMap<&str, usize> = BTreeMap::new();
    for c in r.checks {
        *per_run.entry(c.run.as_str()).or_default() += 1;
    }
    for c in r.checks {
        let time = r.seconds.get(&c.run).copied().unwrap_or(0.0) / per_run[c.run.as_str()] as f64;
        let measured = c
            .measured
            .map(|m| format!("measured {m}"))
            .unwrap_or_else(|| "not measured".into());
        let message = format!("{measured}, limit {} {}", c.op, c.limit);
        let _ = writeln!(
            s,
            "    <testcase classname=\"{}\" name=\"{}\" time=\"{time:.3}\">",
            esc(&c.run),
            esc(&format!("{}.{}", c.run, c.name))
        );
        let _ = writeln!(
            s,
            "      <properties><property name=\"limit\" value=\"{}\"/><property name=\"op\" value=\"{}\"/><property name=\"measured\" value=\"{}\"/></properties>",
            c.limit,
            esc(c.op),
            c.measured.map(|m| m.to_string()).unwrap_or_default()
        );
        if !c.pass {
            let _ = writeln!(
                s,
                "      <failure message=\"{}\" type=\"limit\">{}: {}</failure>",
                esc(&message),
                esc(&format!("{}.{}", c.run, c.name)),
                esc(&message)
            );
        }
        s.push_str("    </testcase>\n");
    }
    for (run, e) in r.errors {
        let time = r.seconds.get(run).copied().unwrap_or(0.0);
        let _ = writeln!(
            s,
            "    <testcase classname=\"{0}\" name=\"{0}.run\" time=\"{time:.3}\">\n      <error message=\"{1}\" type=\"could not run\">{1}</error>\n    </testcase>",
            esc(run),
            esc(e)
        );
    }
    let _ = writeln!(s, "    <system-out>{}</system-out>", esc(r.summary));
    s.push_str("  </testsuite>\n</testsuites>\n");
    s
}
