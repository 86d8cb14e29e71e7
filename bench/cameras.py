"""A session's cameras as a tracker outside ballrig reads them: from the
session MCAP alone, by rosbags, as ../shared/spec/session-format.md defines
them (`/tf_static`: world -> camera_<n>, translation the centre, rotation
world_R_camera; `/camera_<n>/camera_info`: K and plumb_bob distortion).

Each camera is a dict in the form of ballrig's `--export-tracks` cameras
(id, width, height, fx, fy, cx, cy, distortion, world_R_camera row-major,
center), so bench/ballgraph.py builds GTSAM cameras from either.
"""
import re
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader


def rotation(q):
    """Row-major rotation matrix of the unit quaternion q = (x, y, z, w)."""
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def read_cameras(session):
    """The session's cameras (the pose camera too), by id; a ValueError
    naming the file and what is missing where one has no pose or no
    intrinsics."""
    poses, infos = {}, {}
    with AnyReader([Path(session)]) as r:
        conns = [c for c in r.connections if c.topic == "/tf_static" or c.topic.endswith("/camera_info")]
        for conn, _, raw in r.messages(connections=conns):
            m = r.deserialize(raw, conn.msgtype)
            if conn.topic == "/tf_static":
                for tf in m.transforms:
                    hit = re.fullmatch(r"camera_(\d+)", tf.child_frame_id)
                    if hit and tf.header.frame_id == "world":
                        t, q = tf.transform.translation, tf.transform.rotation
                        poses[int(hit[1])] = ([t.x, t.y, t.z], rotation((q.x, q.y, q.z, q.w)))
            else:
                hit = re.fullmatch(r"/camera_(\d+)/camera_info", conn.topic)
                if hit:
                    infos.setdefault(int(hit[1]), m)
    out = {}
    for cid in sorted(set(poses) | set(infos)):
        if cid not in poses or cid not in infos:
            what = "/tf_static transform" if cid not in poses else "camera_info"
            raise ValueError(f"{session}: camera_{cid} has no {what}")
        center, R = poses[cid]
        ci = infos[cid]
        k = list(ci.k)
        d = [float(x) for x in ci.d] + [0.0] * max(0, 5 - len(ci.d))
        if ci.distortion_model != "plumb_bob":
            raise ValueError(f"{session}: camera_{cid}: distortion {ci.distortion_model!r}, "
                             "GTSAM's Cal3DS2 takes plumb_bob only")
        out[cid] = {"id": cid, "width": ci.width, "height": ci.height, "fx": k[0], "fy": k[4],
                    "cx": k[2], "cy": k[5], "distortion": d[:5],
                    "world_R_camera": R.reshape(-1).tolist(), "center": center}
    return out
