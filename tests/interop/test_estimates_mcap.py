"""The estimates MCAP of a replay opens in rosbags (no types registered by
hand), with the calibration Foxglove needs for camera frustums and the
markers it draws."""
import subprocess

from rosbags.highlevel import AnyReader


def test_estimates_mcap_reads_in_rosbags(ballrig, root, tmp_path):
    out = tmp_path / "estimates.mcap"
    r = subprocess.run([ballrig, "replay", str(root / "fixtures/heavy-spin.mcap"), "--fast", "--quiet", "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    counts = {}
    with AnyReader([out]) as reader:
        for conn, ts, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == "/estimate/landing" and msg.has_second:
                assert msg.second.z > 0
            if conn.topic == "/viz/markers":
                assert {m.ns for m in msg.markers} == {"ball", "track", "predicted", "landing"}
    assert counts["/tf_static"] == 1
    assert sum(1 for t in counts if t.endswith("/camera_info")) == 7
    assert counts["/estimate/ball"] == counts["/estimate/landing"] > 5000
    assert counts["/viz/markers"] > 100
