"""The estimates MCAP of a replay opens in rosbags (no types registered by
hand), with the calibration Foxglove needs for camera frustums and the
markers it draws."""
import math
import subprocess

from rosbags.highlevel import AnyReader


def test_estimates_mcap_reads_in_rosbags(ballrig, root, tmp_path):
    out = tmp_path / "estimates.mcap"
    r = subprocess.run([ballrig, "replay", str(root / "fixtures/heavy-spin.mcap"), "--fast", "--quiet", "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    # The true landings, from the session: (shot, index) -> (x, y).
    truth = {}
    with AnyReader([root / "fixtures/heavy-spin.mcap"]) as reader:
        conns = [c for c in reader.connections if c.topic == "/truth/bounce"]
        for conn, _, raw in reader.messages(connections=conns):
            b = reader.deserialize(raw, conn.msgtype)
            truth[(b.shot_id, b.index)] = (b.position.x, b.position.y)
    counts, stated, errors = {}, [], []
    with AnyReader([out]) as reader:
        for conn, ts, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == "/estimate/landing":
                stated.append((ts, msg))
            if conn.topic == "/estimate/landing_error":
                errors.append((ts, msg))
            if conn.topic == "/estimate/landing" and msg.has_second:
                assert msg.second.z > 0
            if conn.topic == "/viz/markers":
                assert {m.ns for m in msg.markers} == {"ball", "track", "predicted", "landing"}
    assert counts["/tf_static"] == 1
    assert sum(1 for t in counts if t.endswith("/camera_info")) == 7
    assert counts["/estimate/ball"] == counts["/estimate/landing"] > 5000
    assert counts["/viz/markers"] > 100
    # The landing error over the flight (Foxglove's plots), as the rig
    # scores it, recomputed here from the stated landings and the truth.
    # Each error is written right after the statement it is of, at the
    # same log time; several statements can share a state's stamp.
    # Several statements can share a stamp (a detection's state restated
    # after a re-fold) and the order rosbags yields messages of equal log
    # time in is its own: an error must be the recomputed error of one of
    # the statements of its stamp and shot.
    by_stamp = {}
    for ts, s in stated:
        by_stamp.setdefault(ts, []).append(s)

    def recomputed(s, e):
        out = []
        for has, p, index in [(s.has_first, s.first, 1), (s.has_second, s.second, 2)]:
            t = truth.get((e.shot_id, index))
            out.append(None if not has or t is None else math.hypot(p.x - t[0], p.y - t[1]))
        return out

    def same(got, want):
        return math.isnan(got) if want is None else abs(got - want) < 1e-9

    checked = 0
    for ts, e in errors:
        cands = [s for s in by_stamp.get(ts, []) if s.shot_id == e.shot_id]
        assert cands, f"an error at {ts} with no statement of shot {e.shot_id} there"
        fits = [w for w in (recomputed(s, e) for s in cands) if same(e.first_m, w[0]) and same(e.second_m, w[1])]
        assert fits, (ts, e.first_m, e.second_m, [recomputed(s, e) for s in cands])
        checked += sum(x is not None for x in fits[0])
    assert len(errors) > 5000 and checked > 5000, (len(errors), checked)


def test_the_foxglove_layout_names_what_an_estimates_mcap_has(ballrig, root, tmp_path):
    """docs/foxglove-layout.json: every topic its panels show and every
    field its plots draw is in an estimates MCAP, with a number there."""
    import json

    layout = json.loads((root / "docs/foxglove-layout.json").read_text())
    out = tmp_path / "estimates.mcap"
    r = subprocess.run([ballrig, "replay", str(root / "fixtures/heavy-spin.mcap"), "--fast", "--quiet", "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    first = {}
    with AnyReader([out]) as reader:
        for conn, _, raw in reader.messages():
            if conn.topic not in first:
                first[conn.topic] = reader.deserialize(raw, conn.msgtype)
    panels = layout["configById"]
    shown = [t for p in panels.values() for t in p.get("topics", {})]
    assert "/viz/markers" in shown
    for topic in shown:
        assert topic in first, topic
    plotted = [path["value"] for p in panels.values() for path in p.get("paths", [])]
    assert "/estimate/landing_error.first_m" in plotted and "/estimate/landing_error.second_m" in plotted
    for value in plotted:
        topic, *fields = value.split(".")
        msg = first[topic]
        for f in fields:
            msg = getattr(msg, f)
        assert isinstance(msg, float), value
    # Each panel the layout places is configured, and each configured one placed.
    placed, stack = [], [layout["layout"]]
    while stack:
        node = stack.pop()
        if isinstance(node, str):
            placed.append(node)
        else:
            stack += [node["first"], node["second"]]
    assert sorted(placed) == sorted(panels)
