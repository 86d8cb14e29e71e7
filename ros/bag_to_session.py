#!/usr/bin/env python3
"""A ballrig session from a ROS 1 `.bag` or a rosbag2 recording (`.db3` or
`.mcap` folder), read by rosbags, for rigs that recorded their own message
types.

  python ros/bag_to_session.py RECORDING MAPPING.toml --out SESSION.mcap

The mapping names, per camera, the topic and fields of its detections and
its camera_info, the transform that places it, and optionally the pose
topic and the shot events (ros/mapping-example.toml has every key). Field
paths are dotted (`point.x`); a `stamp` field may be a ROS time or a float
in seconds.

Exit codes as ballrig's: 0 done; 2 it could not run (the recording or
mapping unreadable, a topic the mapping names not recorded, a field not in
the recorded type, a type rosbags cannot resolve), each named with the file,
topic and field. A message that does not decode, or lacks a value, is
counted and skipped; the counts are printed and kept in the session's
metadata (`import_skipped`).

Needs the `rosbags` and `mcap` packages (ros/requirements.txt).
"""
import argparse
import json
import os
import sys
import tomllib
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, Writer
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "clients/python"))
from ballrig_paths import Refused, check_outputs  # noqa: E402

HERE = Path(__file__).resolve().parent
SEP = "=" * 80


def out_typestore():
    """ROS 2 Humble's types plus ballrig_msgs from the package's files."""
    ts = get_typestore(Stores.ROS2_HUMBLE)
    types = {}
    for msg in sorted((HERE / "ballrig_msgs/msg").glob("*.msg")):
        types.update(get_types_from_msg(msg.read_text(), f"ballrig_msgs/msg/{msg.stem}"))
    ts.register(types)
    return ts


def schema_text(ts, msgtype):
    """The ros2msg schema: the type's text and each dependency's, rosbag2's way."""
    text, _ = ts.generate_msgdef(msgtype, ros_version=2)
    return text


def field(msg, path, where):
    obj = msg
    for part in path.split("."):
        if not hasattr(obj, part):
            raise KeyError(f"{where}: no field `{part}` (of `{path}`)")
        obj = getattr(obj, part)
    return obj


def check_fields(reader, conn, paths, where):
    """Every dotted path exists in the recorded type (before any message is read)."""
    fielddefs = reader.typestore.fielddefs
    for path in paths:
        t = conn.msgtype
        for part in path.split("."):
            if t not in fielddefs:
                raise Refused(f"{where}: topic {conn.topic}: rosbags cannot resolve {t} (the recording has no "
                              "definition of it)")
            names = dict(fielddefs[t][1])
            if part not in names:
                raise Refused(f"{where}: topic {conn.topic} ({conn.msgtype}) has no field `{path}`")
            node = names[part]
            t = node[1] if isinstance(node[1], str) else None
            if t is None:
                break


def stamp_ns(value):
    if hasattr(value, "sec"):
        return int(value.sec) * 1_000_000_000 + int(getattr(value, "nanosec", getattr(value, "nsec", 0)))
    return int(round(float(value) * 1e9))


def calibration_of(info):
    """sensor_msgs/CameraInfo of either ROS (ROS 1 spells K and D in capitals)."""
    k = info.k if hasattr(info, "k") else info.K
    d = info.d if hasattr(info, "d") else info.D
    return {
        "width": int(info.width), "height": int(info.height),
        "k": [float(x) for x in k], "d": [float(x) for x in d],
        "model": info.distortion_model or "plumb_bob",
    }


def check_mapping(cams, mapping, mapping_path):
    """Refuses a mapping that would move or drop a camera's data without a
    word: an id or optical frame given twice, a topic given two roles."""
    ids, frames, topics = {}, {}, {}
    for i, cam in enumerate(cams):
        where = f"{mapping_path}: camera[{i}]"
        for key in ("id", "detections", "camera_info", "frame"):
            if key not in cam:
                raise Refused(f"{where}: `{key}` missing")
        cid = cam["id"]
        if not isinstance(cid, int) or isinstance(cid, bool) or not 0 <= cid <= 255:
            raise Refused(f"{where}: id {cid!r} must be an integer 0-255")
        if cid in ids:
            raise Refused(f"{where}: id {cid} is also camera[{ids[cid]}]'s: each camera once")
        ids[cid] = i
        if cam["frame"] in frames:
            raise Refused(f"{where}: frame {cam['frame']} is also camera[{frames[cam['frame']]}]'s: "
                          "each camera its own transform")
        frames[cam["frame"]] = i
        for role in ("detections", "camera_info"):
            t = cam[role]
            if t in topics:
                raise Refused(f"{where}: topic {t} ({role}) is also {topics[t]}: one topic, one role")
            topics[t] = f"camera[{i}]'s {role}"
    others = [("tf", mapping.get("tf", {}).get("topic", "/tf_static"))]
    for section in ("poses", "shots"):
        if mapping.get(section):
            others.append((section, mapping[section].get("topic")))
    for section, t in others:
        if t in topics:
            raise Refused(f"{mapping_path}: [{section}] topic {t} is also {topics[t]}: one topic, one role")
        topics[t] = f"[{section}]'s"


def convert(recording, mapping_path, out):
    check_outputs([("--out", out)], [("recording", recording), ("mapping", mapping_path)])
    try:
        mapping = tomllib.loads(Path(mapping_path).read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise Refused(f"{mapping_path}: {e}")
    cams = mapping.get("camera")
    if not cams:
        raise Refused(f"{mapping_path}: no [[camera]] entries")
    check_mapping(cams, mapping, mapping_path)
    tf_topic = mapping.get("tf", {}).get("topic", "/tf_static")
    world = mapping.get("tf", {}).get("world_frame", "world")
    ts = out_typestore()
    skipped = {}
    try:
        # rosbag2 recordings before Jazzy carry no message definitions:
        # their standard types come from Humble's.
        reader = AnyReader([Path(recording)], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as e:  # rosbags' own errors name what is wrong
        raise Refused(f"{recording}: {e}")
    try:
        by_topic = {c.topic: c for c in reader.connections}
        wanted = {}  # topic -> (role, entry)
        for cam in cams:
            for role in ("detections", "camera_info"):
                topic = cam[role]
                if topic not in by_topic:
                    raise Refused(f"{recording}: topic {topic} (camera {cam['id']} {role}) is not recorded")
            det = {"u": cam.get("u", "u"), "v": cam.get("v", "v"), "stamp": cam.get("stamp", "header.stamp")}
            if "frame_counter" in cam:
                det["frame"] = cam["frame_counter"]
            check_fields(reader, by_topic[cam["detections"]], det.values(), f"{recording}")
            cam["_fields"] = det
            wanted[cam["detections"]] = ("det", cam)
            wanted[cam["camera_info"]] = ("info", cam)
        if tf_topic not in by_topic:
            raise Refused(f"{recording}: topic {tf_topic} (the cameras' transforms) is not recorded")
        wanted[tf_topic] = ("tf", None)
        pose = mapping.get("poses")
        if pose:
            if pose.get("topic") not in by_topic:
                raise Refused(f"{recording}: topic {pose.get('topic')} (poses) is not recorded")
            pf = {k: pose.get(k, k) for k in ("x", "y", "score", "track_id")}
            pf["stamp"] = pose.get("stamp", "header.stamp")
            check_fields(reader, by_topic[pose["topic"]], pf.values(), f"{recording}")
            pose["_fields"] = pf
            wanted[pose["topic"]] = ("pose", pose)
        shots = mapping.get("shots")
        if shots:
            if shots.get("topic") not in by_topic:
                raise Refused(f"{recording}: topic {shots.get('topic')} (shot events) is not recorded")
            sf = {"shot_id": shots.get("shot_id", "shot_id"), "stamp": shots.get("stamp", "header.stamp")}
            check_fields(reader, by_topic[shots["topic"]], sf.values(), f"{recording}")
            shots["_fields"] = sf
            wanted[shots["topic"]] = ("shot", shots)
        for topic in wanted:
            if by_topic[topic].msgtype not in reader.typestore.fielddefs:
                raise Refused(f"{recording}: topic {topic}: rosbags cannot resolve {by_topic[topic].msgtype}")

        infos, frames, events = {}, {}, []
        for conn, t, raw in reader.messages(connections=[by_topic[t] for t in wanted]):
            role, entry = wanted[conn.topic]
            try:
                msg = reader.deserialize(raw, conn.msgtype)
                if role == "det":
                    f = entry["_fields"]
                    frame = int(field(msg, f["frame"], conn.topic)) if "frame" in f else None
                    events.append((t, "det", entry["id"], stamp_ns(field(msg, f["stamp"], conn.topic)),
                                   float(field(msg, f["u"], conn.topic)), float(field(msg, f["v"], conn.topic)),
                                   frame))
                elif role == "info":
                    infos.setdefault(entry["id"], (t, calibration_of(msg)))
                elif role == "shot":
                    f = entry["_fields"]
                    events.append((t, "shot", int(field(msg, f["shot_id"], conn.topic)),
                                   stamp_ns(field(msg, f["stamp"], conn.topic))))
                elif role == "tf":
                    for tr in msg.transforms:
                        if tr.header.frame_id.lstrip("/") == world:
                            frames[tr.child_frame_id.lstrip("/")] = (t, tr.transform)
                else:
                    f = entry["_fields"]
                    xs = [float(x) for x in field(msg, f["x"], conn.topic)]
                    events.append((t, "pose", int(field(msg, f["track_id"], conn.topic)),
                                   stamp_ns(field(msg, f["stamp"], conn.topic)), xs,
                                   [float(y) for y in field(msg, f["y"], conn.topic)],
                                   [float(s) for s in field(msg, f["score"], conn.topic)],
                                   entry.get("layout", "halpe26"), entry.get("frame_id", "camera_pose")))
            except Exception as e:  # noqa: BLE001 - a bad message is counted and skipped
                skipped[conn.topic] = skipped.get(conn.topic, 0) + 1
                if skipped[conn.topic] == 1:
                    print(f"{recording}: {conn.topic} at log time {t}: {e}: skipped", file=sys.stderr)
        for cam in cams:
            if cam["id"] not in infos:
                raise Refused(f"{recording}: topic {cam['camera_info']}: no camera_info for camera {cam['id']}")
            if cam["frame"].lstrip("/") not in frames:
                raise Refused(f"{recording}: topic {tf_topic}: no transform {world} -> {cam['frame']}")
    finally:
        reader.close()
    write_session(ts, out, cams, infos, frames, events, skipped, recording)
    return events, skipped


def qos_yaml(depth, reliability, durability):
    """An offered QoS profile in rosbag2's YAML (as ballrig writes it: keep
    last, integers; reliability 1 reliable, 2 best effort; durability 1
    transient local, 2 volatile)."""
    inf = "\n    sec: 9223372036\n    nsec: 854775807"
    return (f"- history: 1\n  depth: {depth}\n  reliability: {reliability}\n  durability: {durability}\n"
            f"  deadline:{inf}\n  lifespan:{inf}\n  liveliness: 1\n  liveliness_lease_duration:{inf}\n"
            "  avoid_ros_namespace_conventions: false\n")


def write_session(ts, out, cams, infos, frames, events, skipped, recording):
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    stamp = lambda ns: Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)  # noqa: E731
    first = min([e[0] for e in events] + [t for t, _ in infos.values()] + [t for t, _ in frames.values()])
    # Written beside, then moved into place: a failure part-way leaves no
    # half session under the name asked for.
    partial = Path(out).with_name(Path(out).name + ".partial")
    with open(partial, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="ballrig bag_to_session.py")
        w.add_metadata("ballrig.session", {
            "format_version": "1", "ground_z": "0", "source": "import",
            "description": f"imported from {Path(recording).name} by ros/bag_to_session.py",
            "import_skipped": json.dumps(skipped, sort_keys=True),
        })
        schemas, channels = {}, {}
        latched, sensor, default_qos = qos_yaml(1, 1, 1), qos_yaml(5, 2, 2), qos_yaml(10, 1, 2)

        def chan(topic, msgtype, qos):
            if topic not in channels:
                if msgtype not in schemas:
                    schemas[msgtype] = w.register_schema(msgtype, "ros2msg", schema_text(ts, msgtype).encode())
                channels[topic] = w.register_channel(topic, "cdr", schemas[msgtype], {"offered_qos_profiles": qos})
            return channels[topic]

        def put(topic, msgtype, qos, t, msg):
            w.add_message(chan(topic, msgtype, qos), log_time=t, publish_time=t, data=ts.serialize_cdr(msg, msgtype))

        m = ts.types
        tfs = []
        for cam in cams:
            tr = frames[cam["frame"].lstrip("/")][1]
            tl, q = tr.translation, tr.rotation
            tfs.append(m["geometry_msgs/msg/TransformStamped"](
                header=Header(stamp=stamp(first), frame_id="world"), child_frame_id=f"camera_{cam['id']}",
                transform=m["geometry_msgs/msg/Transform"](
                    translation=m["geometry_msgs/msg/Vector3"](x=tl.x, y=tl.y, z=tl.z),
                    rotation=m["geometry_msgs/msg/Quaternion"](x=q.x, y=q.y, z=q.z, w=q.w))))
        put("/tf_static", "tf2_msgs/msg/TFMessage", latched, first, m["tf2_msgs/msg/TFMessage"](transforms=tfs))
        for cam in cams:
            c = infos[cam["id"]][1]
            k = c["k"]
            p = np.array([k[0], k[1], k[2], 0.0, k[3], k[4], k[5], 0.0, k[6], k[7], k[8], 0.0])
            info = m["sensor_msgs/msg/CameraInfo"](
                header=Header(stamp=stamp(first), frame_id=f"camera_{cam['id']}"), height=c["height"],
                width=c["width"], distortion_model=c["model"], d=np.array(c["d"], dtype=np.float64),
                k=np.array(k, dtype=np.float64), r=np.eye(3).flatten(), p=p, binning_x=0, binning_y=0,
                roi=m["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                          do_rectify=False))
            put(f"/camera_{cam['id']}/camera_info", "sensor_msgs/msg/CameraInfo", latched, first, info)
        frame_no = {}
        for e in sorted(events, key=lambda e: e[0]):
            if e[1] == "det":
                t, _, cid, s, u, v, frame = e
                frame_no[cid] = frame if frame is not None else frame_no.get(cid, -1) + 1
                det = m["ballrig_msgs/msg/BallDetection"](header=Header(stamp=stamp(s), frame_id=f"camera_{cid}"),
                                                          frame=frame_no[cid], u=u, v=v, radius=0.0, confidence=1.0)
                put(f"/camera_{cid}/ball", "ballrig_msgs/msg/BallDetection", sensor, t, det)
            elif e[1] == "shot":
                t, _, sid, s = e
                shot = m["ballrig_msgs/msg/ShotEvent"](header=Header(stamp=stamp(s), frame_id="world"), shot_id=sid,
                                                        hitter="")
                put("/shots", "ballrig_msgs/msg/ShotEvent", default_qos, t, shot)
            else:
                t, _, track, s, xs, ys, sc, layout, frame_id = e
                msg = m["ballrig_msgs/msg/PoseKeypoints"](
                    header=Header(stamp=stamp(s), frame_id=frame_id), layout=layout, track_id=track, box_score=1.0,
                    x=np.array(xs, dtype=np.float32), y=np.array(ys, dtype=np.float32),
                    score=np.array(sc, dtype=np.float32))
                put("/pose/keypoints", "ballrig_msgs/msg/PoseKeypoints", sensor, t, msg)
        w.finish()
    os.replace(partial, out)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("recording", help="a ROS 1 .bag, or a rosbag2 folder (.db3 or .mcap)")
    ap.add_argument("mapping", help="TOML: which topics and fields are detections, camera_info and poses")
    ap.add_argument("--out", required=True, help="the session MCAP to write")
    a = ap.parse_args()
    try:
        events, skipped = convert(a.recording, a.mapping, a.out)
    except Refused as e:
        print(f"bag_to_session: {e}", file=sys.stderr)
        return 2
    n = {k: sum(1 for e in events if e[1] == k) for k in ("det", "pose", "shot")}
    print(f"{a.out}: {n['det']} detections, {n['pose']} pose frames, {n['shot']} shot events; "
          f"skipped {sum(skipped.values())} {skipped or ''}".rstrip())
    return 0


if __name__ == "__main__":
    sys.exit(main())
