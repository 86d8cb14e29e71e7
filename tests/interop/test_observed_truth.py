"""Observed truth checked by code that shares nothing with it: the session
read by rosbags (bench/cameras.py), detections undistorted and triangulated
in numpy (each detection with every other camera's two frames around it,
interpolated: the rays' nearest point), the low points of each shot's
points, a quadratic per axis through the points either side, the contact
where the two come closest. ballrig's observed truth (`--truth observed`:
its own projection, arcs through the rays) must put each first bounce where
this does, and both near the simulator's /truth/bounce.

Measured on the default fixture: ballrig's and numpy's first bounces within
0.3-2.1 cm of each other (limit 5 cm), numpy's 0.4-5.9 cm from the truth
(limit 7 cm); 20 of 20 shots compared."""
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
from cameras import read_cameras  # noqa: E402


def undistort(cam, u, v):
    """Normalised coordinates of pixels (arrays): plumb_bob inverted by
    Newton's method, a numeric 2x2 Jacobian per pixel."""
    k1, k2, p1, p2, k3 = cam["distortion"]
    xd, yd = (u - cam["cx"]) / cam["fx"], (v - cam["cy"]) / cam["fy"]

    def dist(x, y):
        r2 = x * x + y * y
        rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        return (x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y)

    x, y, h = xd.copy(), yd.copy(), 1e-7
    for _ in range(20):
        fx, fy = dist(x, y)
        ax, ay = dist(x + h, y)
        bx, by = dist(x, y + h)
        j11, j21, j12, j22 = (ax - fx) / h, (ay - fy) / h, (bx - fx) / h, (by - fy) / h
        rx, ry = fx - xd, fy - yd
        det = j11 * j22 - j12 * j21
        x, y = x - (j22 * rx - j12 * ry) / det, y - (j11 * ry - j21 * rx) / det
    return x, y


def read(session):
    cams = read_cameras(session)
    dets, shots = {}, {}
    with AnyReader([Path(session)]) as r:
        conns = [c for c in r.connections if re.fullmatch(r"/camera_\d+/ball", c.topic) or c.topic == "/shots"]
        for conn, _, raw in r.messages(connections=conns):
            m = r.deserialize(raw, conn.msgtype)
            t = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
            if conn.topic == "/shots":
                shots[m.shot_id] = t
            else:
                cid = int(re.fullmatch(r"/camera_(\d+)/ball", conn.topic)[1])
                dets.setdefault(cid, []).append((t, m.u, m.v))
    return cams, dets, shots


def points(cams, dets):
    """A point per detection another camera brackets within 20 ms."""
    rays = {}
    for cid, ds in dets.items():
        c = cams[cid]
        R = np.array(c["world_R_camera"]).reshape(3, 3)
        d = np.array(sorted(ds))
        x, y = undistort(c, d[:, 1], d[:, 2])
        rays[cid] = (np.column_stack([d[:, 0], x, y]), R, np.array(c["center"]))
    out = []
    for a, (da, Ra, ca) in rays.items():
        for t, x, y in da:
            views = [(Ra, ca, x, y)]
            for b, (db, Rb, cb) in rays.items():
                if b == a:
                    continue
                k = np.searchsorted(db[:, 0], t, side="right")
                if k == 0 or k == len(db) or db[k, 0] - db[k - 1, 0] > 0.02:
                    continue
                w = (t - db[k - 1, 0]) / (db[k, 0] - db[k - 1, 0])
                xb, yb = db[k - 1, 1:] + w * (db[k, 1:] - db[k - 1, 1:])
                views.append((Rb, cb, xb, yb))
            if len(views) < 2:
                continue
            A, rhs = np.zeros((3, 3)), np.zeros(3)
            dirs = []
            for R, c, x_, y_ in views:
                d = R @ np.array([x_, y_, 1.0])
                d /= np.linalg.norm(d)
                dirs.append((c, d))
                M = np.eye(3) - np.outer(d, d)
                A += M
                rhs += M @ c
            p = np.linalg.solve(A, rhs)
            # Within 8 px (at f = 1200) of every ray that made it.
            if all(np.linalg.norm((p - c) - d * np.dot(p - c, d)) / max(np.dot(p - c, d), 1e-9) * 1200 < 8
                   for c, d in dirs):
                out.append((t, *p))
    return np.array(sorted(out))


def first_bounce(pts):
    """The first low point near the court with the points rising 5 cm
    either side within 0.12 s, and where the quadratics through the points
    8-120 ms either side come closest."""
    t, z = pts[:, 0], pts[:, 3]
    for i in np.argsort(t):
        if z[i] > 0.3:
            continue
        near = np.abs(t - t[i]) <= 0.06
        if z[near].min() < z[i]:
            continue
        before = (t < t[i]) & (t >= t[i] - 0.12) & (z >= z[i] + 0.05)
        after = (t > t[i]) & (t <= t[i] + 0.12) & (z >= z[i] + 0.05)
        if not before.any() or not after.any():
            continue
        tm = t[i]

        def quad(lo, hi):
            m = (t >= tm + lo) & (t <= tm + hi)
            s = t[m] - tm
            A = np.column_stack([np.ones_like(s), s, s * s])
            c = np.linalg.lstsq(A, pts[m, 1:], rcond=None)[0]
            r = np.linalg.norm(pts[m, 1:] - A @ c, axis=1)
            keep = r <= max(3 * np.sqrt((r ** 2).mean()), 0.02)
            return np.linalg.lstsq(A[keep], pts[m, 1:][keep], rcond=None)[0]

        a, b = quad(-0.12, -0.008), quad(0.008, 0.12)
        ss = np.linspace(-0.03, 0.03, 1201)
        S = np.column_stack([np.ones_like(ss), ss, ss * ss])
        gap = np.linalg.norm(S @ a - S @ b, axis=1)
        k = int(np.argmin(gap))
        return ((S @ a)[k] + (S @ b)[k]) / 2
    return None


def test_observed_first_bounces_agree_with_an_independent_numpy_triangulation(ballrig, root, tmp_path):
    session = root / "fixtures/default.mcap"
    out = tmp_path / "observed.json"
    r = subprocess.run([ballrig, "replay", str(session), "--fast", "--quiet", "--truth", "observed",
                        "--json", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    res = json.load(open(out))
    assert res["truth"] == "observed"
    cams, dets, shots = read(session)
    pts = points(cams, dets)
    truth = {}
    with AnyReader([session]) as reader:
        conns = [c for c in reader.connections if c.topic == "/truth/bounce"]
        for conn, _, raw in reader.messages(connections=conns):
            b = reader.deserialize(raw, conn.msgtype)
            if b.index == 1:
                truth[b.shot_id] = (b.position.x, b.position.y)
    compared = 0
    for s in res["shots_detail"]:
        ours = s["truth"][0]
        if ours is None:
            continue
        k = s["shot"]
        lo = shots[k]
        hi = min([t for t in shots.values() if t > lo], default=math.inf)
        mine = first_bounce(pts[(pts[:, 0] >= lo) & (pts[:, 0] < hi)])
        assert mine is not None, f"shot {k}: numpy finds no first bounce"
        d = math.hypot(mine[0] - ours[0], mine[1] - ours[1])
        assert d < 0.05, f"shot {k}: ballrig {ours}, numpy {mine[:2]}: {d:.3f} m apart"
        dt = math.hypot(mine[0] - truth[k][0], mine[1] - truth[k][1])
        assert dt < 0.07, f"shot {k}: numpy {mine[:2]}, truth {truth[k]}: {dt:.3f} m"
        print(f"shot {k}: ballrig-numpy {d * 100:.1f} cm, numpy-truth {dt * 100:.1f} cm")
        compared += 1
    assert compared >= 18, compared
