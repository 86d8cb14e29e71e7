#!/usr/bin/env python3
"""Behaviour unchanged, shown: the same 33 deterministic replays by two
binaries, their outputs compared wall-clock fields aside.

    python3 scripts/behaviour.py run BIN OUT    # 33 fast replays into OUT
    python3 scripts/behaviour.py compare A B    # exit 1 where they differ

The runs: every estimator and spin prior on both committed fixtures and a
simulated session (27), the variants of the graph (grip bounce, court held
fixed), and the imported real recording (../shared's mcf4ball where present,
else the committed slice of it) calibrated by `ballrig calibrate`, with fg,
EKF, AEKF and the graph's hindsight truth. Each run keeps its results JSON,
its per-detection trace and its estimates MCAP.

The sessions are made by BIN into OUT/sessions unless that folder is
there already: copy one run's in to replay the very same sessions.

Left out of the comparison, as the machine's speed sets them: a results
file's wall-clock fields, a trace's compute times, and in the estimates MCAP
each message's log time (when the estimate was stated; messages compared
in the order written). Everything else must be the same byte for byte. `compare`
reads MCAP with the `mcap` package (the interop venv's python has it).
"""
import hashlib
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# What a results file holds that the machine's speed, not the tracker, sets.
WALL_CLOCK = {"speed_x", "wall_s", "work_us", "latency_us", "latency_cdf_us",
              "max_rss_kb", "deadline_misses"}


def sessions(bin_, out):
    """The sessions replayed: (stem, path); made once per OUT."""
    s = out / "sessions"
    s.mkdir(parents=True, exist_ok=True)
    sim = s / "sim.mcap"
    if not sim.exists():
        subprocess.run([bin_, "simulate", "--seed", "5", "--shots", "6", "--out", str(sim)],
                       check=True, stdout=subprocess.DEVNULL)
    shared = ROOT.parent / "shared/data/mcf4ball-2023-03-13"
    rec = shared if shared.exists() else ROOT / "fixtures/mcf4ball-slice"
    imported, calibrated = s / "mcf4ball-raw.mcap", s / "mcf4ball.mcap"
    if not calibrated.exists():
        subprocess.run([bin_, "import", "csv", str(rec / "detections.csv"), "--calibration",
                        str(rec / "calibration"), "--format", "mcf4ball", "--out", str(imported)],
                       check=True, stdout=subprocess.DEVNULL)
        subprocess.run([bin_, "calibrate", str(imported), "--out", str(calibrated)],
                       check=True, stdout=subprocess.DEVNULL)
    return {
        "default": ROOT / "fixtures/default.mcap",
        "heavy-spin": ROOT / "fixtures/heavy-spin.mcap",
        "sim": sim,
        "mcf4ball": calibrated,
    }


def runs():
    """(name, session stem, flags): 33 of them."""
    out = []
    for stem in ("default", "heavy-spin", "sim"):
        for est in ("fg", "ekf", "aekf"):
            for prior in ("none", "tcn", "label"):
                out.append((f"{stem}.{est}.{prior}", stem,
                            ["--estimator", est, "--spin-prior", prior]))
    out.append(("default.fg.grip", "default", ["--bounce", "grip"]))
    out.append(("default.fg.court-fixed", "default", ["--court", "fixed"]))
    for est in ("fg", "ekf", "aekf"):
        out.append((f"mcf4ball.{est}", "mcf4ball", ["--estimator", est]))
    out.append(("mcf4ball.fg.hindsight", "mcf4ball", ["--truth", "hindsight"]))
    return out


def run(bin_, out):
    out.mkdir(parents=True, exist_ok=True)
    sess = sessions(bin_, out)
    for name, stem, flags in runs():
        cmd = [bin_, "replay", str(sess[stem]), "--fast", "--quiet", *flags,
               "--json", str(out / f"{name}.json"), "--trace", str(out / f"{name}.trace"),
               "--out", str(out / f"{name}.mcap")]
        r = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        if r.returncode not in (0, 1):
            sys.exit(f"{name}: exit {r.returncode}: {r.stderr.strip()}")
        print(name, flush=True)


def results_of(p):
    r = json.loads(p.read_text())
    r.pop("session", None)  # where OUT is, not what was replayed
    if isinstance(r.get("tcn"), dict):
        r["tcn"] = {k: v for k, v in r["tcn"].items() if not k.startswith("inference_us")}
    return {k: v for k, v in r.items() if k not in WALL_CLOCK}


def trace_of(p):
    h = hashlib.sha256()
    with p.open() as f:
        for line in f:
            d = json.loads(line)
            d.pop("compute_ns", None)
            h.update(json.dumps(d, sort_keys=True).encode())
    return h.hexdigest()


def estimates_of(p):
    from mcap.reader import make_reader

    h = hashlib.sha256()
    with p.open("rb") as f:
        for _, ch, m in make_reader(f).iter_messages(log_time_order=False):
            h.update(ch.topic.encode())
            h.update(m.data)
    return h.hexdigest()


def compare(a, b):
    differ = []
    for name, _, _ in runs():
        if results_of(a / f"{name}.json") != results_of(b / f"{name}.json"):
            differ.append(f"{name}.json")
        if trace_of(a / f"{name}.trace") != trace_of(b / f"{name}.trace"):
            differ.append(f"{name}.trace")
        if estimates_of(a / f"{name}.mcap") != estimates_of(b / f"{name}.mcap"):
            differ.append(f"{name}.mcap")
    n = len(runs())
    if differ:
        print(f"{len(differ)} of {3 * n} outputs differ: " + ", ".join(differ))
        return 1
    print(f"{n} runs, {3 * n} outputs (results, traces, estimates): identical")
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "run":
        run(sys.argv[2], Path(sys.argv[3]).resolve())
    elif len(sys.argv) == 4 and sys.argv[1] == "compare":
        sys.exit(compare(Path(sys.argv[2]), Path(sys.argv[3])))
    else:
        sys.exit(__doc__)
