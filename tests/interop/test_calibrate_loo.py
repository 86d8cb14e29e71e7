"""An independent leave-one-out check of `ballrig calibrate` on the real
recording: written here from the definition in numpy, sharing no code with
the Rust one. The cameras come from the calibrated session's /tf_static and
camera_info (rosbags), projected with ROS's plumb_bob model written out
below; each scored detection (calibrate's --residuals file names which, and
carries their pixels and times) is compared with the ball fitted to the
other cameras' rays within 20 ms (a ballistic arc, gravity known, rays
undistorted here), reprojected."""
import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
from cameras import read_cameras  # noqa: E402

G = 9.81
WINDOW_S = 0.020


class Cam:
    def __init__(self, c):
        self.R = np.array(c["world_R_camera"]).reshape(3, 3)
        self.C = np.array(c["center"])
        self.f = np.array([c["fx"], c["fy"]])
        self.c = np.array([c["cx"], c["cy"]])
        self.k1, self.k2, self.p1, self.p2, self.k3 = c["distortion"]

    def distort(self, a, b):
        r2 = a * a + b * b
        radial = 1 + self.k1 * r2 + self.k2 * r2 ** 2 + self.k3 * r2 ** 3
        return (a * radial + 2 * self.p1 * a * b + self.p2 * (r2 + 2 * a * a),
                b * radial + self.p1 * (r2 + 2 * b * b) + 2 * self.p2 * a * b)

    def project(self, p):
        x = self.R.T @ (p - self.C)
        xd, yd = self.distort(x[0] / x[2], x[1] / x[2])
        return self.f * np.array([xd, yd]) + self.c

    def ray(self, u, v):
        """Unit direction of pixel (u, v) in the world: the distortion
        inverted by Newton's method (a numeric Jacobian; strong radial
        terms, as the lfg cameras' k3, defeat fixed-point iteration near
        the image's edges)."""
        xd, yd = (np.array([u, v]) - self.c) / self.f
        x, h = np.array([xd, yd]), 1e-7
        for _ in range(30):
            f = np.array(self.distort(*x)) - [xd, yd]
            j = np.column_stack([(np.array(self.distort(x[0] + h, x[1])) - self.distort(*x)) / h,
                                 (np.array(self.distort(x[0], x[1] + h)) - self.distort(*x)) / h])
            x = x - np.linalg.solve(j, f)
        d = self.R @ np.array([x[0], x[1], 1.0])
        return d / np.linalg.norm(d)


def fit(cam, C, d, t, t0):
    """(l0, v0) of p(t) = l0 + v0 tau - g tau^2 / 2 z with each ray's point
    on it (rays: camera ids, centres, unit directions, times as arrays)."""
    tau = t - t0
    P = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
    A = np.concatenate([P, P * tau[:, None, None]], axis=2)
    g = np.zeros_like(C)
    g[:, 2] = -0.5 * G * tau * tau
    rhs = np.einsum("nij,nj->ni", P, C - g)
    x = np.linalg.solve(np.einsum("nki,nkj->ij", A, A), np.einsum("nki,nk->i", A, rhs))
    return x[:3], x[3:]


def robust_fit(cam, C, d, t, t0):
    """The fit, rays further than max(3 x their median, 2 cm) from it
    dropped three times over: the other cameras' detections near t may
    include false positives, which no tracker has told apart here."""
    keep = np.ones(len(t), bool)
    for _ in range(4):
        if len(set(cam[keep])) < 2 or keep.sum() < 3:
            return None
        l0, v0 = fit(cam[keep], C[keep], d[keep], t[keep], t0)
        if _ == 3:
            return l0
        tau = t - t0
        p = l0[None] + v0[None] * tau[:, None]
        p[:, 2] -= 0.5 * G * tau * tau
        o = p - C
        dist = np.linalg.norm(o - d * np.einsum("ni,ni->n", d, o)[:, None], axis=1)
        keep = dist <= max(3 * np.median(dist[keep]), 0.02)


def independent_loo(session, residuals_csv):
    cams = {cid: Cam(c) for cid, c in read_cameras(session).items()}
    rows = list(csv.DictReader(open(residuals_csv)))
    dets = [(int(r["camera"]), float(r["t_s"]), float(r["u"]), float(r["v"])) for r in rows]
    dets.sort(key=lambda x: x[1])
    cam = np.array([d[0] for d in dets])
    ts = np.array([d[1] for d in dets])
    C = np.array([cams[c].C for c in cam])
    dirs = np.array([cams[c].ray(u, v) for c, _, u, v in dets])
    per = {}
    for i, (c, t, u, v) in enumerate(dets):
        lo, hi = np.searchsorted(ts, t - WINDOW_S), np.searchsorted(ts, t + WINDOW_S, side="right")
        other = np.arange(lo, hi)
        other = other[cam[other] != c]
        p = robust_fit(cam[other], C[other], dirs[other], ts[other], t)
        if p is None:
            continue
        per.setdefault(c, []).append(float(np.linalg.norm(cams[c].project(p) - np.array([u, v]))))
    return {c: (float(np.median(v)), float(np.quantile(v, 0.9)), len(v)) for c, v in per.items()}


def calibrate_and_check(ballrig, session, tmp_path):
    """`ballrig calibrate SESSION` with no options (its residuals and
    report kept): the report, and each camera's leave-one-out by this
    check."""
    cal, res, rep = tmp_path / "cal.mcap", tmp_path / "residuals.csv", tmp_path / "report.json"
    out = subprocess.run([ballrig, "calibrate", str(session), "--out", str(cal), "--residuals", str(res),
                          "--json", str(rep)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return json.loads(rep.read_text()), independent_loo(cal, res)


@pytest.mark.shared
def test_calibrate_without_options_on_the_real_recording_by_an_independent_check(ballrig, shared_data, tmp_path):
    rec = shared_data / "mcf4ball-2023-03-13"
    assert (rec / "detections.csv").exists(), f"{rec}/detections.csv is missing"
    real = tmp_path / "real.mcap"
    subprocess.run([ballrig, "import", "csv", str(rec / "detections.csv"), "--calibration", str(rec / "calibration"),
                    "--format", "mcf4ball", "--out", str(real)], check=True, capture_output=True)
    report, ours = calibrate_and_check(ballrig, real, tmp_path)
    print(json.dumps({"independent": ours, "bundle": report["bundle"]}, indent=1))
    for c in range(6):
        theirs = report["cameras"][f"camera_{c}"]["after"]
        median, p90, n = ours[c]
        # The two agree within 0.1 px (the bound): they differ in
        # which other rays each fit takes (calibrate's: the tracked
        # flight's; here: every scored detection near t, robustly).
        assert abs(median - theirs["median"]) < 0.1, (c, ours[c], theirs)
        assert n > 0.9 * theirs["n"], (c, ours[c], theirs)
        # The one command's result, by this check: every camera's median
        # <= 1.3 px and p90 <= 3 px (the targets).
        assert median <= 1.3 and p90 <= 3.0, (c, ours[c])
    # The recorded world is tilted 2.1 deg from the court the bounces show,
    # far beyond what they resolve: the first pass turns the world to it.
    # In the levelled world the tilt left (0.02 deg) is within the bounces'
    # noise and the world is not turned again.
    assert report["passes"][0]["levelled_deg"] > 1.0, report["passes"]
    assert report["plane_tilt_levelled"] is False, report["plane_tilt_sigmas"]
    # The rig's horizontal position and heading come from the cameras that
    # agree with the record, and the report names them.
    assert len(report["gauge"]["held_by"]) >= 3, report["gauge"]


@pytest.mark.shared
def test_calibrate_on_lfg_training_recordings_by_the_same_independent_check(ballrig, shared_data, tmp_path):
    """The lfg corpus's three cameras, calibrated on six recordings of its
    training split (fixtures/lfg-split.toml) merged into one session, no
    options: each camera's leave-one-out median by this check within 0.1 px
    of calibrate's own, and under 2 px (measured here: 1.18, 1.60, 0.97 px)."""
    import tomllib

    corpus = shared_data / "lfg-tennis-2024-07"
    split = tomllib.loads((Path(__file__).resolve().parents[2] / "fixtures/lfg-split.toml").read_text())
    recs = [str(corpus / "detections" / f"{n}_clean.json") for n in split["training"][:6]]
    train = tmp_path / "train.mcap"
    subprocess.run([ballrig, "import", "lfg", *recs, "--calibration", str(corpus / "calibration"), "--merge",
                    "--out", str(train)], check=True, capture_output=True)
    report, ours = calibrate_and_check(ballrig, train, tmp_path)
    print(json.dumps({"independent": ours}, indent=1))
    for c in (1, 2, 3):
        theirs = report["cameras"][f"camera_{c}"]["after"]
        median, p90, n = ours[c]
        assert abs(median - theirs["median"]) < 0.1, (c, ours[c], theirs)
        assert n > 0.9 * theirs["n"], (c, ours[c], theirs)
        assert median < 2.0, (c, ours[c])
