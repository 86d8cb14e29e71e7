"""The paper's tracker in GTSAM iSAM2 (bench/gtsam_tracker.py) as a tracker
under test: a real child process, started by `ballrig replay --dut-cmd`,
answering over UDP in real time, scored by the rig from outside. And the
cameras it reads from a session by rosbags (bench/cameras.py) are the ones
ballrig reads."""
import json
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
from cameras import read_cameras  # noqa: E402


def test_cameras_read_by_rosbags_are_ballrigs(ballrig, root, tmp_path):
    session = root / "fixtures/default.mcap"
    export = tmp_path / "tracks.json"
    out = subprocess.run([ballrig, "replay", str(session), "--fast", "--quiet", "--export-tracks", str(export)],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    theirs = {c["id"]: c for c in json.loads(export.read_text())["cameras"]}
    ours = read_cameras(session)
    assert sorted(ours) == sorted(theirs) == list(range(7)), "six ball cameras and the pose camera"
    for cid, c in ours.items():
        t = theirs[cid]
        for k in ("fx", "fy", "cx", "cy", "width", "height"):
            assert c[k] == t[k], (cid, k)
        # The quaternion's round trip through the file: 1e-12 is 5,000
        # times the double's resolution at 1 and far below a pixel.
        for k in ("world_R_camera", "center", "distortion"):
            assert np.allclose(c[k], t[k], rtol=0, atol=1e-12), (cid, k)


def free_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_gtsam_tracker_under_test_is_scored_from_outside_in_real_time(ballrig, root, tmp_path):
    session = tmp_path / "short.mcap"
    subprocess.run([ballrig, "simulate", "--shots", "2", "--seed", "11", "--out", str(session)],
                   check=True, capture_output=True)
    port = free_port()
    results = tmp_path / "gtsam.json"
    cmd = f"{sys.executable} {root / 'bench/gtsam_tracker.py'} --listen 127.0.0.1:{port} --session {session}"
    # A 10 s deadline: how late its answers come is the machine's load (a
    # third of a core beside a busy loop answers hundreds of ms late), so
    # at the default 5 ms what is in force, and the error, is load. At 10 s
    # every answer counts and the error is what it answered. Its lateness
    # is the bench's figure (docs/figures.md), not this test's.
    out = subprocess.run([ballrig, "replay", str(session), "--quiet", "--dut", f"127.0.0.1:{port}",
                          "--budget", "10s", "--dut-cmd", cmd, "--json", str(results)],
                         capture_output=True, text=True, timeout=300)
    r = json.loads(results.read_text())
    log = results.with_suffix(".dut-stderr.log").read_text()
    assert out.returncode == 0, out.stderr + log
    d = r["dut"]
    assert (d["name"], d["ready"], d["malformed"], d["unknown_seq"]) == ("gtsam-isam2", True, {}, 0), d
    assert "SIGTERM" in d["ended"], d
    # Its own account, written on SIGTERM: both shots found, each once.
    own = json.loads(log.strip().splitlines()[-1])
    assert own["counts"]["tracks"] == 2 and own["counts"]["shots"] == 2, own
    # One answer per batch of what had queued while it solved (measured:
    # 137 answers for 2,823 detections): far fewer answers than
    # detections, and the rig counts the rest as never answered.
    assert 0 < d["predictions"] < d["detections_sent"] // 2, d
    assert d["never_answered"] > d["detections_sent"] // 2, d
    # Accuracy from outside, with its stale predictions. Measured here
    # (2 cores, the rest of the suite beside it): first landing stage 2 /
    # 4: 0.084 / 0.018 m, second stage 4: 0.156 m. Bounds: three times
    # that, since how far behind it falls depends on the machine's load;
    # ballrig's own tracker on this session scores 0.055 / 0.009 / 0.020.
    first, second = r["landing_rmse_m"]["first"]["mean"], r["landing_rmse_m"]["second"]["mean"]
    assert first[1] < 0.25 and first[3] < 0.055 and second[3] < 0.47, (first, second)
