"""rosbags' AnyReader, with no types registered by hand, reads every message
of the committed fixtures, and the values equal what ballrig's reader returns."""
import json
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

from conftest import dump
from msgconv import same, to_plain


@pytest.mark.parametrize("name", ["default.mcap", "heavy-spin.mcap"])
def test_rosbags_and_ballrig_read_the_same_messages(ballrig, root, tmp_path, name):
    session = root / "fixtures" / name
    code, summary, ours = dump(ballrig, session, tmp_path)
    assert code == 0 and summary["replayable"], summary["problem_lines"]
    assert summary["problem_lines"] == []

    theirs = []
    with AnyReader([session]) as reader:
        for conn, ts, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            theirs.append({"topic": conn.topic, "log_time": ts, "msg": to_plain(conn.msgtype, msg)})

    assert len(theirs) == len(ours) == sum(n for _, _, n in summary["channels"])
    # Equal log times may come in either order: compare sorted.
    key = lambda r: (r["topic"], r["log_time"], json.dumps(r["msg"], sort_keys=True))
    for a, b in zip(sorted(ours, key=key), sorted(theirs, key=key)):
        assert (a["topic"], a["log_time"]) == (b["topic"], b["log_time"])
        same(a["msg"], b["msg"])
    # ballrig yields log-time order across channels.
    times = [r["log_time"] for r in ours]
    assert times == sorted(times)


def test_rosbags_sees_the_session_metadata(root):
    from mcap.reader import make_reader

    with open(root / "fixtures" / "default.mcap", "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        stats = reader.get_summary().statistics
    assert meta["ballrig.session"]["format_version"] == "1"
    assert meta["ballrig.session"]["source"] == "simulator"
    assert stats.message_count > 0
