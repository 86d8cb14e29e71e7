"""ballrig reads a session written by another writer that follows the spec:
the `mcap` package (lz4 chunks) and rosbags' CDR serializer, schemas spelled
the way other ROS tools spell them."""
import numpy as np
from mcap.writer import CompressionType, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from conftest import dump
from msgconv import same

SEP = "=" * 80
HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
TIME = "int32 sec\nuint32 nanosec\n"
POINT = "float64 x\nfloat64 y\nfloat64 z\n"
BALL = "std_msgs/Header header\nuint32 frame\nfloat64 u\nfloat64 v\nfloat32 radius\nfloat32 confidence\n"
SHOT = "std_msgs/Header header\nuint32 shot_id\nstring hitter\n"
BOUNCE = "std_msgs/Header header\nuint32 shot_id\nuint32 index\ngeometry_msgs/Point position\n"


def full(main, deps):
    # The `pkg/Dep` spelling (ROS 1 style), which readers must accept.
    return main + "".join(f"{SEP}\nMSG: {name}\n{text}" for name, text in deps)


def stamp(ts, ns):
    T = ts.types["builtin_interfaces/msg/Time"]
    return T(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def test_session_from_another_writer_reads(ballrig, tmp_path):
    ts = get_typestore(Stores.ROS2_HUMBLE)
    ts.register(get_types_from_msg(BALL, "ballrig_msgs/msg/BallDetection"))
    ts.register(get_types_from_msg(SHOT, "ballrig_msgs/msg/ShotEvent"))
    ts.register(get_types_from_msg(BOUNCE, "ballrig_msgs/msg/BallBounce"))
    Header = ts.types["std_msgs/msg/Header"]
    path = tmp_path / "third_party.mcap"
    t0 = 1_700_000_000_000_000_000
    expected = []
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.LZ4)
        w.start(profile="ros2", library="third-party-test")
        w.add_metadata("ballrig.session", {"format_version": "1", "ground_z": "0.02", "source": "import"})

        def schema(name, text, deps):
            return w.register_schema(name=name, encoding="ros2msg", data=full(text, deps).encode())

        def channel(topic, sid):
            return w.register_channel(topic=topic, message_encoding="cdr", schema_id=sid,
                                      metadata={"offered_qos_profiles": ""})

        tf_text, _ = ts.generate_msgdef("tf2_msgs/msg/TFMessage")
        ci_text, _ = ts.generate_msgdef("sensor_msgs/msg/CameraInfo")
        s_tf = w.register_schema(name="tf2_msgs/msg/TFMessage", encoding="ros2msg", data=tf_text.encode())
        s_ci = w.register_schema(name="sensor_msgs/msg/CameraInfo", encoding="ros2msg", data=ci_text.encode())
        s_ball = schema("ballrig_msgs/msg/BallDetection", BALL,
                        [("std_msgs/Header", HEADER), ("builtin_interfaces/Time", TIME)])
        s_shot = schema("ballrig_msgs/msg/ShotEvent", SHOT,
                        [("std_msgs/Header", HEADER), ("builtin_interfaces/Time", TIME)])
        s_bounce = schema("ballrig_msgs/msg/BallBounce", BOUNCE,
                          [("std_msgs/Header", HEADER), ("builtin_interfaces/Time", TIME),
                           ("geometry_msgs/Point", POINT)])

        TFMessage = ts.types["tf2_msgs/msg/TFMessage"]
        TS = ts.types["geometry_msgs/msg/TransformStamped"]
        Tr = ts.types["geometry_msgs/msg/Transform"]
        V3 = ts.types["geometry_msgs/msg/Vector3"]
        Q = ts.types["geometry_msgs/msg/Quaternion"]
        CI = ts.types["sensor_msgs/msg/CameraInfo"]
        ROI = ts.types["sensor_msgs/msg/RegionOfInterest"]
        # Camera 3 at x=-18 looking along +x (optical z = world x), camera 7 opposite.
        q_fwd = Q(x=-0.5, y=0.5, z=-0.5, w=0.5)
        q_back = Q(x=-0.5, y=-0.5, z=0.5, w=0.5)
        tf = TFMessage(transforms=[
            TS(header=Header(stamp=stamp(ts, t0), frame_id="world"), child_frame_id="camera_3",
               transform=Tr(translation=V3(x=-18.0, y=0.0, z=5.5), rotation=q_fwd)),
            TS(header=Header(stamp=stamp(ts, t0), frame_id="world"), child_frame_id="camera_7",
               transform=Tr(translation=V3(x=18.0, y=0.0, z=5.5), rotation=q_back)),
        ])
        c_tf = channel("/tf_static", s_tf)
        w.add_message(channel_id=c_tf, log_time=t0, publish_time=t0, sequence=0,
                      data=ts.serialize_cdr(tf, "tf2_msgs/msg/TFMessage"))
        for cam, model, d in [(3, "plumb_bob", [-0.1, 0.02, 0.0, 0.0, 0.0]),
                              (7, "rational_polynomial", [-0.1, 0.02, 0.001, 0.0, 0.0, 0.01, 0.0, 0.0])]:
            info = CI(header=Header(stamp=stamp(ts, t0), frame_id=f"camera_{cam}"), height=1024, width=1280,
                      distortion_model=model, d=np.array(d, dtype=np.float64),
                      k=np.array([1100.0, 0, 640, 0, 1100.0, 512, 0, 0, 1]),
                      r=np.eye(3).flatten(), p=np.array([1100.0, 0, 640, 0, 0, 1100.0, 512, 0, 0, 0, 1, 0]),
                      binning_x=0, binning_y=0,
                      roi=ROI(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
            w.add_message(channel_id=channel(f"/camera_{cam}/camera_info", s_ci), log_time=t0 + cam,
                          publish_time=t0, sequence=0, data=ts.serialize_cdr(info, "sensor_msgs/msg/CameraInfo"))

        Ball = ts.types["ballrig_msgs/msg/BallDetection"]
        chans = {cam: channel(f"/camera_{cam}/ball", s_ball) for cam in (3, 7)}
        c_shot = channel("/shots", s_shot)
        shot = ts.types["ballrig_msgs/msg/ShotEvent"](
            header=Header(stamp=stamp(ts, t0 + 10_000_000), frame_id="world"), shot_id=5, hitter="someone")
        w.add_message(channel_id=c_shot, log_time=t0 + 10_000_000, publish_time=t0 + 10_000_000, sequence=0,
                      data=ts.serialize_cdr(shot, "ballrig_msgs/msg/ShotEvent"))
        expected.append(("/shots", t0 + 10_000_000, {"header": {"stamp_ns": t0 + 10_000_000, "frame_id": "world"},
                                                      "shot_id": 5, "hitter": "someone"}))
        for k in range(50):
            for cam in (3, 7):
                t = t0 + 20_000_000 + k * 7_142_857 + cam * 1000
                det = Ball(header=Header(stamp=stamp(ts, t - 4_000_000), frame_id=f"camera_{cam}"),
                           frame=k, u=600.0 + k * 0.37, v=500.0 - k * 0.11, radius=np.float32(4.5),
                           confidence=np.float32(0.875))
                w.add_message(channel_id=chans[cam], log_time=t, publish_time=t - 1_000_000, sequence=k,
                              data=ts.serialize_cdr(det, "ballrig_msgs/msg/BallDetection"))
                expected.append((f"/camera_{cam}/ball", t, {
                    "header": {"stamp_ns": t - 4_000_000, "frame_id": f"camera_{cam}"}, "frame": k,
                    "u": 600.0 + k * 0.37, "v": 500.0 - k * 0.11, "radius": 4.5, "confidence": 0.875}))
        B = ts.types["ballrig_msgs/msg/BallBounce"]
        P = ts.types["geometry_msgs/msg/Point"]
        tb = t0 + 300_000_000
        b = B(header=Header(stamp=stamp(ts, tb), frame_id="world"), shot_id=5, index=1,
              position=P(x=6.5, y=-1.25, z=0.0535))
        w.add_message(channel_id=channel("/truth/bounce", s_bounce), log_time=tb, publish_time=tb, sequence=0,
                      data=ts.serialize_cdr(b, "ballrig_msgs/msg/BallBounce"))
        expected.append(("/truth/bounce", tb, {"header": {"stamp_ns": tb, "frame_id": "world"}, "shot_id": 5,
                                                "index": 1, "position": [6.5, -1.25, 0.0535]}))
        w.finish()

    code, summary, ours = dump(ballrig, path, tmp_path)
    assert code == 0, summary["problem_lines"]
    assert summary["problem_lines"] == []
    assert summary["metadata"]["ground_z"] == "0.02"
    assert summary["shots"] == 1
    assert {k: v["detections"] for k, v in summary["cameras"].items()} == {"3": 50, "7": 50}
    assert "Rational" in summary["cameras"]["7"]["calibration"]
    got = {(r["topic"], r["log_time"]): r["msg"] for r in ours}
    for topic, t, msg in expected:
        same(msg, got[(topic, t)])
