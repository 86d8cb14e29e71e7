#!/usr/bin/env python3
"""Does tract (ballrig's inference) run what train.py's ONNX export writes?

  target/training-venv/bin/python training/check_export.py [--ballrig PATH] [--session S]

The model of train.py, with random weights (seed 0), exported as train.py
exports it; `ballrig label SESSION --predict MODEL` runs it in tract on the
session's pose windows, and its raw outputs are compared with PyTorch's on
the same windows. Prints the largest difference; exit 1 above 1e-4 (the
bound tests/interop/test_tcn_onnxruntime.py holds onnxruntime to).
"""
import argparse
import json
import pathlib
import subprocess
import sys
import tempfile

import numpy as np
import torch

sys.path.insert(0, str(pathlib.Path(__file__).parent))
from train import CHANNELS, WINDOW, SpinTCN, export  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--ballrig", default=str(ROOT / "target/release/ballrig"))
    ap.add_argument("--session", default=str(ROOT / "fixtures/default.mcap"))
    ap.add_argument("--torchscript", action="store_true", help="the deprecated TorchScript exporter instead")
    a = ap.parse_args()
    torch.manual_seed(0)
    model = SpinTCN().eval()
    tmp = pathlib.Path(tempfile.mkdtemp())
    onnx = tmp / "m.onnx"
    export(model, onnx, dynamo=not a.torchscript)
    # The committed model's metadata, for the input normalisation tract applies.
    meta = json.loads((ROOT / "fixtures/models/spin_tcn.json").read_text())
    (tmp / "m.json").write_text(json.dumps(meta))
    r = subprocess.run([a.ballrig, "label", a.session, "--out", str(tmp / "ds"), "--predict", str(onnx)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        print(f"tract could not run the export: {r.stderr.strip()}")
        return 1
    d = np.load(tmp / "ds/dataset.npz")
    mean = np.array(meta["input_mean"], np.float32)[None, :, None]
    std = np.array(meta["input_std"], np.float32)[None, :, None]
    x = torch.from_numpy(((d["windows"] - mean) / std).astype(np.float32))
    assert x.shape[1:] == (CHANNELS, WINDOW)
    with torch.no_grad():
        ref = model(x).numpy()
    diff = float(np.abs(ref - d["tcn_raw"]).max())
    print(f"{len(x)} windows: tract vs PyTorch, largest raw difference {diff:.2e} "
          f"(outputs spread {float(ref.std(axis=0).min()):.2e})")
    return 0 if diff < 1e-4 else 1


if __name__ == "__main__":
    sys.exit(main())
