"""rosbags messages to the plain form `ballrig info --dump` prints."""
import numpy as np

# Fields declared float32 in ballrig_msgs: compared at float32 precision.
F32 = {"radius", "confidence", "box_score", "x", "y", "score"}


def header(h):
    return {"stamp_ns": h.stamp.sec * 1_000_000_000 + h.stamp.nanosec, "frame_id": h.frame_id}


def vec(v):
    return [v.x, v.y, v.z]


def to_plain(msgtype, m):
    if msgtype == "tf2_msgs/msg/TFMessage":
        return {"transforms": [
            {
                "header": header(t.header),
                "child_frame_id": t.child_frame_id,
                "translation": vec(t.transform.translation),
                "rotation": [t.transform.rotation.x, t.transform.rotation.y,
                             t.transform.rotation.z, t.transform.rotation.w],
            } for t in m.transforms]}
    if msgtype == "sensor_msgs/msg/CameraInfo":
        return {
            "header": header(m.header), "height": m.height, "width": m.width,
            "distortion_model": m.distortion_model, "d": list(m.d), "k": list(m.k),
            "r": list(m.r), "p": list(m.p), "binning_x": m.binning_x, "binning_y": m.binning_y,
            "roi": [m.roi.x_offset, m.roi.y_offset, m.roi.height, m.roi.width, m.roi.do_rectify],
        }
    out = {}
    for name in m.__dataclass_fields__:
        if name == "__msgtype__":
            continue
        v = getattr(m, name)
        if name == "header":
            out[name] = header(v)
        elif hasattr(v, "x") and hasattr(v, "z") and not isinstance(v, np.ndarray):
            out[name] = vec(v)
        elif isinstance(v, np.ndarray):
            out[name] = v.tolist()
        else:
            out[name] = v
    return out


def same(a, b, key=""):
    """Exact equality, float32 fields at float32 precision."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), (key, a, b)
        for k in a:
            same(a[k], b[k], k)
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), (key, a, b)
        for x, y in zip(a, b):
            same(x, y, key)
    elif isinstance(a, float) or isinstance(b, float):
        if key in F32:
            assert np.float32(a) == np.float32(b), (key, a, b)
        else:
            assert float(a) == float(b), (key, a, b)
    else:
        assert a == b, (key, a, b)
