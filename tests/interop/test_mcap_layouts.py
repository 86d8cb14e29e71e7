"""Every layout the MCAP specification allows reads as the original does.

A short simulated session (2 shots, ~9 s: what a layout changes does not
grow with the file) is rewritten by the Python `mcap` writer in every
combination of chunking, index types, repeated channels and schemas,
statistics, summary offsets and chunk compression. Each rewrite must give
exactly the original's messages in the original's order (`info --dump`),
with no problem and the read path the summary calls for, and rosbags must
count the same messages; a fast replay of each must give the original's
results, wall-clock fields aside. A file whose statistics claim more
messages than it holds is a named problem, not a silent short read."""
import itertools
import os
import json
import struct
import subprocess
from pathlib import Path

import pytest
from mcap.reader import NonSeekingReader, make_reader
from mcap.writer import CompressionType, IndexType, Writer
from rosbags.highlevel import AnyReader

COMPRESSIONS = {"none": CompressionType.NONE, "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}
INDEXES = {
    "all": IndexType.ALL,
    "none": IndexType.NONE,
    # Chunk index without the metadata index, and the reverse.
    "chunk+message": IndexType.CHUNK | IndexType.MESSAGE,
    "no-chunk": IndexType.MESSAGE | IndexType.METADATA | IndexType.ATTACHMENT,
}


def layouts():
    for chunked, index, channels, schemas, stats, offsets in itertools.product(
        [True, False], INDEXES, [True, False], [True, False], [True, False], [True, False]
    ):
        # Compression and the chunk and message indexes mean nothing
        # without chunks: unchunked files vary in the metadata index alone.
        if not chunked and index not in ("all", "none"):
            continue
        for comp in (COMPRESSIONS if chunked else ["none"]):
            yield dict(chunked=chunked, index=index, channels=channels, schemas=schemas,
                       stats=stats, offsets=offsets, compression=comp)


def name_of(layout):
    return "-".join(f"{k}_{v}" for k, v in layout.items()).replace("+", "_")


def rewrite(src, dst, layout, order=None):
    """`src` rewritten in `layout`; `order` permutes the messages."""
    with open(src, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        metadata = [(m.name, m.metadata) for m in reader.iter_metadata()]
        messages = list(reader.iter_messages(log_time_order=False))
    if order:
        messages = order(messages)
    with open(dst, "wb") as f:
        w = Writer(
            f,
            # Several chunks of the short session (some 0.5 MB), so the
            # chunk index has chunks to order and to skip.
            chunk_size=64 * 1024,
            compression=COMPRESSIONS[layout["compression"]],
            index_types=INDEXES[layout["index"]],
            repeat_channels=layout["channels"],
            repeat_schemas=layout["schemas"],
            use_chunking=layout["chunked"],
            use_statistics=layout["stats"],
            use_summary_offsets=layout["offsets"],
        )
        w.start(profile=header.profile, library="mcap-layout-test")
        for name, data in metadata:
            w.add_metadata(name, data)
        schema_ids, channel_ids = {}, {}
        for schema, channel, message in messages:
            if schema.id not in schema_ids:
                schema_ids[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channel_ids:
                channel_ids[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding, schema_ids[schema.id], channel.metadata)
            w.add_message(channel_ids[channel.id], message.log_time, message.data,
                          message.publish_time, message.sequence)
        w.finish()
    return len(messages)


def info(ballrig, session, tmp_path):
    out = tmp_path / (Path(session).stem + ".jsonl")
    run = subprocess.run([ballrig, "info", str(session), "--json", "-", "--dump", str(out)],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
    return json.loads(run.stdout), out.read_text()


# Fields that are the machine's, not the estimates'.
WALL_CLOCK = {"created", "wall_s", "speed_x", "compute", "end_to_end", "pacing", "machine",
              "steal_ms", "cores", "total_compute", "idle", "session"}


def scrub(v):
    if isinstance(v, dict):
        return {k: scrub(x) for k, x in v.items() if k not in WALL_CLOCK and not k.endswith("_us")}
    if isinstance(v, list):
        return [scrub(x) for x in v]
    return v


def replay(ballrig, session, out):
    run = subprocess.run([ballrig, "replay", str(session), "--fast", "--quiet", "--json", str(out)],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
    return scrub(json.loads(Path(out).read_text()))


def expected_path(layout):
    """The read path the reader should choose for `layout`: the chunk index
    where the summary lists the chunks, the channels with their schemas and
    the session's metadata; the linear scan otherwise."""
    indexed = (layout["chunked"] and layout["index"] == "all"
               and layout["channels"] and layout["schemas"])
    return "indexed" if indexed else "linear"


@pytest.fixture(scope="module")
def original(ballrig, root, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("original")
    src = tmp / "short.mcap"
    subprocess.run([ballrig, "simulate", "--shots", "2", "--seed", "11", "--out", str(src)],
                   check=True, capture_output=True)
    summary, dump = info(ballrig, src, tmp)
    return src, summary, dump, replay(ballrig, src, tmp / "results.json")


def replayed(layouts):
    """The layouts also replayed: the first of each chunking, index and
    compression class and every 8th, or all of them with
    BALLRIG_ALL_LAYOUT_REPLAYS=1. Every layout's decoded messages are
    compared with the original's, in order (the replay reads what `info
    --dump` writes); the replays check that end to end at a sixth of the
    cost."""
    if os.environ.get("BALLRIG_ALL_LAYOUT_REPLAYS") == "1":
        return [True] * len(layouts)
    seen, out = set(), []
    for i, l in enumerate(layouts):
        cls = (l["chunked"], l["index"], l["compression"])
        out.append(cls not in seen or i % 8 == 0)
        seen.add(cls)
    return out


LAYOUTS = list(layouts())
REPLAYED = replayed(LAYOUTS)


@pytest.mark.parametrize("layout,replayed", list(zip(LAYOUTS, REPLAYED)),
                         ids=[name_of(l) for l in LAYOUTS])
def test_every_layout_reads_and_replays_as_the_original(ballrig, original, tmp_path, layout, replayed):
    src, summary0, dump0, results0 = original
    path = tmp_path / "layout.mcap"
    written = rewrite(src, path, layout)
    summary, dump = info(ballrig, path, tmp_path)
    assert summary["problem_lines"] == [], summary["problem_lines"]
    assert summary["read"]["path"] == expected_path(layout), summary["read"]
    assert dump == dump0
    assert sum(n for _, _, n in summary["channels"]) == written
    # Independent counts: the `mcap` package's linear reader reads every
    # layout (its indexed one fails where schemas are not repeated);
    # rosbags reads where the summary repeats channels and schemas (it
    # refuses channels whose schemas are not in the summary, and reads none
    # from some files whose summary has no channels), and where it reads,
    # it must agree.
    with open(path, "rb") as f:
        assert sum(1 for _ in NonSeekingReader(f).iter_messages()) == written
    try:
        with AnyReader([path]) as reader:
            theirs = sum(1 for _ in reader.messages())
    except Exception:
        theirs = None
    assert theirs in (None, 0, written)
    if layout["channels"] and layout["schemas"]:
        assert theirs == written
    if replayed:
        assert replay(ballrig, path, tmp_path / "results.json") == results0


def test_out_of_order_file_reads_in_log_time_order_by_either_path(ballrig, original, tmp_path):
    """Messages written out of log-time order (each run of 50 reversed) come
    out in log-time order, ties in file order, through the chunk index and
    through the linear scan alike."""
    src, _, _, _ = original

    def shuffle(msgs):
        return [m for i in range(0, len(msgs), 50) for m in reversed(msgs[i:i + 50])]

    dumps = {}
    for path_kind, layout in [
        ("indexed", dict(chunked=True, index="all", channels=True, schemas=True, stats=True,
                         offsets=True, compression="zstd")),
        ("linear", dict(chunked=False, index="none", channels=False, schemas=False, stats=False,
                        offsets=False, compression="none")),
    ]:
        path = tmp_path / f"{path_kind}.mcap"
        rewrite(src, path, layout, order=shuffle)
        summary, dump = info(ballrig, path, tmp_path)
        assert summary["read"]["path"] == path_kind
        times = [json.loads(line)["log_time"] for line in dump.splitlines()]
        assert times == sorted(times)
        dumps[path_kind] = dump
    assert dumps["indexed"] == dumps["linear"]


def patch_statistics(path, extra):
    """Adds `extra` to the Statistics record's message count and clears the
    summary CRC (0: not checked), as a writer that lost messages would leave
    the file."""
    data = bytearray(Path(path).read_bytes())
    footer = len(data) - 8 - 29
    assert data[footer] == 0x02
    summary_start = struct.unpack_from("<Q", data, footer + 9)[0]
    at = summary_start
    while at < footer:
        op, n = data[at], struct.unpack_from("<Q", data, at + 1)[0]
        if op == 0x0B:
            count = struct.unpack_from("<Q", data, at + 9)[0]
            struct.pack_into("<Q", data, at + 9, count + extra)
            break
        at += 9 + n
    else:
        raise AssertionError("no statistics record")
    struct.pack_into("<I", data, footer + 25, 0)
    Path(path).write_bytes(bytes(data))


@pytest.mark.parametrize("chunked", [True, False])
def test_statistics_claiming_more_messages_is_a_named_problem(ballrig, original, tmp_path, chunked):
    src, _, _, _ = original
    path = tmp_path / "short.mcap"
    layout = dict(chunked=chunked, index="all", channels=True, schemas=True, stats=True,
                  offsets=True, compression="zstd")
    written = rewrite(src, path, layout)
    patch_statistics(path, 3)
    run = subprocess.run([ballrig, "info", str(path), "--json", "-"], capture_output=True, text=True)
    summary = json.loads(run.stdout)
    assert summary["problems"].get("incomplete") == 1, summary["problem_lines"]
    line = next(l for l in summary["problem_lines"] if ": incomplete: " in l)
    assert f"count {written + 3} messages" in line and str(written) in line, line
