"""The Python wire client against the Rust codec: both directions, through
the golden datagrams rig/src/datagram.rs writes (clients/python/golden.json)."""

import json
import pathlib
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "clients" / "python"))
import ballrig_wire as w  # noqa: E402

GOLDEN = json.loads((ROOT / "clients" / "python" / "golden.json").read_text())


def made(c):
    k = c["kind"]
    if k == "detection":
        return w.Detection(c["seq"], c["wire_ns"], c["camera"], c["stamp_ns"], c["frame"],
                           c["u"], c["v"], c["radius"], c["confidence"], c["copy"])
    if k == "shot":
        return w.Shot(c["seq"], c["wire_ns"], c["id"], c["contact_ns"], c["copy"])
    if k == "pose":
        return w.Pose(c["seq"], c["wire_ns"], c["camera"], c["stamp_ns"], c["track"],
                      [tuple(x) for x in c["kp"]], c["copy"])
    if k == "prediction":
        if c["no_track"]:
            return w.Prediction(seq=c["seq"], no_track=True)
        return w.Prediction(seq=c["seq"], t=c["t"], p=tuple(c["p"]), v=tuple(c["v"]),
                            w=tuple(c["w"]), first=tuple(c["first"]),
                            second=tuple(c["second"]), first_observed=c["first_observed"],
                            second_observed=c["second_observed"], bounces=c["bounces"])
    raise ValueError(k)


@pytest.mark.parametrize("case", GOLDEN, ids=lambda c: c["kind"])
def test_python_writes_the_rust_bytes_and_reads_them_back(case):
    want = bytes.fromhex(case["hex"])
    if case["kind"] == "hello":
        assert w.encode_hello(case["name"], case["version"]) == want
        assert w.decode_hello(want) == (case["name"], case["version"])
        return
    m = made(case)
    if case["kind"] == "prediction":
        assert w.encode_prediction(m) == want
        assert w.decode_prediction(want) == m
    else:
        assert w.encode(m) == want
        assert w.decode(want) == m


@pytest.mark.parametrize("damage, kind", [
    (lambda b: b[:40], "truncated"), (lambda b: b + b"\0", "oversized"),
    (lambda b: b"X" + b[1:], "wrong_magic"), (lambda b: b[:4] + b"\x02" + b[5:], "bad_version"),
    (lambda b: b[:45] + bytes([b[45] ^ 1]) + b[46:], "bad_checksum"),
    (lambda b: b[:5] + b"\x09" + b[6:], "unknown_kind"),
])
def test_damage_is_named_as_the_rig_counts_it(damage, kind):
    good = bytes.fromhex(GOLDEN[0]["hex"])
    with pytest.raises(w.WireError) as e:
        w.decode(damage(good))
    assert e.value.kind == kind
