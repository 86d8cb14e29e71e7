"""The report's paired per-shot deltas, recomputed from the two results
files by numpy (its own resampling, not ballrig's): the same shots paired,
the same mean change, and a 95 % interval that agrees within Monte Carlo
error."""
import json
import subprocess

import numpy as np


def replay(ballrig, root, out, *extra):
    subprocess.run([ballrig, "replay", "--fast", "--quiet", "--json", str(out), *extra,
                    str(root / "fixtures/default.mcap")], check=True, capture_output=True)


def per_shot(path, w, s):
    r = json.load(open(path))
    return {d["shot"]: d["rmse_by_stage"][w][s] for d in r["shots_detail"]
            if d["rmse_by_stage"][w][s] is not None}


def test_paired_intervals_agree_with_numpy(ballrig, root, tmp_path):
    base, now, out = tmp_path / "base", tmp_path / "now", tmp_path / "out"
    base.mkdir()
    now.mkdir()
    replay(ballrig, root, base / "fg.json")
    replay(ballrig, root, now / "fg.json", "--loss", "0.3", "--net-seed", "7")
    subprocess.run([ballrig, "report", "--results", str(now), "--baseline", str(base), "--out", str(out)],
                   capture_output=True)
    rows = {}
    for line in open(out / "report.md"):
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 8 and cells[1].startswith("landing_") and ".." in cells[5]:
            lo, hi = (float(x) for x in cells[5].split(".."))
            rows[cells[1]] = (int(cells[2]), float(cells[4]), lo, hi)
    assert len(rows) >= 6, rows
    rng = np.random.default_rng(0)
    for metric, (n, mean, lo, hi) in rows.items():
        which, stage = metric[len("landing_"):-len("_m")].split("_stage")
        w, s = ("first", "second").index(which), int(stage) - 1
        a, b = per_shot(base / "fg.json", w, s), per_shot(now / "fg.json", w, s)
        d = np.array([b[k] - a[k] for k in sorted(a) if k in b])
        assert len(d) == n, metric
        assert abs(d.mean() - mean) < 1e-4, (metric, d.mean(), mean)
        means = d[rng.integers(0, n, size=(20000, n))].mean(axis=1)
        nlo, nhi = np.percentile(means, [2.5, 97.5])
        slack = max(0.15 * (nhi - nlo), 2e-4)
        assert abs(nlo - lo) < slack and abs(nhi - hi) < slack, (metric, (lo, hi), (nlo, nhi))
