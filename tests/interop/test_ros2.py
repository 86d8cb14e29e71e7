"""Trackers under test that are ROS 2 nodes (`ballrig replay --dut-ros2`),
real processes on loopback: a node on Cyclone DDS (clients/python/ros2_node.py,
another DDS than the rig's RustDDS) and `ballrig serve --ros2`. Each run has
its own ROS domain, so two runs beside each other never see each other.

The Cyclone node states one fixed first landing, so what the rig must score
is known from the session's /truth/bounce alone (read here by rosbags): per
shot the horizontal distance of that point from the first bounce, at every
stage. Deadlines are 250 ms: what is asserted is what was stated, not how
fast a loaded machine answered."""
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

NODE = Path(__file__).resolve().parents[2] / "clients/python/ros2_node.py"
LANDING = (1.0, 5.0, 0.0)


@pytest.fixture(scope="module")
def session(ballrig, tmp_path_factory):
    p = tmp_path_factory.mktemp("ros2") / "short.mcap"
    subprocess.run([ballrig, "simulate", "--shots", "2", "--seed", "11", "--out", str(p)],
                   check=True, capture_output=True)
    return p


def cameras(session):
    with AnyReader([session]) as r:
        return sorted(int(c.topic.split("/")[1].removeprefix("camera_"))
                      for c in r.connections
                      if c.topic.endswith("/ball") and c.topic.startswith("/camera_"))


def replay(ballrig, session, tmp_path, domain, cmd, *extra):
    out = tmp_path / "r.json"
    r = subprocess.run([ballrig, "replay", str(session), "--quiet", "--budget", "250ms",
                        "--dut-ros2", "--domain", str(domain), *extra,
                        *(["--dut-cmd", cmd] if cmd else []), "--json", str(out)],
                       capture_output=True, text=True, timeout=300)
    res = json.loads(out.read_text()) if out.exists() else None
    log = out.with_suffix(".dut-stderr.log")
    return r, res, (log.read_text() if log.exists() else "")


def node(domain, session, mode="constant"):
    cams = ",".join(map(str, cameras(session)))
    return (f"{sys.executable} {NODE} --domain {domain} --cameras {cams} --mode {mode} "
            f"--landing {' '.join(map(str, LANDING))}")


def test_a_cyclone_node_gets_every_detection_with_its_qos_and_is_scored_from_the_truth(
        ballrig, session, tmp_path):
    r, res, log = replay(ballrig, session, tmp_path, 41, node(41, session))
    assert r.returncode == 0, r.stderr
    d = res["dut"]
    got = json.loads(log.strip().splitlines()[-1])
    # The detections are best effort, as the session records them: a node
    # on a loaded machine may miss some (beside a busy loop one CI run saw
    # 4 of 2,823 missed, one each on four cameras; idle, none). What must
    # hold whatever the load: every one it got was answered (the answers
    # are reliable) and the rig counts exactly the others as never answered.
    lost = d["detections_sent"] - got["detections"]
    assert d["detections_sent"] > 2000 and 0 <= lost <= d["detections_sent"] // 100, (got, d)
    assert d["never_answered"] == lost and d["unknown_seq"] == 0 and d["malformed"] == {}, d
    topics = d["ros2"]["topics"]
    assert "/camera_0/ball (best effort, volatile, depth 5)" in topics, topics
    assert "/tf_static (reliable, transient local, depth 1)" in topics, topics
    assert not any(t.startswith("/truth") for t in topics), topics
    # The node joined after the calibration was published and still got
    # it (transient local): it counts what it read of /tf_static.
    assert got["tf_static"] == 1, got
    truth = {}
    with AnyReader([session]) as reader:
        conns = [c for c in reader.connections if c.topic == "/truth/bounce"]
        for conn, _, raw in reader.messages(connections=conns):
            b = reader.deserialize(raw, conn.msgtype)
            if b.index == 1:
                truth[b.shot_id] = math.hypot(b.position.x - LANDING[0], b.position.y - LANDING[1])
    expected = sum(truth.values()) / len(truth)
    first = res["landing_rmse_m"]["first"]["mean"]
    # Errors are kept as f32: 1 mm is far beyond their rounding.
    assert all(abs(s - expected) < 1e-3 for s in first), (first, truth)


def test_ballrig_serve_as_a_ros2_node_scores_exactly_the_in_process_replay(ballrig, session, tmp_path):
    fast = json.loads(subprocess.run([ballrig, "replay", str(session), "--fast", "--json", "-"],
                                     capture_output=True, text=True, check=True).stdout)
    # Six cameras are six DDS topics: a busy machine can hand the node a
    # sample after one written later, which it would fold out of order like
    # a late delivery. The node holds each sample 20 ms and feeds them in
    # write order (--reorder-window; beside a busy loop without it every
    # run had 2-12 of 2,823 out of order, and their landing RMSE moved by
    # up to 5 mm); it counts any that still came too late, and such a run
    # is repeated, as is one in which the node missed a sample (best effort,
    # as the session records them; a loaded machine can lose one). A run
    # with neither must score exactly the replay.
    for attempt in range(3):
        own = tmp_path / f"serve-{attempt}.json"
        cmd = (f"{ballrig} serve --ros2 --domain 42 --session-epoch --shed-after 0 "
               f"--reorder-window 20ms --calibration {session} --json {own}")
        r, res, _ = replay(ballrig, session, tmp_path, 42, cmd)
        assert r.returncode == 0, r.stderr
        d = res["dut"]
        assert d["detections_sent"] == fast["detections"]["received"]
        node_counts = json.loads(own.read_text())["ros2"]["node"]
        missed = d["detections_sent"] - node_counts["answers"]
        assert 0 <= missed <= d["detections_sent"] // 100, (node_counts, d)
        assert d["never_answered"] == missed, (node_counts, d)
        if node_counts["out_of_order"] == 0 and missed == 0:
            assert res["deadline_misses"] == 0, "nothing late at 250 ms"
            break
        print(f"attempt {attempt}: {node_counts['out_of_order']} samples out of order, "
              f"{missed} missed; again")
    else:
        pytest.fail("in 3 runs, a sample out of write order beyond a 20 ms window or one missed")
    assert res["landing_rmse_m"] == fast["landing_rmse_m"], "scored from outside, over DDS"


def test_a_node_that_never_appears_fails_the_run_naming_the_topic_and_the_wait(ballrig, session, tmp_path):
    r, res, _ = replay(ballrig, session, tmp_path, 43, None, "--match-timeout-s", "2")
    assert r.returncode == 1, (r.returncode, r.stderr)
    assert re.search(r"/camera_\d+/ball: no ROS 2 node subscribed in 2\.\d s \(domain 43; 6 of 6", r.stderr), r.stderr


def test_a_qos_the_node_cannot_match_is_named(ballrig, session, tmp_path):
    r, _, _ = replay(ballrig, session, tmp_path, 44, node(44, session, "reliable"),
                     "--match-timeout-s", "4")
    assert r.returncode == 1, r.stderr
    assert "requests a QoS the session's topic does not offer (Reliability" in r.stderr, r.stderr
    assert "the rig offers best effort, volatile" in r.stderr, r.stderr


@pytest.mark.parametrize("mode,key", [("unknown", "unknown_seq"), ("malformed", "malformed")])
def test_unknown_and_malformed_answers_are_counted_and_never_scored(ballrig, session, tmp_path, mode, key):
    r, res, log = replay(ballrig, session, tmp_path, 45 if mode == "unknown" else 46,
                       node(45 if mode == "unknown" else 46, session, mode))
    assert r.returncode == 0, r.stderr
    d = res["dut"]
    if mode == "unknown":
        assert d["unknown_seq"] == 1, d
    else:
        assert d["malformed"] == {"cdr_truncated": 1}, d
    got = json.loads(log.strip().splitlines()[-1])
    # Every detection it got was answered and the run went on (best effort:
    # a loaded machine may make it miss a few, counted never answered).
    assert d["never_answered"] == d["detections_sent"] - got["detections"], (got, d)
    assert d["never_answered"] <= d["detections_sent"] // 100, d


def test_play_publishes_the_chosen_topics_from_the_offset_to_a_cyclone_node(ballrig, session):
    # From 1 s into the session, twice as fast, one camera and the
    # calibration: the node (subscribed to two cameras) gets the detections
    # rosbags counts on that topic from that time, none of the other's, and
    # the calibration it joined too late for.
    node_cmd = node(46, session).split()
    node_cmd[node_cmd.index("--cameras") + 1] = "0,1"
    n = subprocess.Popen(node_cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert n.stdout.readline().strip() == "ready"
        r = subprocess.run([ballrig, "play", str(session), "--domain", "46", "--rate", "2",
                            "--start-offset", "1", "--topics", "/camera_0/ball,/tf_static",
                            "--wait-for-readers-s", "30", "--json", "-"],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
    finally:
        n.terminate()
        _, err = n.communicate(timeout=30)
    played = json.loads(r.stdout)
    got = json.loads(err.strip().splitlines()[-1])
    with AnyReader([session]) as reader:
        epoch = min(t for _, t, _ in reader.messages())
        conns = [c for c in reader.connections if c.topic == "/camera_0/ball"]
        expected = sum(1 for _, t, _ in reader.messages(connections=conns) if t - epoch >= 1e9)
    assert expected > 100
    assert played["written"] == {"/camera_0/ball": expected, "/tf_static": 1}, played
    # Best effort, as the session records them: a loaded machine may make
    # the node miss a sample (at most 1 % allowed); never one of the other
    # camera's, never more than were written.
    assert set(got["by_camera"]) == {"camera_0"}, got
    assert expected - expected // 100 <= got["by_camera"]["camera_0"] <= expected, got
    assert got["tf_static"] == 1, got
    p = played["pacing_error_us"]
    assert 0 <= p["p50"] <= p["p99"] <= p["max"], p
    assert played["discovery_s"] is not None and played["loops"] == 1


def test_play_refuses_a_topic_the_session_does_not_have_and_a_reader_that_never_comes(ballrig, session):
    r = subprocess.run([ballrig, "play", str(session), "--domain", "47", "--topics", "/camera_9/ball"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--topics /camera_9/ball: the session publishes no such topic" in r.stderr, r.stderr
    r = subprocess.run([ballrig, "play", str(session), "--domain", "47", "--wait-for-readers-s", "1"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1, (r.returncode, r.stderr)
    assert re.search(r"/camera_\d+/ball: no ROS 2 node subscribed in 1\.\d s \(domain 47", r.stderr), r.stderr
