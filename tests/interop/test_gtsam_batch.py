"""One fixture shot solved in batch by GTSAM's Levenberg-Marquardt and by
ballrig's batch smoother, from the same start with the same factors and
noise: they must agree (L within 1 mm, V within 1 cm/s, W within 0.1 Hz)."""
import json
import subprocess
import sys

import numpy as np
import gtsam
from gtsam.symbol_shorthand import L, V, W

from conftest import ROOT

sys.path.insert(0, str(ROOT / "bench"))
from ballgraph import HZ, batch_graph  # noqa: E402


def test_gtsam_lm_agrees_with_ballrig_batch(ballrig, root, tmp_path):
    export = tmp_path / "tracks.json"
    out = subprocess.run([ballrig, "replay", str(root / "fixtures/default.mcap"), "--fast", "--export-tracks", str(export)],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    doc = json.loads(export.read_text())
    tracks = [t for t in doc["tracks"] if len(t["nodes"]) > 200 and t["batch"]]
    assert len(tracks) >= 18
    # The shortest long track keeps the Python factors quick.
    track = min(tracks, key=lambda t: len(t["nodes"]))
    graph, values, m = batch_graph(doc["model"], doc["cameras"], track)
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(200)
    params.setRelativeErrorTol(1e-14)
    params.setAbsoluteErrorTol(1e-14)
    result = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()

    ours = track["batch"]
    dl = max(np.linalg.norm(result.atPoint3(L(k)) - np.array(x[:3])) for k, x in enumerate(ours["x"]))
    dv = max(np.linalg.norm(result.atPoint3(V(k)) - np.array(x[3:])) for k, x in enumerate(ours["x"]))
    segs = track["nodes"][-1]["seg"] + 1
    dw = max(np.linalg.norm(result.atPoint3(W(s)) - np.array(ours["spins"][s])) / HZ for s in range(segs))
    print(f"{len(track['nodes'])} states, {segs} segments: max |dL| {dl*1e3:.4f} mm, |dV| {dv*1e2:.4f} cm/s, |dW| {dw:.5f} Hz;"
          f" GTSAM error {graph.error(result):.3f}, ballrig cost {ours['cost']:.3f}")
    assert dl < 1e-3 and dv < 1e-2 and dw < 0.1
