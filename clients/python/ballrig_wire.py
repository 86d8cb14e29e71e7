"""The ballrig wire protocol (docs/protocol.md), standard library only.

Encodes and decodes the same bytes as rig/src/datagram.rs, the reference:
the rig's detection, shot and pose datagrams (``BRGD``), a tracker's
predictions (``BRGP``) and its optional hello (``BRGH``). Little-endian,
fixed size, CRC-32 (IEEE, as ``zlib.crc32``) over everything before it.
"""

import struct
import zlib
from dataclasses import dataclass, field
from typing import List, Optional, Tuple

VERSION = 1
MAGIC, PREDICTION_MAGIC, HELLO_MAGIC = b"BRGD", b"BRGP", b"BRGH"
DETECTION, SHOT, POSE = 1, 2, 3
DETECTION_SIZE, POSE_SIZE, PREDICTION_SIZE, HELLO_SIZE = 72, 104, 164, 56
# Prediction flags.
FIRST_KNOWN, FIRST_OBSERVED, SECOND_KNOWN, SECOND_OBSERVED, NO_TRACK = 1, 2, 4, 8, 16


class WireError(ValueError):
    """A datagram that is not one: its ``kind`` names the damage as the rig
    counts it (truncated, oversized, wrong_magic, bad_version, bad_checksum,
    unknown_kind)."""

    def __init__(self, kind: str, detail: str):
        super().__init__(f"{kind}: {detail}")
        self.kind = kind


def _seal(body: bytes) -> bytes:
    return body + struct.pack("<I", zlib.crc32(body))


def _check(b: bytes, magic: bytes, size: int) -> None:
    if len(b) < size:
        raise WireError("truncated", f"{len(b)} bytes, want {size}")
    if len(b) > size:
        raise WireError("oversized", f"{len(b)} bytes, want {size}")
    if b[:4] != magic:
        raise WireError("wrong_magic", repr(b[:4]))
    if b[4] != VERSION:
        raise WireError("bad_version", str(b[4]))
    (crc,) = struct.unpack_from("<I", b, size - 4)
    if crc != zlib.crc32(b[: size - 4]):
        raise WireError("bad_checksum", f"{crc:08x}")


@dataclass
class Detection:
    seq: int
    wire_ns: int
    camera: int
    stamp_ns: int
    frame: int
    u: float
    v: float
    radius: float = 0.0
    confidence: float = 1.0
    copy: int = 0


@dataclass
class Shot:
    seq: int
    wire_ns: int
    id: int
    contact_ns: int
    copy: int = 0


@dataclass
class Pose:
    seq: int
    wire_ns: int
    camera: int
    stamp_ns: int
    track: int
    # Five (u, v, score): left shoulder, right shoulder, right elbow, right
    # wrist, hip centre.
    kp: List[Tuple[float, float, float]] = field(default_factory=list)
    copy: int = 0


def _head(kind: int, camera: int, copy: int, seq: int, wire_ns: int) -> bytes:
    return MAGIC + struct.pack("<BBBBQq", VERSION, kind, camera, copy, seq, wire_ns)


def encode(d) -> bytes:
    """A rig datagram's bytes."""
    if isinstance(d, Detection):
        body = _head(DETECTION, d.camera, d.copy, d.seq, d.wire_ns) + struct.pack(
            "<qIIddffI", d.stamp_ns, d.frame, 0, d.u, d.v, d.radius, d.confidence, 0)
    elif isinstance(d, Shot):
        body = _head(SHOT, 0, d.copy, d.seq, d.wire_ns) + struct.pack(
            "<qII", d.contact_ns, d.id, 0) + bytes(28)
    elif isinstance(d, Pose):
        flat = [x for k in d.kp for x in k]
        body = _head(POSE, d.camera, d.copy, d.seq, d.wire_ns) + struct.pack(
            "<qiI15f", d.stamp_ns, d.track, 0, *flat)
    else:
        raise TypeError(type(d))
    return _seal(body)


def decode(b: bytes):
    """A rig datagram (Detection, Shot or Pose); WireError if it is not one."""
    if len(b) < 6:
        raise WireError("truncated", f"{len(b)} bytes, want {DETECTION_SIZE}")
    if b[:4] != MAGIC:
        raise WireError("wrong_magic", repr(b[:4]))
    if b[4] != VERSION:
        raise WireError("bad_version", str(b[4]))
    size = {DETECTION: DETECTION_SIZE, SHOT: DETECTION_SIZE, POSE: POSE_SIZE}.get(b[5])
    if size is None:
        raise WireError("unknown_kind", str(b[5]))
    _check(b, MAGIC, size)
    _, _, kind, camera, copy, seq, wire_ns = struct.unpack_from("<4sBBBBQq", b, 0)
    if kind == DETECTION:
        stamp, frame, _, u, v, radius, conf = struct.unpack_from("<qIIddff", b, 24)
        return Detection(seq, wire_ns, camera, stamp, frame, u, v, radius, conf, copy)
    if kind == SHOT:
        contact, shot_id = struct.unpack_from("<qI", b, 24)
        return Shot(seq, wire_ns, shot_id, contact, copy)
    stamp, track, _ = struct.unpack_from("<qiI", b, 24)
    f = struct.unpack_from("<15f", b, 40)
    kp = [tuple(f[3 * i: 3 * i + 3]) for i in range(5)]
    return Pose(seq, wire_ns, camera, stamp, track, kp, copy)


@dataclass
class Prediction:
    """What a tracker states after the detection numbered ``seq`` (the
    newest it used). ``first`` and ``second`` are (x, y, z, t) or None;
    ``no_track`` says it states nothing."""

    seq: int
    t: float = 0.0
    p: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    v: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    w: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    first: Optional[Tuple[float, float, float, float]] = None
    second: Optional[Tuple[float, float, float, float]] = None
    first_observed: bool = False
    second_observed: bool = False
    bounces: int = 0
    no_track: bool = False


def encode_prediction(p: Prediction) -> bytes:
    flags = NO_TRACK if p.no_track else 0
    if p.first is not None:
        flags |= FIRST_KNOWN | (FIRST_OBSERVED if p.first_observed else 0)
    if p.second is not None:
        flags |= SECOND_KNOWN | (SECOND_OBSERVED if p.second_observed else 0)
    zero = (0.0, 0.0, 0.0, 0.0)
    body = PREDICTION_MAGIC + struct.pack(
        "<BBBBQd3d3d3d4d4d", VERSION, flags, p.bounces, 0, p.seq, p.t, *p.p, *p.v, *p.w,
        *(p.first or zero), *(p.second or zero))
    return _seal(body)


def decode_prediction(b: bytes) -> Prediction:
    _check(b, PREDICTION_MAGIC, PREDICTION_SIZE)
    _, _, flags, bounces, _, seq = struct.unpack_from("<4sBBBBQ", b, 0)
    f = struct.unpack_from("<d3d3d3d4d4d", b, 16)
    return Prediction(
        seq=seq, t=f[0], p=tuple(f[1:4]), v=tuple(f[4:7]), w=tuple(f[7:10]),
        first=tuple(f[10:14]) if flags & FIRST_KNOWN else None,
        second=tuple(f[14:18]) if flags & SECOND_KNOWN else None,
        first_observed=bool(flags & FIRST_OBSERVED),
        second_observed=bool(flags & SECOND_OBSERVED),
        bounces=bounces, no_track=bool(flags & NO_TRACK))


def encode_hello(name: str, version: str) -> bytes:
    def field_(s: str, n: int) -> bytes:
        raw = s.encode("utf-8")[:n]
        while raw:  # cut on a character boundary
            try:
                raw.decode("utf-8")
                break
            except UnicodeDecodeError:
                raw = raw[:-1]
        return raw.ljust(n, b"\0")
    return _seal(HELLO_MAGIC + bytes([VERSION, 0, 0, 0]) + field_(name, 32) + field_(version, 12))


def decode_hello(b: bytes) -> Tuple[str, str]:
    _check(b, HELLO_MAGIC, HELLO_SIZE)
    text = lambda r: r.split(b"\0", 1)[0].decode("utf-8", "replace")
    return text(b[8:40]), text(b[40:52])
