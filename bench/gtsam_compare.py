#!/usr/bin/env python3
"""ballrig's factor-graph tracker side by side with GTSAM 4.3 iSAM2 on the
paper's graph, same session, same detections, one run.

  python bench/gtsam_compare.py [SESSION] [--shots N] [--ballrig PATH]
      [--json F] [--only SHOT...] [--dump F]

ballrig replays the session (--fast) and exports its per-detection trace and
its tracks; the detections it used for the first N shots are then fed, in
arrival order, to iSAM2 on the same graph (bench/ballgraph.py: built-in
projection factor, CustomFactors for location, aerodynamic and bounce, the
same noise). Printed: per-detection latency (median, p99, max) for both and
landing RMSE by stage, first and second bounce, for both.

GTSAM's time per detection is isam.update() plus the estimate of the newest
L, V, W (its landing prediction, in Python, is not counted); ballrig's is its
whole update including the landing prediction. The Python landing
prediction is first checked against ballrig's own on ballrig's states (the
trace carries them), so the comparison measures the estimators.
"""
import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import gtsam
from gtsam.symbol_shorthand import L, V, W

sys.path.insert(0, str(Path(__file__).parent))
from ballgraph import Model, add_cameras, bounce_factor, motion_factor, projection_factor  # noqa: E402
from ballgraph import predict  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "clients/python"))
from ballrig_paths import Refused, check_outputs  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def truth_of(session):
    from rosbags.highlevel import AnyReader
    shots, bounces, ends = {}, {}, {}
    with AnyReader([Path(session)]) as r:
        conns = [c for c in r.connections if c.topic in ("/shots", "/truth/bounce", "/truth/ball")]
        # rosbags reads every connection when given none: a session without
        # shot events or truth (a field recording) has nothing to read here.
        for conn, ts, raw in (r.messages(connections=conns) if conns else ()):
            m = r.deserialize(raw, conn.msgtype)
            t = m.header.stamp.sec * 1e9 + m.header.stamp.nanosec
            if conn.topic == "/shots":
                shots[m.shot_id] = t
            elif conn.topic == "/truth/bounce":
                bounces[(m.shot_id, m.index)] = np.array([m.position.x, m.position.y])
            else:
                ends[m.shot_id] = max(ends.get(m.shot_id, 0), t)
    return shots, bounces, ends


def key_of(t, cam):
    """A detection's identity across the trace and the exported tracks."""
    return (round(t, 9), cam)


def run_isam(doc, track, lines, m, dump=None, relin=(0.1, 10), init_iterations=8):
    """Feeds the track's detections to iSAM2; returns, per trace line index,
    the (first, second) landing it states, its per-detection times, how
    many it dropped and the nodes its chain holds.

    The track starts as ballrig's does: at the detection that let ballrig
    start it, with every buffered detection its start used (the track's
    states up to then, in stamp order), solved with as many iterations as
    ballrig's start; from then on one update per detection."""
    cams = doc["cameras"]
    by_id = {c["id"]: c for c in cams}
    nodes = {key_of(n["t"], n["cam"]): n for n in track["nodes"]}
    params = gtsam.ISAM2Params()
    params.setRelinearizeThreshold(relin[0])
    params.relinearizeSkip = relin[1]
    isam = gtsam.ISAM2(params)
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    cals = add_cameras(graph, values, cams)
    times, stated, dropped = [], {}, 0
    st = {"k": -1, "prev": None, "last": None}  # prev: (t, seg, k)
    bounce_nodes = {}  # seg -> k before the bounce
    buffered = set()  # keys of detections that arrived before the track started
    chain = []  # the nodes GTSAM's chain holds, in order

    def add(n):
        """The new state of node n, its motion or bounce factor, its projection."""
        st["k"] += 1
        k = st["k"]
        if st["prev"] is None:
            # The prior on the first state is centred where ballrig's is:
            # the track-start fit, not that state's later estimate.
            x = np.array(track["start_x"])
            values.insert(L(k), x[:3]); values.insert(V(k), x[3:])
            values.insert(W(0), np.array(track["spin_mean"]))
            graph.add(gtsam.PriorFactorPoint3(L(k), x[:3], gtsam.noiseModel.Isotropic.Sigma(3, 0.5)))
            graph.add(gtsam.PriorFactorPoint3(V(k), x[3:], gtsam.noiseModel.Isotropic.Sigma(3, 5.0)))
            graph.add(gtsam.PriorFactorPoint3(W(0), np.array(track["spin_mean"]), gtsam.noiseModel.Isotropic.Sigma(3, track["spin_sigma"])))
            st["last"] = (x[:3], x[3:], np.array(track["spin_mean"]))
        else:
            pt, pseg, pk = st["prev"]
            dt = n["t"] - pt
            l0, v0, w0 = st["last"]
            a = m.accel(v0, w0)[0]
            l1, v1 = l0 + v0 * dt + 0.5 * a * dt * dt, v0 + a * dt
            if n["seg"] > pseg:
                dvv, dvw, dwv, dww = m.bounce_mats()
                v1 = dvv @ v0 + dvw @ w0
                w1 = dwv @ v0 + dww @ w0
                values.insert(W(n["seg"]), w1)
                graph.add(bounce_factor(m, pk, k, pseg, max(dt, 0.0)))
                bounce_nodes[pseg] = pk
                w0 = w1
            else:
                graph.add(motion_factor(m, pk, k, pseg, dt))
            values.insert(L(k), l1); values.insert(V(k), v1)
            st["last"] = (l1, v1, w0)  # the next state's initial value, until a solve
        graph.add(projection_factor(m, by_id[n["cam"]], cals[n["cam"]], n["u"], n["v"], k))
        st["prev"] = (n["t"], n["seg"], k)
        chain.append(n)

    for idx, line in lines:
        key = key_of(line["t"], line["camera"])
        n = nodes.get(key) if line["used"] else None
        if n is None:
            if st["prev"] is None and key in nodes:
                buffered.add(key)
            elif st["last"] is not None:
                stated[idx] = stated.get(idx - 1)
            continue
        if st["prev"] is not None and n["t"] < st["prev"][0]:
            dropped += 1  # GTSAM's chain is in stamp order, as the paper's code
            stated[idx] = stated.get(idx - 1)
            continue
        t0 = time.perf_counter()
        if st["prev"] is None:
            start = sorted((nodes[b] for b in buffered | {key}), key=lambda x: x["t"])
            for b in start:
                add(b)
            isam.update(graph, values)
            for _ in range(init_iterations - 1):
                # Gauss-Newton steps at the start, as ballrig's, relinearizing
                # whatever moved (not only every relinearizeSkip updates).
                isam.update(force_relinearize=True)
        else:
            add(n)
            isam.update(graph, values)
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        k, seg = st["k"], st["prev"][1]
        est = {"l": isam.calculateEstimatePoint3(L(k)), "v": isam.calculateEstimatePoint3(V(k)),
               "w": isam.calculateEstimatePoint3(W(seg))}
        times.append(time.perf_counter() - t0)
        st["last"] = (est["l"], est["v"], est["w"])
        land = predict(m, est["l"], est["v"], est["w"])
        if dump:
            dump.write(json.dumps({"t": st["prev"][0], "p": list(est["l"]), "v": list(est["v"]), "w": list(est["w"]),
                                   "first": None if land[0] is None else list(land[0])}) + "\n")
        seen = []
        for s in range(seg):
            b = bounce_nodes[s]
            lb, vb = isam.calculateEstimatePoint3(L(b)), isam.calculateEstimatePoint3(V(b))
            tau = m.time_to_contact(lb, vb, 1.0)
            seen.append((lb + vb * tau)[:2])
        both = (seen + land)[:2]
        stated[idx] = (both[0], both[1] if len(both) > 1 else None)
    return stated, times, dropped, chain


def shot_of(trace, doc, shots, ends, sid):
    """The trace lines of shot sid (by stamp, between its /shots event and
    its last truth), in arrival order, as (index, line); and its track, or
    None where ballrig tracked none (the shot is then not compared)."""
    epoch = doc["epoch_ns"]  # trace times are seconds from the session's first log time
    lines = [(i, l) for i, l in enumerate(trace) if shots[sid] <= l["t"] * 1e9 + epoch <= ends[sid]]
    span = (min(l["t"] for _, l in lines), max(l["t"] for _, l in lines))
    tracks = [t for t in doc["tracks"] if len(t["nodes"]) > 200]
    return lines, next((t for t in tracks if span[0] - 0.1 <= t["nodes"][0]["t"] <= span[1]), None)


def stage_rmse(errs_per_det):
    n = len(errs_per_det)
    out = []
    for s in range(4):
        part = [e for e in errs_per_det[s * n // 4:(s + 1) * n // 4] if e is not None]
        out.append(math.sqrt(sum(e * e for e in part) / len(part)) if part else None)
    return out


def pct(xs):
    xs = sorted(xs)
    return xs[len(xs) // 2], xs[min(len(xs) - 1, int(0.99 * len(xs)))], xs[-1]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("session", nargs="?", default=str(ROOT / "fixtures/default.mcap"))
    ap.add_argument("--shots", type=int, default=3)
    ap.add_argument("--ballrig", default=str(ROOT / "target/release/ballrig"))
    ap.add_argument("--json", help="also write the per-shot landing RMSE by stage here")
    ap.add_argument("--only", type=int, nargs="*", help="just these shot ids, among the first --shots (a diagnosis)")
    ap.add_argument("--dump", help="write GTSAM's per-detection estimates (JSON lines) here")
    ap.add_argument("--relinearize", type=float, nargs=2, metavar=("THRESHOLD", "SKIP"), default=[0.1, 10],
                    help="iSAM2's relinearization threshold and skip (GTSAM's defaults: 0.1 10)")
    a = ap.parse_args()
    try:
        check_outputs([("--json", a.json), ("--dump", a.dump)],
                      [("session", a.session), ("--ballrig binary", a.ballrig)])
    except Refused as e:
        sys.exit(f"gtsam_compare.py: {e}")
    tmp = Path(tempfile.mkdtemp())
    subprocess.run([a.ballrig, "replay", a.session, "--fast", "--bounce", "grip", "--trace", str(tmp / "trace.jsonl"),
                    "--export-tracks", str(tmp / "tracks.json")], check=True, capture_output=True)
    trace = [json.loads(l) for l in open(tmp / "trace.jsonl")]
    doc = json.load(open(tmp / "tracks.json"))
    m = Model(doc["model"])
    # The Python port of the landing prediction must say what ballrig said
    # from the same state, or the comparison would measure the port.
    ours = [(predict(m, np.array(l["p"]), np.array(l["v"]), np.array(l["w"]))[0], l["first"])
            for l in trace if l.get("first") is not None and l.get("bounces") == 0 and l.get("v") is not None]
    port = [math.dist(a, b) for a, b in ours if a is not None]
    print(f"landing prediction port vs ballrig's own, same states: max {max(port) * 1e3:.3f} mm over {len(port)}")
    shots, bounces, ends = truth_of(a.session)
    if not shots:
        sys.exit(f"gtsam_compare.py: {a.session}: no /shots events, so no shot to compare "
                 "(a field recording: compare against its hindsight or reference truth instead)")
    rows = {"ballrig": {"lat": [], "first": [], "second": []}, "gtsam": {"lat": [], "first": [], "second": []}}
    per_shot = []
    dropped_total = 0
    dump = open(a.dump, "w") if a.dump else None
    for sid in sorted(shots)[: a.shots]:
        if a.only is not None and sid not in a.only:
            continue
        lines, track = shot_of(trace, doc, shots, ends, sid)
        if track is None:
            print(f"shot {sid}: ballrig tracked no flight of 200 states or more here: not compared", flush=True)
            continue
        stated, times, dropped, _ = run_isam(doc, track, lines, m, dump, (a.relinearize[0], int(a.relinearize[1])))
        dropped_total += dropped
        rows["gtsam"]["lat"] += times
        rows["ballrig"]["lat"] += [l["compute_ns"] * 1e-9 for _, l in lines if l["used"]]
        for which, key in ((0, "first"), (1, "second")):
            truth = bounces.get((sid, which + 1))
            if truth is None:
                continue
            def err(p):
                return None if p is None else float(np.linalg.norm(np.array(p) - truth))
            rows["ballrig"][key].append(stage_rmse([err(l[key]) for _, l in lines]))
            rows["gtsam"][key].append(stage_rmse([err(stated.get(i, (None, None))[which]) if stated.get(i) else None for i, _ in lines]))
            per_shot.append({"shot": sid, "landing": key, "ballrig": rows["ballrig"][key][-1],
                             "gtsam": rows["gtsam"][key][-1]})
        print(f"shot {sid}: {len(times)} detections through iSAM2 ({dropped} out of stamp order dropped)", flush=True)

    def mean_stage(per_shot):
        out = []
        for s in range(4):
            v = [r[s] for r in per_shot if r[s] is not None]
            out.append(sum(v) / len(v) if v else None)
        return out

    if dump:
        dump.close()
    if a.json:
        json.dump({"session": a.session, "shots": per_shot}, open(a.json, "w"), indent=1)
    f = lambda x: "-" if x is None else f"{x:.4f}"
    print(f"\n{a.session}, first {a.shots} shots; one run, this machine")
    print(f"{'':10} {'median us':>10} {'p99 us':>10} {'max us':>10}")
    lat = {}
    for name in ("ballrig", "gtsam"):
        med, p99, mx = pct(rows[name]["lat"])
        lat[name] = (med, p99)
        print(f"{name:10} {med*1e6:10.1f} {p99*1e6:10.1f} {mx*1e6:10.1f}")
    print(f"speed-up: {lat['gtsam'][0]/lat['ballrig'][0]:.0f}x at the median, {lat['gtsam'][1]/lat['ballrig'][1]:.0f}x at p99")
    print(f"\nlanding RMSE (m), mean over shots   stage 1  stage 2  stage 3  stage 4")
    for key in ("first", "second"):
        for name in ("ballrig", "gtsam"):
            print(f"{key + ' ' + name:35} " + "  ".join(f"{f(x):>7}" for x in mean_stage(rows[name][key])))


if __name__ == "__main__":
    main()
