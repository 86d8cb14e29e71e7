"""Trains the TCN spin prior on datasets written by `ballrig label`.

A temporal convolutional network (Bai, Kolter and Koltun 2018): residual
blocks of two dilated causal convolutions (kernel 3, dilations 1..16, so the
receptive field, 125 frames, covers the 100-frame window), ReLU, dropout;
the last time step's features regress the 3D spin (Hz, world frame).

Causal padding is an explicit ConstantPad1d, so the exported graph has only
constant Pad nodes (tract refuses the others). The split is 80:20 by a
fixed seed over the training datasets' shots; `--test` datasets (other
simulator seeds) are held out entirely and evaluated once at the end.

    python training/train.py --data DIR [DIR...] --test DIR [DIR...] \
        --out fixtures/models/spin_tcn.onnx
"""

import argparse
import json
import pathlib
import sys
import time


def parse_args():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", nargs="+", required=True)
    ap.add_argument("--test", nargs="*", default=[])
    ap.add_argument("--out", required=True)
    ap.add_argument("--epochs", type=int, default=200)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--width", type=int, default=32)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--noise", type=float, default=0.05)
    ap.add_argument("--weight-decay", type=float, default=1e-3)
    # A diagnostic, simulated data only: train (and validate) on /truth/spin
    # instead of the labels, to see how much of the error the labels carry.
    ap.add_argument("--target", choices=["labels", "truth"], default="labels")
    # The prior's std over the validation RMSE; 2 was chosen by replaying
    # the held-out sessions (seeds 201-202) with 1, 1.5, 2 and 2.5 (training/README.md).
    ap.add_argument("--prior-sigma-scale", type=float, default=2.0)
    return ap.parse_args()


if __name__ == "__main__":
    # The outputs are checked before torch loads (seconds): a refused --out
    # costs nothing and writes nothing.
    ARGS = parse_args()
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "clients/python"))
    from ballrig_paths import Refused, check_outputs

    out = pathlib.Path(ARGS.out)
    try:
        check_outputs([("--out", out), ("--out's metadata", out.with_suffix(".json"))],
                      [("--data dataset", d) for d in ARGS.data] + [("--test dataset", d) for d in ARGS.test])
    except Refused as e:
        sys.exit(f"train.py: {e}")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from torch import nn  # noqa: E402

WINDOW, CHANNELS = 100, 6


class Block(nn.Module):
    def __init__(self, cin, cout, dilation, dropout):
        super().__init__()
        pad = 2 * dilation
        self.net = nn.Sequential(
            nn.ConstantPad1d((pad, 0), 0.0),
            nn.Conv1d(cin, cout, 3, dilation=dilation),
            nn.ReLU(),
            nn.Dropout(dropout),
            nn.ConstantPad1d((pad, 0), 0.0),
            nn.Conv1d(cout, cout, 3, dilation=dilation),
            nn.ReLU(),
            nn.Dropout(dropout),
        )
        self.skip = nn.Conv1d(cin, cout, 1) if cin != cout else nn.Identity()

    def forward(self, x):
        return torch.relu(self.net(x) + self.skip(x))


class SpinTCN(nn.Module):
    def __init__(self, width=32, levels=5, dropout=0.2):
        super().__init__()
        blocks, cin = [], CHANNELS
        for i in range(levels):
            blocks.append(Block(cin, width, 2**i, dropout))
            cin = width
        self.tcn = nn.Sequential(*blocks)
        self.head = nn.Linear(width, 3)

    def forward(self, x):
        return self.head(self.tcn(x)[:, :, -1])


def load(dirs):
    parts = [np.load(pathlib.Path(d) / "dataset.npz") for d in dirs]
    metas = [json.loads((pathlib.Path(d) / "dataset.json").read_text()) for d in dirs]
    x = np.concatenate([p["windows"] for p in parts]).astype(np.float32)
    y = np.concatenate([p["labels_hz"] for p in parts]).astype(np.float32)
    truth = np.concatenate([p["truth_hz"] for p in parts]).astype(np.float32)
    heading = np.concatenate([p["heading"] for p in parts]).astype(np.float32)
    profiles = []
    for p, m in zip(parts, metas):
        profiles += [m["profiles"][i] for i in p["profile"]]
    return x, y, truth, heading, np.array(profiles)


def turn(v, heading):
    """Rotates spin vectors about z by heading (shot frame -> world)."""
    c, s = np.cos(heading), np.sin(heading)
    out = v.copy()
    out[:, 0] = c * v[:, 0] - s * v[:, 1]
    out[:, 1] = s * v[:, 0] + c * v[:, 1]
    return out


def rmse(pred, y):
    """RMSE of the spin vector (Hz) and per component."""
    e = pred - y
    return float(np.sqrt((e**2).sum(1).mean())), np.sqrt((e**2).mean(0)).tolist()


def pearson(pred, y):
    """Pearson R of all components together, and per component."""
    per = [float(np.corrcoef(pred[:, k], y[:, k])[0, 1]) for k in range(3)]
    return float(np.corrcoef(pred.ravel(), y.ravel())[0, 1]), per


def evaluate(model, x, y, norm, profiles, heading):
    """Metrics in the world frame: the shot-frame output turned by the
    ball's heading, as the replay does with the track's."""
    model.eval()
    with torch.no_grad():
        pred = model(torch.from_numpy((x - norm[0]) / norm[1])).numpy() * norm[2]
    pred = turn(pred, heading)
    out = {"n": int(len(x))}
    out["rmse_hz"], out["rmse_hz_per_component"] = rmse(pred, y)
    out["pearson_r"], out["pearson_r_per_component"] = pearson(pred, y)
    out["by_profile"] = {}
    for p in sorted(set(profiles)):
        m = profiles == p
        r, _ = rmse(pred[m], y[m])
        pr, _ = pearson(pred[m], y[m])
        out["by_profile"][p] = {"n": int(m.sum()), "rmse_hz": r, "pearson_r": pr}
    return out, pred


def export(model, path, dynamo=True):
    """The ONNX file ballrig loads (tract): one (1, 6, 100) window in, the
    raw spin out. `training/check_export.py` checks that tract runs what
    this writes and agrees with PyTorch."""
    torch.onnx.export(
        model,
        (torch.zeros(1, CHANNELS, WINDOW),),
        str(path),
        input_names=["window"],
        output_names=["spin"],
        opset_version=18,
        dynamo=dynamo,
        external_data=False,
    )


def main(args):
    torch.manual_seed(args.seed)
    torch.set_num_threads(2)
    started = time.time()

    x, y, truth, heading, profiles = load(args.data)
    if args.target == "truth":
        keep = ~np.isnan(truth).any(1)
        x, y, heading, profiles = x[keep], truth[keep], heading[keep], profiles[keep]
    # Targets in the shot's frame: the topspin axis turns with the shot's
    # direction, which the hitter's pose does not show but the track does.
    y_shot = turn(y, -heading)
    rng = np.random.default_rng(args.seed)
    order = rng.permutation(len(x))
    cut = int(0.8 * len(x))
    tr, va = order[:cut], order[cut:]
    mean = x[tr].mean(axis=(0, 2)).astype(np.float32)
    std = x[tr].std(axis=(0, 2)).astype(np.float32) + 1e-6
    scale = float(np.sqrt((y_shot[tr] ** 2).mean()))
    norm = (mean[None, :, None], std[None, :, None], scale)

    model = SpinTCN(width=args.width)
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, args.epochs)
    xt = torch.from_numpy((x[tr] - norm[0]) / norm[1])
    yt = torch.from_numpy(y_shot[tr] / scale)
    best, best_state = float("inf"), None
    for epoch in range(args.epochs):
        model.train()
        perm = torch.randperm(len(xt))
        for i in range(0, len(xt), 64):
            b = perm[i : i + 64]
            xb = xt[b]
            if args.noise > 0:
                # Keypoint noise on top of AlphaPose's (in normalised units).
                xb = xb + args.noise * torch.randn_like(xb)
            loss = nn.functional.mse_loss(model(xb), yt[b])
            opt.zero_grad()
            loss.backward()
            opt.step()
        sched.step()
        val, _ = evaluate(model, x[va], y[va], norm, profiles[va], heading[va])
        if val["rmse_hz"] < best:
            best = val["rmse_hz"]
            best_state = {k: v.clone() for k, v in model.state_dict().items()}
        if epoch % 20 == 0 or epoch == args.epochs - 1:
            print(f"epoch {epoch}: validation RMSE {val['rmse_hz']:.2f} Hz", flush=True)
    model.load_state_dict(best_state)
    train_m, _ = evaluate(model, x[tr], y[tr], norm, profiles[tr], heading[tr])
    val_m, _ = evaluate(model, x[va], y[va], norm, profiles[va], heading[va])
    report = {"train": train_m, "validation": val_m}
    if args.test:
        tx, ty, ttruth, th, tp = load(args.test)
        report["test_vs_labels"], pred = evaluate(model, tx, ty, norm, tp, th)
        have = ~np.isnan(ttruth).any(1)
        if have.any():
            r, per = rmse(pred[have], ttruth[have])
            report["test_vs_truth"] = {"n": int(have.sum()), "rmse_hz": r, "rmse_hz_per_component": per}

    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    model.eval()
    export(model, out)
    meta = {
        "format": "ballrig_spin_tcn",
        "window": WINDOW,
        "channels": CHANNELS,
        "input": "right shoulder, elbow, wrist (x, y) relative to the hip centre, in torso lengths, y up; channels first",
        "input_mean": mean.tolist(),
        "input_std": std.tolist(),
        "output": "spin, Hz, world frame, times output_scale_hz",
        "output_scale_hz": scale,
        "output_frame": "shot",
        "default_heading_rad": float(np.arctan2(np.sin(heading[tr]).mean(), np.cos(heading[tr]).mean())),
        "validation_rmse_hz": val_m["rmse_hz"],
        "validation_rmse_hz_per_component": val_m["rmse_hz_per_component"],
        "prior_sigma_scale": args.prior_sigma_scale,
        "report": report,
        "training": {
            "data": args.data,
            "test": args.test,
            "epochs": args.epochs,
            "seed": args.seed,
            "width": args.width,
            "lr": args.lr,
            "noise": args.noise,
            "weight_decay": args.weight_decay,
            "target": args.target,
            "split": "80:20 by seed over the training shots",
            "seconds": round(time.time() - started, 1),
            "torch": torch.__version__,
        },
    }
    out.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n")
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main(ARGS)
