"""Every standard ROS 2 type ballrig writes has the fields, in order and of
the types, that ROS 2 Humble and Jazzy define (rosbags' ROS2_HUMBLE and
ROS2_JAZZY type stores), so a node built against either decodes ballrig's
files and `ros2 bag play` of them: both fixtures and an estimates MCAP,
every type in every channel's schema, dependencies included. The
ballrig_msgs types are checked against ros/ballrig_msgs/msg, the package a
ROS 2 workspace builds."""
import subprocess
from pathlib import Path

import pytest
from mcap.reader import make_reader
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

STORES = {"humble": Stores.ROS2_HUMBLE, "jazzy": Stores.ROS2_JAZZY}


def schemas(path):
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return {s.name: s.data.decode() for s in summary.schemas.values()}


def types_in(path):
    """Every type, with its fields, in the file's schemas (a schema carries
    its dependencies after `MSG:` lines)."""
    out = {}
    for name, text in schemas(path).items():
        out.update(get_types_from_msg(text, name))
    return out


def package_types(root):
    out = {}
    for msg in sorted((root / "ros/ballrig_msgs/msg").glob("*.msg")):
        out.update(get_types_from_msg(msg.read_text(), f"ballrig_msgs/msg/{msg.stem}"))
    return out


@pytest.fixture(scope="module")
def written(ballrig, root, tmp_path_factory):
    est = tmp_path_factory.mktemp("est") / "estimates.mcap"
    r = subprocess.run([ballrig, "replay", str(root / "fixtures/default.mcap"), "--fast", "--quiet", "--out", str(est)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    files = [root / "fixtures/default.mcap", root / "fixtures/heavy-spin.mcap", est]
    return {Path(f).name: types_in(f) for f in files}


@pytest.mark.parametrize("distro", sorted(STORES))
def test_every_standard_type_matches_the_distribution(written, distro):
    store = get_typestore(STORES[distro])
    checked, mismatches = set(), []
    for fname, types in written.items():
        for name, (_consts, fields) in types.items():
            if name.startswith("ballrig_msgs/"):
                continue
            assert name in store.fielddefs, f"{fname}: {name} is not a {distro} type"
            want = store.fielddefs[name][1]
            if fields != want:
                mismatches.append(f"{fname}: {name}: {fields} != {distro}'s {want}")
            checked.add(name)
    print(f"{distro}: {len(checked)} standard types, {len(mismatches)} mismatches: {sorted(checked)}")
    assert not mismatches, "\n".join(mismatches)
    # The types the README promises a ROS 2 user: calibration, transforms,
    # markers and what they are made of.
    for t in ["sensor_msgs/msg/CameraInfo", "tf2_msgs/msg/TFMessage", "visualization_msgs/msg/MarkerArray",
              "visualization_msgs/msg/Marker", "sensor_msgs/msg/CompressedImage", "visualization_msgs/msg/MeshFile"]:
        assert t in checked, t


def test_the_ballrig_types_written_are_the_packages(written, root):
    package = package_types(root)
    assert len(package) == 9, sorted(package)
    # A tracker's answer on ROS 2 (replay --dut-ros2): published by the
    # tracker, never in a file ballrig writes.
    answer = "ballrig_msgs/msg/LandingAnswer"
    assert answer in package
    seen = set()
    for fname, types in written.items():
        for name, definition in types.items():
            if name.startswith("ballrig_msgs/"):
                assert definition == package[name], f"{fname}: {name}"
                seen.add(name)
    assert seen == set(package) - {answer}, sorted(set(package) - seen)
