"""A tracker under test that is a ROS 2 node, on Cyclone DDS (not the rig's
RustDDS): it subscribes to the cameras' detections as a ROS 2 node would
(best effort, volatile, as sensor-data QoS; deep, so a descheduled
Python thread loses nothing) and answers every detection on /ballrig/prediction.

It tracks nothing: it states one fixed first landing, so what the rig
scores is known from the session's truth alone. Modes for the rig's tests:
  constant   answer each detection with the fixed landing (default)
  unknown    also answer a detection that was never sent (a wrong stamp)
  malformed  also publish, on the answer topic, a sample too short to be
             a LandingAnswer
  reliable   subscribe reliable, which the session's best-effort detection
             topics cannot match (the rig names the policy)
Prints "ready" when its readers and writer exist; on SIGTERM, once nothing
has arrived for 0.5 s, prints what it received, as JSON, to standard error.
"""

import argparse
import json
import signal
import sys
import threading
import time
from dataclasses import dataclass

from cyclonedds.core import Listener, Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from ballrig_ros2 import (
    FIRST_KNOWN,
    BallDetection,
    Header,
    LandingAnswer,
    Point,
    TFMessage,
    Vector3,
    dds_topic,
    time_of,
)


@dataclass
class Truncated(IdlStruct, typename="ballrig_msgs::msg::dds_::LandingAnswer_"):
    header: Header


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--domain", type=int, default=0)
    ap.add_argument("--cameras", required=True, help="camera indices, e.g. 0,1,2")
    ap.add_argument("--mode", default="constant")
    ap.add_argument("--landing", type=float, nargs=3, default=[0.0, 0.0, 0.0])
    a = ap.parse_args()

    dp = DomainParticipant(a.domain)
    reliability = (
        Policy.Reliability.Reliable(duration(milliseconds=100))
        if a.mode == "reliable"
        else Policy.Reliability.BestEffort
    )
    sensor = Qos(reliability, Policy.Durability.Volatile, Policy.History.KeepLast(1000))
    answers_qos = Qos(
        Policy.Reliability.Reliable(duration(milliseconds=100)),
        Policy.Durability.Volatile,
        Policy.History.KeepLast(1000),
    )
    out_topic = Topic(dp, dds_topic("/ballrig/prediction"), LandingAnswer)
    out = DataWriter(dp, out_topic, qos=answers_qos)
    bad = None
    if a.mode == "malformed":
        # Another participant: one participant cannot hold two types under
        # one topic name.
        dp2 = DomainParticipant(a.domain)
        bad = DataWriter(dp2, Topic(dp2, dds_topic("/ballrig/prediction"), Truncated), qos=answers_qos)
    got = {"detections": 0, "by_camera": {}, "tf_static": 0}
    lock = threading.Lock()
    # When the last sample was taken: the counts are printed once none has
    # come for a while, so a SIGTERM sent as the publisher finishes does not
    # cut off what is still on its way or queued in the reader.
    last = [time.monotonic()]
    x, y, z = a.landing

    def answer(det: BallDetection):
        zero = Point(0.0, 0.0, 0.0)
        out.write(
            LandingAnswer(
                header=det.header,
                flags=FIRST_KNOWN,
                bounces_seen=0,
                estimate_stamp=det.header.stamp,
                position=zero,
                velocity=Vector3(0.0, 0.0, 0.0),
                spin=Vector3(0.0, 0.0, 0.0),
                first_landing=Point(x, y, z),
                first_landing_stamp=det.header.stamp,
                second_landing=zero,
                second_landing_stamp=time_of(0),
            )
        )

    class OnData(Listener):
        def on_data_available(self, reader):
            for det in reader.take(N=64):
                # A writer's unregistration arrives as a sample with no data.
                if not isinstance(det, BallDetection):
                    continue
                with lock:
                    last[0] = time.monotonic()
                    got["detections"] += 1
                    c = got["by_camera"]
                    c[det.header.frame_id] = c.get(det.header.frame_id, 0) + 1
                    first = got["detections"] == 1
                answer(det)
                if first and a.mode == "unknown":
                    wrong = Header(stamp=time_of(1), frame_id="no_such_camera")
                    answer(BallDetection(wrong, 0, 0.0, 0.0, 0.0, 0.0))
                if first and bad is not None:
                    bad.write(Truncated(header=det.header))

    readers = [
        DataReader(
            dp,
            Topic(dp, dds_topic(f"/camera_{n}/ball"), BallDetection),
            qos=sensor,
            listener=OnData(),
        )
        for n in (int(c) for c in a.cameras.split(","))
    ]
    # The calibration, as a tf2 listener subscribes to it: reliable and
    # transient local, so what was published before this node joined is
    # delivered to it.
    latched = Qos(
        Policy.Reliability.Reliable(duration(milliseconds=100)),
        Policy.Durability.TransientLocal,
        Policy.History.KeepLast(1),
    )

    class OnTf(Listener):
        def on_data_available(self, reader):
            for m in reader.take(N=8):
                if isinstance(m, TFMessage):
                    with lock:
                        got["tf_static"] += 1

    readers.append(DataReader(dp, Topic(dp, dds_topic("/tf_static"), TFMessage), qos=latched, listener=OnTf()))
    done = threading.Event()

    def stop(*_):
        done.set()

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    print("ready", flush=True)
    done.wait()
    # Quiet for 0.5 s (at most 10 s of waiting): every sample delivered is
    # counted.
    until = time.monotonic() + 10.0
    while time.monotonic() < until:
        with lock:
            quiet = time.monotonic() - last[0]
        if quiet >= 0.5:
            break
        time.sleep(0.05)
    with lock:
        print(json.dumps(got), file=sys.stderr, flush=True)
    del readers


if __name__ == "__main__":
    main()
