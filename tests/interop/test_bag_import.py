"""ros/bag_to_session.py: a ROS 1 .bag and a rosbag2 .db3 recording, with
the rig's own message types (detections as PointStamped, poses and shot
events as custom types, camera frames named as the rig named them),
written here by rosbags from a simulated session, become a session again:
the same detections, calibration, poses and shot events, and a replay that
uses the same detections with nearly the same estimates. Bad mappings and
recordings are refused naming file, topic and field (exit 2); a message
that does not decode is counted and skipped."""
import json
import os
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

PERSON = "std_msgs/Header header\nint32 id\nfloat32[] xs\nfloat32[] ys\nfloat32[] conf\n"
SHOT = "std_msgs/Header header\nuint32 id\n"
CAMS = range(6)


def mapping_text(u="point.x", pose_topic="/people", det_topic="/cam{n}/ball_px", shot_topic="/shot"):
    out = ['[tf]\ntopic = "/tf_static"\nworld_frame = "world"\n']
    for n in CAMS:
        out.append(f'[[camera]]\nid = {n}\ndetections = "{det_topic.format(n=n)}"\nu = "{u}"\nv = "point.y"\n'
                   f'camera_info = "/cam{n}/camera_info"\nframe = "cam{n}_optical"\n')
    out.append(f'[poses]\ntopic = "{pose_topic}"\ntrack_id = "id"\nx = "xs"\ny = "ys"\nscore = "conf"\n'
               'layout = "halpe26"\nframe_id = "camera_6"\n')
    out.append(f'[shots]\ntopic = "{shot_topic}"\nshot_id = "id"\n')
    return "\n".join(out)


def session_messages(path):
    """(log time, topic, message) of a session, read by rosbags."""
    with AnyReader([Path(path)]) as r:
        return [(t, c.topic, r.deserialize(raw, c.msgtype)) for c, t, raw in r.messages()]


def record(session, out, ros1, corrupt=False):
    """The session as the rig recorded it: its own topics and types."""
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    ts.register(get_types_from_msg(PERSON, "rig_msgs/msg/Person"))
    ts.register(get_types_from_msg(SHOT, "rig_msgs/msg/Shot"))
    if "tf2_msgs/msg/TFMessage" not in ts.types:  # not in rosbags' Noetic store
        ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    m = ts.types
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    w = Writer1(out) if ros1 else Writer2(out, version=9)
    w.open()
    conns = {}

    def put(topic, msgtype, t, msg):
        if topic not in conns:
            conns[topic] = w.add_connection(topic, msgtype, typestore=ts)
        w.write(conns[topic], t, ser(msg, msgtype))

    Header, Time = m["std_msgs/msg/Header"], m["builtin_interfaces/msg/Time"]

    def header(h, frame):
        kw = {"seq": 0} if ros1 else {}
        return Header(stamp=Time(sec=h.stamp.sec, nanosec=h.stamp.nanosec), frame_id=frame, **kw)

    first_det = True
    for t, topic, msg in session_messages(session):
        if topic == "/tf_static":
            tfs = [m["geometry_msgs/msg/TransformStamped"](
                header=header(tr.header, "world"), child_frame_id=tr.child_frame_id.replace("camera_", "cam") + "_optical",
                transform=m["geometry_msgs/msg/Transform"](
                    translation=m["geometry_msgs/msg/Vector3"](x=tr.transform.translation.x, y=tr.transform.translation.y,
                                                               z=tr.transform.translation.z),
                    rotation=m["geometry_msgs/msg/Quaternion"](x=tr.transform.rotation.x, y=tr.transform.rotation.y,
                                                               z=tr.transform.rotation.z, w=tr.transform.rotation.w)))
                for tr in msg.transforms]
            put("/tf_static", "tf2_msgs/msg/TFMessage", t, m["tf2_msgs/msg/TFMessage"](transforms=tfs))
        elif topic.endswith("/camera_info"):
            n = int(topic.split("/")[1].split("_")[1])
            if n not in CAMS:
                continue
            ci = m["sensor_msgs/msg/CameraInfo"]
            roi = m["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
            common = dict(header=header(msg.header, f"cam{n}_optical"), height=msg.height, width=msg.width,
                          distortion_model=msg.distortion_model, binning_x=0, binning_y=0, roi=roi)
            if ros1:
                info = ci(D=msg.d, K=msg.k, R=msg.r, P=msg.p, **common)
            else:
                info = ci(d=msg.d, k=msg.k, r=msg.r, p=msg.p, **common)
            put(f"/cam{n}/camera_info", "sensor_msgs/msg/CameraInfo", t, info)
        elif topic.startswith("/camera_") and topic.endswith("/ball"):
            n = int(topic.split("/")[1].split("_")[1])
            p = m["geometry_msgs/msg/PointStamped"](header=header(msg.header, f"cam{n}_optical"),
                                                     point=m["geometry_msgs/msg/Point"](x=msg.u, y=msg.v, z=0.0))
            if corrupt and first_det:
                first_det = False
                if f"/cam{n}/ball_px" not in conns:
                    conns[f"/cam{n}/ball_px"] = w.add_connection(f"/cam{n}/ball_px", "geometry_msgs/msg/PointStamped",
                                                                  typestore=ts)
                w.write(conns[f"/cam{n}/ball_px"], t, b"\x00\x01\x00\x00\x07")
            put(f"/cam{n}/ball_px", "geometry_msgs/msg/PointStamped", t, p)
        elif topic == "/shots":
            put("/shot", "rig_msgs/msg/Shot", t, m["rig_msgs/msg/Shot"](header=header(msg.header, "world"),
                                                                      id=msg.shot_id))
        elif topic == "/pose/keypoints":
            put("/people", "rig_msgs/msg/Person", t, m["rig_msgs/msg/Person"](
                header=header(msg.header, "pose_cam"), id=msg.track_id, xs=msg.x, ys=msg.y, conf=msg.score))
    w.close()


def convert(root, recording, mapping, out):
    return subprocess.run([sys.executable, str(root / "ros/bag_to_session.py"), str(recording), str(mapping),
                           "--out", str(out)], capture_output=True, text=True)


@pytest.fixture(scope="module")
def simulated(ballrig, tmp_path_factory):
    d = tmp_path_factory.mktemp("bags")
    s = d / "sim.mcap"
    r = subprocess.run([ballrig, "simulate", "--shots", "2", "--seed", "11", "--out", str(s)], capture_output=True)
    assert r.returncode == 0, r.stderr
    return d, s


def replay(ballrig, session, trace):
    r = subprocess.run([ballrig, "replay", str(session), "--fast", "--quiet", "--trace", str(trace), "--json", "-"],
                       capture_output=True, text=True)
    assert r.stdout, r.stderr
    return json.loads(r.stdout), [json.loads(line) for line in open(trace)]


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1-bag", "rosbag2-db3"])
def test_a_recording_of_the_rigs_own_types_becomes_the_same_session(ballrig, root, simulated, ros1):
    d, sim = simulated
    rec = d / ("rec.bag" if ros1 else "rec-db3")
    record(sim, rec, ros1)
    mapping = d / "mapping.toml"
    mapping.write_text(mapping_text())
    out = d / f"imported-{rec.stem}.mcap"
    r = convert(root, rec, mapping, out)
    assert r.returncode == 0, r.stderr
    info = json.loads(subprocess.run([ballrig, "info", str(out), "--json", "-"], capture_output=True,
                                     text=True).stdout)
    assert info["replayable"] and info["problems"] == {}, info["problem_lines"]

    orig = session_messages(sim)
    new = session_messages(out)
    dets = lambda msgs: [(t, tp, m.header.stamp.sec, m.header.stamp.nanosec, m.u, m.v)  # noqa: E731
                         for t, tp, m in msgs if tp.startswith("/camera_") and tp.endswith("/ball")]
    assert dets(new) == dets(orig), "every detection, its log time, stamp and pixel"
    infos = lambda msgs: {tp: (list(m.k), list(m.d), m.width, m.height) for t, tp, m in msgs  # noqa: E731
                          if tp.endswith("/camera_info") and tp != "/camera_6/camera_info"}
    assert infos(new) == infos(orig)
    tf = lambda msgs: sorted((tr.child_frame_id, tr.transform.translation.x, tr.transform.rotation.w)  # noqa: E731
                             for _, tp, m in msgs if tp == "/tf_static" for tr in m.transforms
                             if tr.child_frame_id != "camera_6")
    assert tf(new) == tf(orig)
    poses = lambda msgs: [(t, m.track_id, list(m.x), list(m.score)) for t, tp, m in msgs  # noqa: E731
                          if tp == "/pose/keypoints"]
    assert poses(new) == poses(orig) and len(poses(new)) > 100

    shots = lambda msgs: [(t, m.shot_id, m.header.stamp.sec, m.header.stamp.nanosec)  # noqa: E731
                          for t, tp, m in msgs if tp == "/shots"]
    assert shots(new) == shots(orig) and len(shots(new)) == 2

    # The tracker uses the same detections with nearly the same estimates.
    # Not the very same: a bag keeps each message's receive time only, so
    # the import's send times are its receive times, and the replay's
    # injected network delivers a few detections in another order.
    a, ta = replay(ballrig, sim, d / "a.jsonl")
    b, tb = replay(ballrig, out, d / "b.jsonl")
    assert b["detections"]["received"] == a["detections"]["received"]
    # Keyed by camera and pixel (trace times are relative to each file's
    # first message, which the import need not share).
    used = lambda tr: {(x["camera"], x["u"]): x["p"] for x in tr if x["used"]}  # noqa: E731
    ua, ub = used(ta), used(tb)
    diffs = sorted(max(abs(x - y) for x, y in zip(p, ua[k])) for k, p in ub.items() if k in ua)
    print(f"{rec.name}: {len(ub)} of {len(ua)} detections used, {len(set(ub) & set(ua))} the same; positions "
          f"within {diffs[len(diffs) // 2]:.2e} m (median), {diffs[int(0.99 * len(diffs))]:.2e} m (p99)")
    assert len(set(ub) & set(ua)) >= 0.99 * len(ua)
    # Measured: 2,566 of 2,567 the same, median 1.2e-6 m, p99 1.6 cm.
    assert diffs[len(diffs) // 2] < 1e-5 and diffs[int(0.99 * len(diffs))] < 0.03


def test_bad_mappings_and_recordings_are_refused_naming_them(root, simulated):
    d, sim = simulated
    rec = d / "bad.bag"
    record(sim, rec, True, corrupt=True)
    cases = [
        (mapping_text(det_topic="/camX{n}/ball"), "topic /camX0/ball (camera 0 detections) is not recorded"),
        (mapping_text(u="point.w"), "has no field `point.w`"),
        (mapping_text(pose_topic="/nobody"), "topic /nobody (poses) is not recorded"),
        (mapping_text(shot_topic="/noshot"), "topic /noshot (shot events) is not recorded"),
        ("[[camera]\n", "Expected ']]'"),
        # Two cameras on one topic, one id twice, one frame twice, a camera
        # topic that is also the poses': refused, never remapped in silence.
        (mapping_text().replace('"/cam1/ball_px"', '"/cam0/ball_px"'), "topic /cam0/ball_px (detections) is also camera[0]'s detections"),
        (mapping_text().replace("id = 1\n", "id = 0\n"), "id 0 is also camera[0]'s"),
        (mapping_text().replace('"cam1_optical"', '"cam0_optical"'), "frame cam0_optical is also camera[0]'s"),
        (mapping_text(pose_topic="/cam2/camera_info"), "[poses] topic /cam2/camera_info is also camera[2]'s camera_info"),
    ]
    for i, (text, want) in enumerate(cases):
        mapping = d / f"bad{i}.toml"
        mapping.write_text(text)
        r = convert(root, rec, mapping, d / f"bad{i}.mcap")
        assert r.returncode == 2, (text, r.stderr)
        assert want in r.stderr, r.stderr
        assert str(mapping if ("Expected" in want or " also " in want) else rec) in r.stderr, r.stderr
    # The corrupt datagram: counted, skipped, the rest imported.
    mapping = d / "good.toml"
    mapping.write_text(mapping_text())
    r = convert(root, rec, mapping, d / "partial.mcap")
    assert r.returncode == 0, r.stderr
    assert "skipped 1" in r.stdout and "/cam" in r.stderr, (r.stdout, r.stderr)
    # A rosbag2 recording of a custom type without its definition: refused.
    nodef = d / "nodef-db3"
    record(sim, nodef, False)
    # As a Humble recorder leaves it: no definition of the rig's own type.
    db = sqlite3.connect(next(nodef.glob("*.db3")))
    db.execute("DELETE FROM message_definitions WHERE topic_type = 'rig_msgs/msg/Person'")
    db.commit()
    db.close()
    r = convert(root, nodef, mapping, d / "nodef.mcap")
    assert r.returncode == 2, r.stderr
    assert "/people" in r.stderr and "rig_msgs/msg/Person" in r.stderr, r.stderr


def test_the_output_never_overwrites_an_input(root, simulated):
    """--out naming the recording, the mapping, a hard link or symlink to
    either, or a file inside a rosbag2 folder is refused naming --out, and
    every input is byte for byte as it was."""
    d, sim = simulated
    bag, folder = d / "in.bag", d / "in-db3"
    record(sim, bag, True)
    record(sim, folder, False)
    mapping = d / "in.toml"
    mapping.write_text(mapping_text())
    (d / "bag-hard").unlink(missing_ok=True)
    (d / "bag-link").unlink(missing_ok=True)
    (d / "map-link").unlink(missing_ok=True)
    os.link(bag, d / "bag-hard")
    (d / "bag-link").symlink_to(bag)
    (d / "map-link").symlink_to(mapping)
    inside = next(folder.iterdir())
    before = {p: p.read_bytes() for p in [bag, mapping, *folder.iterdir()]}
    for rec, out, what in [
        (bag, bag, "is the recording"),
        (bag, d / "bag-hard", "is the recording"),
        (bag, d / "bag-link", "is the recording"),
        (bag, mapping, "is the mapping"),
        (bag, d / "map-link", "is the mapping"),
        (folder, inside, "is inside the recording"),
        (folder, folder / "new.mcap", "is inside the recording"),
        (bag, d, "not a regular file"),
    ]:
        r = convert(root, rec, mapping, out)
        assert r.returncode == 2, (out, r.stdout, r.stderr)
        assert f"--out {out}" in r.stderr and what in r.stderr, r.stderr
    assert {p: p.read_bytes() for p in before} == before
    assert not (folder / "new.mcap").exists()
    # A new path beside them is written, and no partial file is left.
    r = convert(root, bag, mapping, d / "fine.mcap")
    assert r.returncode == 0, r.stderr
    assert (d / "fine.mcap").stat().st_size > 0 and not (d / "fine.mcap.partial").exists()
