#!/usr/bin/env python3
"""The paper's tracker, GTSAM iSAM2 in Python, as a tracker under test:
it speaks the wire contract (docs/protocol.md) and finds, starts, gates,
splits and ends its tracks itself, as the published tracker must.

  python bench/gtsam_tracker.py --listen HOST:PORT --session SESSION
      [--model bench/model.json] [--spin-sigma-hz 30]

  ballrig replay SESSION --dut 127.0.0.1:9920 \\
      --dut-cmd "python bench/gtsam_tracker.py --listen 127.0.0.1:9920 --session SESSION"

The graph is bench/ballgraph.py's (ballrig's factors and noise, the model of
bench/model.json); the cameras are read from the session's /tf_static and
camera_info (bench/cameras.py), as any tracker outside ballrig reads them.
Its own parts, written from their definitions and not from ballrig's code:
- a track starts from a RANSAC ballistic fit (three rays, gravity known) to
  the last 80 ms of detections, at least 8 inliers within 6 px;
- a detection is gated by its reprojection against the newest state carried
  forward (12 px, widened by 200 px per second of session time the state
  was carried since the last solve: a batch's later detections are checked
  against an older solve);
- a detection stamped before the newest state is dropped (the chain is in
  stamp order, as the paper's code);
- a bounce is a new spin segment where the carried state reaches the court
  descending (the bounce factor between the two states around it);
- a track ends at a shot event, a 150 ms gap, 30 gated in a row, past
  |x| 15 m or 0.3 s after its second bounce.

Real time: it drains every datagram waiting, adds them all, runs one
iSAM2 update and answers once, naming the newest detection of that batch
(the rig counts the others as never answered). It says nothing else: its
cost is what the rig measures. On SIGTERM it writes its own per-update
times and counts to stderr.
"""
import argparse
import importlib.metadata
import json
import math
import signal
import socket
import sys
import time
from collections import deque
from pathlib import Path

import numpy as np
import gtsam
from gtsam.symbol_shorthand import L, V, W

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "clients/python"))
import ballrig_wire as wire  # noqa: E402
from ballgraph import (Model, add_cameras, bounce_factor, camera_pose, calibration,  # noqa: E402
                       motion_factor, predict_landings, projection_factor, skew)
from cameras import read_cameras  # noqa: E402

NAME, VERSION = "gtsam-isam2", importlib.metadata.version("gtsam")

INIT_BUFFER_S, INIT_PX, INIT_MIN, INIT_TRIALS = 0.08, 6.0, 8, 24
SPEED = (3.0, 80.0)
GATE_PX, GATE_PX_PER_S = 12.0, 200.0
GAP_END_S, MAX_GATED, END_X, AFTER_SECOND_S = 0.15, 30, 15.0, 0.3
INIT_ITERATIONS = 8


class Cam:
    def __init__(self, c):
        self.id = c["id"]
        self.raw = c
        self.cal = calibration(c)
        self.pose = camera_pose(c)
        self.camera = gtsam.PinholeCameraCal3DS2(self.pose, self.cal)
        self.R = np.array(c["world_R_camera"]).reshape(3, 3)
        self.C = np.array(c["center"])

    def ray(self, u, v):
        x = self.cal.calibrate(np.array([u, v]))
        d = self.R @ np.array([x[0], x[1], 1.0])
        return d / np.linalg.norm(d)

    def error_px(self, p, u, v):
        try:
            return float(np.linalg.norm(self.camera.project(p) - np.array([u, v])))
        except RuntimeError:  # behind the camera
            return math.inf


class Det:
    __slots__ = ("seq", "t", "cam", "u", "v")

    def __init__(self, seq, t, cam, u, v):
        self.seq, self.t, self.cam, self.u, self.v = seq, t, cam, u, v


def fit_ballistic(dets, cams, g, t0):
    """(p0, v0) at t0 of p(t) = p0 + v0 tau - g tau^2 / 2 through the rays:
    (p(t) - C) x d = 0, two independent equations per ray."""
    A, b = [], []
    gv = np.array([0.0, 0.0, -g])
    for d in dets:
        c = cams[d.cam]
        S = skew(c.ray(d.u, d.v))
        tau = d.t - t0
        A.append(np.hstack([S, S * tau]))
        b.append(S @ (c.C - 0.5 * gv * tau * tau))
    x, *_ = np.linalg.lstsq(np.vstack(A), np.concatenate(b), rcond=None)
    return x[:3], x[3:]


def at(fit, g, t):
    t0, p0, v0 = fit
    tau = t - t0
    gv = np.array([0.0, 0.0, -g])
    return p0 + v0 * tau + 0.5 * gv * tau * tau, v0 + gv * tau


def search(buffer, cams, g, rng):
    """A ballistic fit with its inliers among the buffered detections, or None."""
    dets = list(buffer)
    if len(dets) < INIT_MIN or len({d.cam for d in dets}) < 2:
        return None
    best = None
    t0 = dets[0].t
    for _ in range(INIT_TRIALS):
        pick = [dets[i] for i in rng.choice(len(dets), 3, replace=False)]
        if len({d.cam for d in pick}) < 2:
            continue
        p0, v0 = fit_ballistic(pick, cams, g, t0)
        if not SPEED[0] <= np.linalg.norm(v0) <= SPEED[1]:
            continue
        fit = (t0, p0, v0)
        inl = [d for d in dets if cams[d.cam].error_px(at(fit, g, d.t)[0], d.u, d.v) < INIT_PX]
        if best is None or len(inl) > len(best[1]):
            best = (fit, inl)
    if best is None or len(best[1]) < INIT_MIN:
        return None
    inl = best[1]
    p0, v0 = fit_ballistic(inl, cams, g, t0)
    fit = (t0, p0, v0)
    inl = [d for d in dets if cams[d.cam].error_px(at(fit, g, d.t)[0], d.u, d.v) < INIT_PX]
    if len(inl) < INIT_MIN or len({d.cam for d in inl}) < 2:
        return None
    return fit, sorted(inl, key=lambda d: d.t)


class Track:
    """One flight in one iSAM2: a state per detection, a spin per segment."""

    def __init__(self, m, cams, fit, dets, spin_sigma):
        self.m, self.cams = m, cams
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(0.1)
        params.relinearizeSkip = 10
        self.isam = gtsam.ISAM2(params)
        self.graph, self.values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        self.cals = add_cameras(self.graph, self.values, [c.raw for c in cams.values()])
        self.k, self.seg = -1, 0
        self.bounce_before = {}  # segment -> the state before its bounce
        self.bounce_t = {}
        self.gated_run = 0
        l0, v0 = at(fit, m.gravity, dets[0].t)
        w0 = np.zeros(3)
        self.values.insert(W(0), w0)
        self.graph.add(gtsam.PriorFactorPoint3(L(0), l0, gtsam.noiseModel.Isotropic.Sigma(3, 0.5)))
        self.graph.add(gtsam.PriorFactorPoint3(V(0), v0, gtsam.noiseModel.Isotropic.Sigma(3, 5.0)))
        self.graph.add(gtsam.PriorFactorPoint3(W(0), w0, gtsam.noiseModel.Isotropic.Sigma(3, spin_sigma)))
        self.last = None  # (t, l, v, w) of the newest state
        for d in dets:
            self.add(d, at(fit, m.gravity, d.t))
        self.isam.update(self.graph, self.values)
        for _ in range(INIT_ITERATIONS - 1):
            self.isam.update(force_relinearize=True)
        self.graph, self.values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        self.read()

    def carry(self, t):
        """The newest state carried to t (one RK2 step), and whether it
        reached the court descending on the way."""
        t1, l1, v1, w = self.last
        dt = t - t1
        a1 = self.m.acceleration(v1, w)
        vm = v1 + a1 * dt / 2
        a2 = self.m.acceleration(vm, w)
        l, v = l1 + vm * dt, v1 + a2 * dt
        bounced = l1[2] > self.m.contact_z and l[2] <= self.m.contact_z and v[2] < 0
        return l, v, bounced

    def add(self, d, state=None):
        """Adds detection d's state and factors (no solve)."""
        m = self.m
        self.k += 1
        k = self.k
        if state is not None:  # at the start: the fit's state
            l, v = state
            bounced = False
            w = self.last[3] if self.last else np.zeros(3)
        else:
            l, v, bounced = self.carry(d.t)
            w = self.last[3]
        if self.last is not None:
            t1, l1, v1, w1 = self.last
            dt = d.t - t1
            if bounced:
                dvv, dvw, dwv, dww = m.bounce_mats()
                tau = m.time_to_contact(l1, v1, dt)
                vc = v1 + m.acceleration(v1, w1) * tau
                v, w = dvv @ vc + dvw @ w1, dwv @ vc + dww @ w1
                l = l1 + v1 * tau + v * (dt - tau)
                self.values.insert(W(self.seg + 1), w)
                self.graph.add(bounce_factor(m, k - 1, k, self.seg, max(dt, 0.0)))
                self.bounce_before[self.seg] = k - 1
                self.bounce_t[self.seg] = t1 + tau
                self.seg += 1
            else:
                self.graph.add(motion_factor(m, k - 1, k, self.seg, dt))
        self.values.insert(L(k), l)
        self.values.insert(V(k), v)
        self.graph.add(projection_factor(m, self.cams[d.cam].raw, self.cals[d.cam], d.u, d.v, k))
        self.last = (d.t, l, v, w)

    def gate(self, d):
        """Within the gate, which widens with the time the newest state was
        carried since the last solve."""
        l, _, _ = self.carry(d.t)
        return self.cams[d.cam].error_px(l, d.u, d.v) <= GATE_PX + GATE_PX_PER_S * (d.t - self.solved_t)

    def solve(self):
        self.isam.update(self.graph, self.values)
        self.graph, self.values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        return self.read()

    def read(self):
        """The newest state from the solve; its time."""
        k, est = self.k, self.isam.calculateEstimatePoint3
        self.last = (self.last[0], est(L(k)), est(V(k)), est(W(self.seg)))
        self.solved_t = self.last[0]
        return self.solved_t

    def prediction(self, seq):
        m = self.m
        t, l, v, w = self.last
        seen = []
        for s in range(self.seg):
            b = self.bounce_before[s]
            lb, vb = self.isam.calculateEstimatePoint3(L(b)), self.isam.calculateEstimatePoint3(V(b))
            tau = m.time_to_contact(lb, vb, 1.0)
            p = lb + vb * tau
            seen.append((p[0], p[1], m.contact_z, self.bounce_t[s]))
        both = (seen + predict_landings(m, l, v, w, t))[:2]
        return wire.Prediction(seq=seq, t=t, p=tuple(l), v=tuple(v), w=tuple(w), first=both[0],
                               second=both[1], first_observed=len(seen) > 0, second_observed=len(seen) > 1,
                               bounces=min(self.seg, 255))


class Tracker:
    def __init__(self, m, cams, spin_sigma):
        self.m, self.cams, self.spin_sigma = m, cams, spin_sigma
        self.track = None
        self.buffer = deque()
        self.shot_start = -math.inf
        self.quiet_since = None
        self.rng = np.random.default_rng(0)
        self.epoch = None
        self.seen = set()
        self.count = {"detections": 0, "duplicates": 0, "late": 0, "gated": 0, "tracks": 0, "shots": 0,
                      "poses": 0, "malformed": 0, "unknown_camera": 0}

    def secs(self, ns):
        if self.epoch is None:
            self.epoch = ns
        return (ns - self.epoch) * 1e-9

    def end(self, quiet_at=None):
        self.track = None
        self.buffer.clear()
        self.quiet_since = quiet_at

    def shot(self, s):
        self.count["shots"] += 1
        self.end()
        self.shot_start = self.secs(s.contact_ns)

    def feed(self, d):
        """One detection; True when it changed the track (a solve is due)."""
        self.count["detections"] += 1
        if d.cam not in self.cams:
            self.count["unknown_camera"] += 1
            return False
        if d.t < self.shot_start:
            self.count["late"] += 1
            return False
        if self.quiet_since is not None:
            if d.t - self.quiet_since <= GAP_END_S:
                self.quiet_since = max(d.t, self.quiet_since)
                return False
            self.quiet_since = None
        tr = self.track
        if tr is not None:
            newest = tr.last[0]
            if d.t - newest > GAP_END_S:
                self.end()
            elif d.t <= newest:
                self.count["late"] += 1
                return False
            elif not tr.gate(d):
                self.count["gated"] += 1
                tr.gated_run += 1
                if tr.gated_run > MAX_GATED:
                    self.end()
                return False
            else:
                tr.gated_run = 0
                tr.add(d)
                return True
        self.buffer.append(d)
        while self.buffer and d.t - self.buffer[0].t > INIT_BUFFER_S:
            self.buffer.popleft()
        found = search(self.buffer, self.cams, self.m.gravity, self.rng)
        if found is None:
            return False
        self.track = Track(self.m, self.cams, found[0], found[1], self.spin_sigma)
        self.count["tracks"] += 1
        self.buffer.clear()
        return False  # solved at its start

    def after_solve(self):
        tr = self.track
        if tr is None:
            return
        t, l = tr.last[0], tr.last[1]
        second = tr.bounce_t.get(1)
        if abs(l[0]) > END_X or (second is not None and t > second + AFTER_SECOND_S):
            self.end(quiet_at=t)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--listen", required=True, help="HOST:PORT to receive the rig's datagrams on")
    ap.add_argument("--session", required=True, help="the session whose cameras to read")
    ap.add_argument("--model", default=str(HERE / "model.json"))
    ap.add_argument("--spin-sigma-hz", type=float, default=30.0,
                    help="the spin prior on W_0: zero mean, this sigma (ballrig's --spin-prior none)")
    a = ap.parse_args()
    try:
        m = Model(json.load(open(a.model)))
        cams = {cid: Cam(c) for cid, c in read_cameras(a.session).items()}
    except (OSError, ValueError, KeyError, AssertionError) as e:
        sys.exit(f"gtsam_tracker: {e!r}")
    tracker = Tracker(m, cams, a.spin_sigma_hz * 2 * math.pi)
    host, port = a.listen.rsplit(":", 1)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.bind((host, int(port)))
    greeted = set()
    times, batches = [], []

    def report(*_):
        xs = sorted(times)
        q = (lambda f: xs[min(len(xs) - 1, int(f * len(xs)))] * 1e6) if xs else (lambda f: 0.0)
        print(json.dumps({"tracker": NAME, "counts": tracker.count, "updates": len(xs),
                          "update_us": {"p50": q(0.5), "p99": q(0.99), "max": q(1.0)},
                          "batch_mean": sum(batches) / len(batches) if batches else 0.0}), file=sys.stderr, flush=True)
        sys.exit(0)

    signal.signal(signal.SIGTERM, report)
    signal.signal(signal.SIGINT, report)
    print(f"{NAME} listening on {a.listen}", flush=True)
    while True:
        sock.setblocking(True)
        got = [sock.recvfrom(2048)]
        sock.setblocking(False)
        while True:
            try:
                got.append(sock.recvfrom(2048))
            except BlockingIOError:
                break
        t0 = time.perf_counter()
        changed, newest, reply_to, fed = False, None, None, 0
        for data, addr in got:
            if addr not in greeted:
                greeted.add(addr)
                sock.sendto(wire.encode_hello(NAME, VERSION), addr)
            try:
                msg = wire.decode(data)
            except wire.WireError as e:
                tracker.count["malformed"] += 1
                print(f"datagram from {addr}: {e}", file=sys.stderr)
                continue
            if isinstance(msg, wire.Shot):
                tracker.shot(msg)
            elif isinstance(msg, wire.Pose):
                tracker.count["poses"] += 1
            elif msg.seq in tracker.seen:
                tracker.count["duplicates"] += 1
            else:
                tracker.seen.add(msg.seq)
                d = Det(msg.seq, tracker.secs(msg.stamp_ns), msg.camera, msg.u, msg.v)
                changed |= tracker.feed(d)
                newest = d.seq if newest is None else max(newest, d.seq)
                reply_to, fed = addr, fed + 1
        if newest is None:
            continue
        if changed and tracker.track is not None:
            tracker.track.solve()
            tracker.after_solve()
        if tracker.track is not None:
            p = tracker.track.prediction(newest)
        else:
            p = wire.Prediction(seq=newest, no_track=True)
        times.append(time.perf_counter() - t0)
        batches.append(fed)
        sock.sendto(wire.encode_prediction(p), reply_to)


if __name__ == "__main__":
    main()
