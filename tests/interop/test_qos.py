"""Each channel's offered QoS, read by rosbags from the files' metadata as
`ros2 bag play` reads it: /tf_static and the calibration latched (reliable,
transient local, keep last 1) so a late tf2 listener gets them, the camera
and pose streams as sensor data, the rest with the default profile."""
import subprocess

from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability, QosHistory, QosReliability


def profiles(path):
    with AnyReader([path]) as r:
        return {c.topic: c.ext.offered_qos_profiles for c in r.connections}


def test_every_channel_offers_the_profile_its_publisher_would(ballrig, root, tmp_path):
    est = tmp_path / "estimates.mcap"
    r = subprocess.run([ballrig, "replay", str(root / "fixtures/heavy-spin.mcap"), "--fast", "--quiet", "--out", str(est)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    seen = set()
    for path in [root / "fixtures/default.mcap", root / "fixtures/heavy-spin.mcap", est]:
        for topic, offered in profiles(path).items():
            assert len(offered) == 1, f"{path.name} {topic}: {offered}"
            q = offered[0]
            assert q.history == QosHistory.KEEP_LAST
            if topic == "/tf_static" or topic.endswith("/camera_info"):
                want = (1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL)
            elif topic.endswith("/ball") and topic.startswith("/camera_") or topic == "/pose/keypoints":
                want = (5, QosReliability.BEST_EFFORT, QosDurability.VOLATILE)
            else:
                want = (10, QosReliability.RELIABLE, QosDurability.VOLATILE)
            assert (q.depth, q.reliability, q.durability) == want, f"{path.name} {topic}: {q}"
            assert q.deadline.sec == 9223372036 and q.deadline.nsec == 854775807
            seen.add(topic)
    assert {"/tf_static", "/camera_0/camera_info", "/camera_0/ball", "/pose/keypoints", "/shots",
            "/estimate/landing", "/viz/markers"} <= seen
