"""A corpus on a real Ray cluster (clients/python/ray_corpus.py): a head and
a second node, started here with `ray start`, one task per shard running
the ballrig binary; a worker killed mid-shard. The merged folder must be
the same corpus run on one machine without Ray: every cell's results file
identical but for its wall-clock fields."""
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

DRIVER = Path(__file__).resolve().parents[2] / "clients/python/ray_corpus.py"
RAY = Path(sys.executable).parent / "ray"
# What a fast replay measures of the machine, not of the session.
WALL_CLOCK = {"speed_x", "wall_s", "work_us", "latency_us", "latency_cdf_us", "max_rss_kb"}


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def cells(folder):
    out = {}
    for p in sorted(Path(folder).glob("*.json")):
        r = json.loads(p.read_text())
        out[p.name] = {k: v for k, v in r.items() if k not in WALL_CLOCK}
    return out


def children_running(args_part):
    """Pids of processes whose command line holds `args_part`, with their parents."""
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        if args_part in cmd:
            found.append((int(d.name), ppid))
    return found


@pytest.fixture(scope="module")
def corpus(ballrig, tmp_path_factory):
    root = tmp_path_factory.mktemp("corpus")
    (root / "sessions").mkdir()
    for seed in range(1, 13):
        subprocess.run([ballrig, "simulate", "--shots", "3", "--seed", str(seed), "--out",
                        str(root / "sessions" / f"s{seed:02}.mcap")], check=True, capture_output=True)
    c = root / "corpus.toml"
    c.write_text('[[sessions]]\npath = "sessions/s*.mcap"\nkind = "simulated"\n\n'
                 '[[run]]\nname = "fg"\n\n[[run]]\nname = "ekf"\nestimator = "ekf"\n')
    return c


@pytest.fixture()
def cluster(tmp_path):
    # Token authentication, Ray's default: one token for the head, the
    # node and the driver, never written to the home folder.
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0", RAY_AUTH_MODE="token",
               RAY_AUTH_TOKEN=secrets.token_hex(32))
    port = free_port()
    tmp = Path("/tmp") / f"ray-{port}"
    head = subprocess.run([RAY, "start", "--head", "--port", str(port), "--num-cpus", "1",
                           "--include-dashboard=false", "--disable-usage-stats",
                           "--temp-dir", str(tmp)], env=env, capture_output=True, text=True, timeout=120)
    assert head.returncode == 0, head.stderr
    try:
        node = subprocess.run([RAY, "start", "--address", f"127.0.0.1:{port}", "--num-cpus", "1"],
                              env=env, capture_output=True, text=True, timeout=120)
        assert node.returncode == 0, node.stderr
        yield f"127.0.0.1:{port}", env
    finally:
        subprocess.run([RAY, "stop", "--force"], env=env, capture_output=True, timeout=120)
        shutil.rmtree(tmp, ignore_errors=True)


def test_a_corpus_on_two_ray_nodes_with_a_worker_killed_is_the_one_machine_run(
        ballrig, corpus, cluster, tmp_path):
    address, env = cluster
    plan = json.loads(subprocess.run([ballrig, "corpus", "plan", str(corpus), "--json"],
                                     capture_output=True, text=True, check=True).stdout)
    assert len(plan) == 24 and len({c["cell"] for c in plan}) == 24
    one = tmp_path / "one"
    r = subprocess.run([ballrig, "corpus", "run", str(corpus), "--results", str(one)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "24 cells: 24 replayed" in r.stdout, r.stdout
    # Run again: every cell is done, nothing replayed.
    again = subprocess.run([ballrig, "corpus", "run", str(corpus), "--results", str(one)],
                           capture_output=True, text=True, timeout=600)
    assert "24 cells: 0 replayed, 24 already done" in again.stdout, again.stdout

    work, merged = tmp_path / "work", tmp_path / "merged"
    driver = subprocess.Popen([sys.executable, DRIVER, "--address", address, "--ballrig", ballrig,
                               "--corpus", str(corpus), "--shards", "4", "--work", str(work),
                               "--out", str(merged)], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True)
    # The Ray worker running shard 2, killed while its ballrig runs: Ray
    # retries the task; the retry finishes what is left.
    killed = None
    deadline = time.monotonic() + 120
    while killed is None and time.monotonic() < deadline and driver.poll() is None:
        for pid, ppid in children_running("corpus run"):
            if f"--shard 2/4" in Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode():
                os.kill(ppid, signal.SIGKILL)
                killed = ppid
                break
        time.sleep(0.005)
    out, err = driver.communicate(timeout=600)
    assert driver.returncode == 0, err[-3000:]
    assert killed is not None, "never saw shard 2 running"
    report = json.loads(out.strip().splitlines()[-1])
    assert report["attempts"]["2"] >= 2, report
    assert report["merged"].endswith(": 24 runs"), report
    ray_cells, one_cells = cells(merged), cells(one)
    assert sorted(ray_cells) == sorted(one_cells) and len(one_cells) == 24
    for name in one_cells:
        assert ray_cells[name] == one_cells[name], name
    # The shards' folders hold each cell once, none in two.
    per_shard = [set(p.name for p in (work / f"shard-{i}").glob("*.json")) for i in range(1, 5)]
    assert sum(len(s) for s in per_shard) == 24 and len(set().union(*per_shard)) == 24
