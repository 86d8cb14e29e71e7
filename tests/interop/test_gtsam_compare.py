"""bench/gtsam_compare.py feeds iSAM2 the detections ballrig's tracker used,
and starts the track as ballrig does: with the detections ballrig buffered
until it could start it, the first of them holding the prior on the first
state (centred on the track-start fit, which is that state's). Until session
7 it skipped them and put that prior on a state ~10 ms later."""
import json
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
from ballgraph import Model  # noqa: E402
from gtsam_compare import key_of, run_isam, shot_of, truth_of  # noqa: E402


def test_isam_chain_starts_where_ballrigs_track_does(ballrig, root, tmp_path):
    session = root / "fixtures/default.mcap"
    trace_f, export = tmp_path / "trace.jsonl", tmp_path / "tracks.json"
    out = subprocess.run([ballrig, "replay", str(session), "--fast", "--trace", str(trace_f), "--export-tracks", str(export)],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    trace = [json.loads(line) for line in open(trace_f)]
    doc = json.loads(export.read_text())
    shots, _, ends = truth_of(session)
    lines, track = shot_of(trace, doc, shots, ends, sorted(shots)[0])
    first_used = next(j for j, (_, line) in enumerate(lines) if line["used"])
    buffered = [line for _, line in lines[:first_used] if not line["used"]]
    # A shot's first detections are buffered before its track starts.
    in_track = {key_of(n["t"], n["cam"]) for n in track["nodes"]}
    assert any(key_of(line["t"], line["camera"]) in in_track for line in buffered)
    # A prefix is enough: the start and 150 more detections.
    _, times, _, chain = run_isam(doc, track, lines[: first_used + 150], Model(doc["model"]))
    ts = [n["t"] for n in chain]
    assert ts == sorted(ts), "GTSAM's chain is in stamp order"
    assert chain[0]["t"] == track["nodes"][0]["t"] and chain[0]["cam"] == track["nodes"][0]["cam"]
    assert len(chain) - len(times) >= 1, "the start's buffered detections went in with its first update"
