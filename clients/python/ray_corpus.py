"""A corpus on a Ray cluster: one task per shard, each running the ballrig
binary on its worker (`ballrig corpus run CORPUS --shard i/n`), then
`ballrig report merge` over the shards' folders.

    python ray_corpus.py --address HEAD:PORT --ballrig BIN --corpus CORPUS.toml \\
        --shards 4 --work DIR --out MERGED

The cluster's token (Ray's token authentication) comes from the environment
as for any Ray client (RAY_AUTH_TOKEN, RAY_AUTH_TOKEN_PATH or ~/.ray/auth_token).
The shards' folders are under --work, which every node must see (one
machine, or a shared volume, as the Kubernetes job's). A worker that dies
mid-task is retried by Ray (`max_retries`); the retry runs the same shard
into the same folder, and `corpus run` skips the cells already done (their
results and key files both there), so no cell is lost or counted twice.
The ballrig process dies with its worker (PR_SET_PDEATHSIG), so a dead
worker leaves nothing writing behind it.

Prints, as JSON, each shard's attempts and the merged folder's cell count.
"""

import argparse
import ctypes
import json
import os
import signal
import subprocess
import sys

import ray

PR_SET_PDEATHSIG = 1


def _die_with_parent():
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


@ray.remote(max_retries=3, retry_exceptions=False)
def run_shard(ballrig, corpus, i, n, folder, attempts_dir):
    # Each attempt leaves a mark, so the driver can say which were retried.
    with open(os.path.join(attempts_dir, f"shard-{i}.attempts"), "a") as f:
        f.write(f"{os.getpid()}\n")
    r = subprocess.run(
        [ballrig, "corpus", "run", corpus, "--shard", f"{i}/{n}", "--results", folder],
        capture_output=True,
        text=True,
        preexec_fn=_die_with_parent,
    )
    if r.returncode != 0:
        raise RuntimeError(f"shard {i}/{n}: exit {r.returncode}: {r.stderr[-2000:]}")
    return {"shard": i, "folder": folder, "summary": r.stdout.strip().splitlines()[-1]}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--address", required=True, help="the Ray head, HOST:PORT")
    ap.add_argument("--ballrig", required=True)
    ap.add_argument("--corpus", required=True)
    ap.add_argument("--shards", type=int, required=True)
    ap.add_argument("--work", required=True, help="a folder every node sees")
    ap.add_argument("--out", required=True, help="the merged results folder")
    a = ap.parse_args()
    work = os.path.abspath(a.work)
    os.makedirs(work, exist_ok=True)
    ray.init(address=a.address, log_to_driver=False)
    refs = [
        run_shard.remote(
            os.path.abspath(a.ballrig),
            os.path.abspath(a.corpus),
            i,
            a.shards,
            os.path.join(work, f"shard-{i}"),
            work,
        )
        for i in range(1, a.shards + 1)
    ]
    done = ray.get(refs)
    folders = [d["folder"] for d in done]
    m = subprocess.run(
        [a.ballrig, "report", "merge", *folders, "--out", a.out],
        capture_output=True,
        text=True,
    )
    if m.returncode != 0:
        sys.exit(f"report merge: exit {m.returncode}: {m.stderr}")
    attempts = {}
    for i in range(1, a.shards + 1):
        with open(os.path.join(work, f"shard-{i}.attempts")) as f:
            attempts[i] = len(f.read().split())
    print(json.dumps({"shards": done, "attempts": attempts, "merged": m.stdout.strip()}))


if __name__ == "__main__":
    main()
