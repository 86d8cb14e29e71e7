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


def report_rows(md, run):
    """{metric: (shots, mean change, lo, hi)} of the report's paired rows of `run`
    (None: every run's)."""
    rows = {}
    for line in open(md):
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if (len(cells) == 8 and cells[1].startswith("landing_") and ".." in cells[5]
                and run in (None, cells[0])):
            lo, hi = (float(x) for x in cells[5].split(".."))
            rows[cells[1]] = (int(cells[2]), float(cells[4]), lo, hi)
    assert len(rows) >= 6, rows
    return rows


def agree(rows, pairs):
    """Each row's shots, mean and interval against numpy's resampling of the
    per-shot differences; `pairs` lists (baseline file, now file)."""
    rng = np.random.default_rng(0)
    for metric, (n, mean, lo, hi) in rows.items():
        which, stage = metric[len("landing_"):-len("_m")].split("_stage")
        w, s = ("first", "second").index(which), int(stage) - 1
        d = []
        for base, now in pairs:
            a, b = per_shot(base, w, s), per_shot(now, w, s)
            d += [b[k] - a[k] for k in sorted(a) if k in b]
        d = np.array(d)
        assert len(d) == n, metric
        assert abs(d.mean() - mean) < 1e-4, (metric, d.mean(), mean)
        means = d[rng.integers(0, n, size=(20000, n))].mean(axis=1)
        nlo, nhi = np.percentile(means, [2.5, 97.5])
        slack = max(0.15 * (nhi - nlo), 2e-4)
        assert abs(nlo - lo) < slack and abs(nhi - hi) < slack, (metric, (lo, hi), (nlo, nhi))


def test_paired_intervals_agree_with_numpy(ballrig, root, tmp_path):
    base, now, out = tmp_path / "base", tmp_path / "now", tmp_path / "out"
    base.mkdir()
    now.mkdir()
    replay(ballrig, root, base / "fg.json")
    replay(ballrig, root, now / "fg.json", "--loss", "0.3", "--net-seed", "7")
    subprocess.run([ballrig, "report", "--results", str(now), "--baseline", str(base), "--out", str(out)],
                   capture_output=True)
    agree(report_rows(out / "report.md", None), [(base / "fg.json", now / "fg.json")])


def test_a_corpus_pooled_by_run_agrees_with_numpy(ballrig, root, tmp_path):
    """A corpus's run pooled over its sessions: every session's shots
    paired with themselves (the grip bounce as the baseline release)."""
    sessions = tmp_path / "s"
    sessions.mkdir()
    for seed in ("3", "4"):
        subprocess.run([ballrig, "simulate", "--shots", "6", "--seed", seed,
                        "--out", str(sessions / f"sim{seed}.mcap")], check=True, capture_output=True)
    for tag, bounce in (("now", "slip"), ("base", "grip")):
        (tmp_path / f"{tag}.toml").write_text(
            f'[[sessions]]\npath = "s/*.mcap"\nkind = "simulated"\n\n'
            f'[[run]]\nname = "fg"\nbounce = "{bounce}"\n')
        subprocess.run([ballrig, "corpus", "run", str(tmp_path / f"{tag}.toml"),
                        "--results", str(tmp_path / tag)], check=True, capture_output=True)
    out = tmp_path / "out"
    subprocess.run([ballrig, "report", "--results", str(tmp_path / "now"), "--baseline",
                    str(tmp_path / "base"), "--out", str(out)], capture_output=True)
    rows = report_rows(out / "report.md", "corpus simulated/fg")
    assert any(abs(r[1]) > 1e-3 for r in rows.values()), ("the two bounces score alike", rows)
    cells = ("sim3.fg.json", "sim4.fg.json")
    agree(rows, [(tmp_path / "base" / c, tmp_path / "now" / c) for c in cells])
