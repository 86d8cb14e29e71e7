"""The committed TCN in onnxruntime and in ballrig (tract) on the same pose
windows must agree within 1e-4 (the model's raw output)."""

import json
import os
import pathlib
import subprocess

import numpy as np
import onnxruntime as ort

ROOT = pathlib.Path(__file__).resolve().parents[2]
MODEL = ROOT / "fixtures/models/spin_tcn.onnx"


def test_tract_and_onnxruntime_agree(tmp_path):
    out = tmp_path / "ds"
    subprocess.run(
        [os.environ["BALLRIG_BIN"], "label", str(ROOT / "fixtures/default.mcap"),
         "--out", str(out), "--predict", str(MODEL)],
        check=True, capture_output=True,
    )
    d = np.load(out / "dataset.npz")
    meta = json.loads(MODEL.with_suffix(".json").read_text())
    windows = d["windows"]
    assert len(windows) >= 15, "most of the fixture's shots have a window"
    mean = np.array(meta["input_mean"], np.float32)[None, :, None]
    std = np.array(meta["input_std"], np.float32)[None, :, None]
    sess = ort.InferenceSession(str(MODEL), providers=["CPUExecutionProvider"])
    name = sess.get_inputs()[0].name
    ours = d["tcn_raw"]
    for i, w in enumerate(windows):
        x = ((w[None] - mean) / std).astype(np.float32)
        theirs = sess.run(None, {name: x})[0][0]
        assert np.abs(theirs - ours[i]).max() < 1e-4, (i, theirs, ours[i])
    # Not a constant: the windows differ and so do the outputs.
    assert ours.std(axis=0).min() > 1e-3
    # The Hz output is the raw one scaled as the JSON says.
    np.testing.assert_allclose(d["tcn_hz"], ours * meta["output_scale_hz"], rtol=1e-5)


def test_dataset_reads_in_numpy_as_documented(tmp_path):
    out = tmp_path / "ds"
    subprocess.run(
        [os.environ["BALLRIG_BIN"], "label", str(ROOT / "fixtures/heavy-spin.mcap"), "--out", str(out)],
        check=True, capture_output=True,
    )
    d = np.load(out / "dataset.npz")
    n = len(d["windows"])
    assert d["windows"].shape == (n, 6, 100) and d["windows"].dtype == np.float32
    assert d["labels_hz"].shape == (n, 3) and d["truth_hz"].shape == (n, 3)
    for k in ["profile", "session", "shot_id", "iterations", "heading"]:
        assert d[k].shape == (n,)
    meta = json.loads((out / "dataset.json").read_text())
    assert meta["profiles"] == ["heavy-spin"]
    # Labels by iteration are near the truth (heavy spin: a few Hz).
    err = np.linalg.norm(d["labels_hz"] - d["truth_hz"], axis=1)
    assert np.sqrt((err**2).mean()) < 8.0
    assert (d["iterations"] >= 2).all()
