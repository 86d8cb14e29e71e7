"""`ballrig gate --junit` read as CI servers read it: with junitparser (what
GitHub's publish-unit-test-result action parses with) and with the plain
element tree GitLab's `artifacts:reports:junit` reader walks (testcase name,
classname, time, the failure's text, system-out)."""
import subprocess
import xml.etree.ElementTree as ET

from junitparser import Error, Failure, JUnitXml


def test_gate_junit_reads_as_ci_servers_read_it(ballrig, root, tmp_path):
    budgets = tmp_path / "b.toml"
    budgets.write_text(f"""
[[run]]
name = "ekf-fast"
session = "{root}/fixtures/default.mcap"
estimator = "ekf"
mode = "fast"
[run.budgets.ci]
rejected_max = 0
# Measured ~0.30 m: this limit fails on purpose.
landing_second_m = [5.0, 4.0, 2.0, 0.01]

[[run]]
name = "missing"
session = "{tmp_path}/nope.mcap"
[run.budgets.ci]
rejected_max = 0
""")
    junit = tmp_path / "gate.xml"
    run = subprocess.run([ballrig, "gate", "--profile", "ci", "--budgets", str(budgets),
                          "--junit", str(junit)], capture_output=True, text=True)
    assert run.returncode == 2, run.stdout + run.stderr  # the missing session

    xml = JUnitXml.fromfile(str(junit))
    cases = [c for suite in xml for c in suite]
    names = {c.name for c in cases}
    assert "ekf-fast.landing_second_stage4_m" in names and "ekf-fast.rejected" in names
    assert "missing.run" in names
    assert all(c.classname in ("ekf-fast", "missing") for c in cases)
    timed = [c for c in cases if c.classname == "ekf-fast"]
    assert all(c.time > 0 for c in timed), [c.time for c in timed]
    failed = [c for c in cases if any(isinstance(r, Failure) for r in c.result)]
    assert [c.name for c in failed] == ["ekf-fast.landing_second_stage4_m"]
    f = failed[0].result[0]
    assert "limit <= 0.01" in f.message and "measured" in f.message
    assert "limit <= 0.01" in f.text  # GitLab shows the text only
    errors = [c for c in cases if any(isinstance(r, Error) for r in c.result)]
    assert [c.name for c in errors] == ["missing.run"] and "nope.mcap" in errors[0].result[0].text

    tree = ET.parse(junit)
    suite = tree.getroot().find("testsuite")
    out = suite.find("system-out").text
    assert "profile ci:" in out and "landing_second_stage4_m" in out
    for case in suite.iter("testcase"):
        assert case.get("name") and case.get("classname") and case.get("time")
        props = {p.get("name"): p.get("value") for p in case.iter("property")}
        if case.get("classname") == "ekf-fast":
            assert set(props) == {"limit", "op", "measured"}, props
            assert float(props["measured"]) >= 0
