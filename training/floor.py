#!/usr/bin/env python3
"""How well could any pose model predict these labels? (simulated data only)

  python training/floor.py target/tcn/train-a ... [--contact-hz 2.0]

The labels are the spin the estimator's model needs for each flight (the
iterated batch smoother), not /truth/spin: they absorb the truth model's
per-shot lift scale, side force, spin decay and drag that the estimator's
model does not have. A pose model can at best know the truth spin, less
the contact's own randomness, which no pose shows (the simulator adds
N(0, --contact-hz) per component, rig/src/sim/shots.rs). So, per profile:

- labels vs truth: RMSE of the spin vector, Hz;
- oracle: the labels predicted from the true spin by the best quadratic map
  (least squares, 5-fold cross-validated), RMSE, Hz; what is left is what
  the truth does not tell;
- floor: sqrt(oracle^2 + |A|_F^2 contact^2), A the map's linear part, the
  contact noise carried through it: an estimate of the error of a model
  that knew the swing exactly. Compare the TCN's validation RMSE with it.
"""
import argparse

import numpy as np

from train import load  # the dataset reader the training uses


def features(t):
    """Quadratic features of the true spin (Hz)."""
    cols = [np.ones(len(t))] + [t[:, i] for i in range(3)]
    cols += [t[:, i] * t[:, j] for i in range(3) for j in range(i, 3)]
    return np.stack(cols, 1)


def oracle(truth, labels, folds=5, seed=7):
    """Cross-validated residuals of labels ~ quadratic(truth), and the
    linear part of the map fitted on everything."""
    n = len(truth)
    order = np.random.default_rng(seed).permutation(n)
    resid = np.zeros_like(labels)
    for k in range(folds):
        test = order[k::folds]
        train = np.setdiff1d(order, test)
        coef, *_ = np.linalg.lstsq(features(truth[train]), labels[train], rcond=None)
        resid[test] = labels[test] - features(truth[test]) @ coef
    # The linear part: the Jacobian of the map at the data's mean spin.
    coef, *_ = np.linalg.lstsq(features(truth), labels, rcond=None)
    m = truth.mean(0)
    jac = coef[1:4].T.copy()
    k = 4
    for i in range(3):
        for j in range(i, 3):
            jac[:, i] += coef[k] * m[j]
            jac[:, j] += coef[k] * m[i]
            k += 1
    return resid, jac


def rmse(e):
    return float(np.sqrt((e**2).sum(1).mean()))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("data", nargs="+")
    ap.add_argument("--contact-hz", type=float, default=2.0)
    a = ap.parse_args()
    _, labels, truth, _, profiles = load(a.data)
    print(f"{'profile':12} {'n':>5} {'labels-truth':>13} {'oracle':>7} {'floor':>6}  (Hz, spin vector RMSE)")
    groups = [(p, profiles == p) for p in sorted(set(profiles))] + [("all", np.ones(len(profiles), bool))]
    for name, m in groups:
        resid, jac = oracle(truth[m], labels[m])
        floor = np.sqrt(rmse(resid) ** 2 + (jac**2).sum() * a.contact_hz**2)
        print(f"{name:12} {int(m.sum()):5d} {rmse(labels[m] - truth[m]):13.2f} {rmse(resid):7.2f} {floor:6.2f}")


if __name__ == "__main__":
    main()
