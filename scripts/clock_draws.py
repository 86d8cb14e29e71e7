"""How well `ballrig calibrate --time-offsets` finds two cameras' clocks moved
by +-2 ms, over draws of what the cameras saw: the default fixture's shots
and rig (`simulate --shots 20 --seed 1 --profile competitive`) with
`--detection-seed D` (frame timing, clock offsets, pixel noise, dropout,
false positives drawn again), cameras 2 and 4's stamps moved by +2 and -2 ms
as tests/calibrate.rs moves the fixture's.

Per draw: each camera's error against the simulator's truth (against the
report's reference camera, as the test measures it), and the errors' chi^2
under the adjustment's own clock covariance (the report's
`bundle.clock_covariance_ms2`), which is about its degrees of freedom where
the errors are the data's noise and larger where they are bias.

    target/interop-venv/bin/python scripts/clock_draws.py --draws 11 13 15 \
        [--bin target/release/ballrig] [--dir /tmp/clock-draws]

Needs numpy and mcap (tests/interop/requirements.txt). About 1.5 min a draw
on the project's 2-vCPU VM.
"""

import argparse
import json
import struct
import subprocess
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap.writer import Writer

MOVED_MS = {2: 2.0, 4: -2.0}


def shift_stamps(src: Path, dst: Path, moved_ms: dict[int, float]) -> None:
    """Copies a session, each moved camera's detections' header stamps
    moved (log and publish times kept: the camera's clock is what is off)."""
    topics = {f"/camera_{c}/ball": round(ms * 1e6) for c, ms in moved_ms.items()}
    with open(src, "rb") as f, open(dst, "wb") as out:
        r = make_reader(f)
        w = Writer(out)
        h = r.get_header()
        w.start(profile=h.profile, library=h.library)
        for m in r.iter_metadata():
            w.add_metadata(m.name, m.metadata)
        summary = r.get_summary()
        schemas = {
            s.id: w.register_schema(s.name, s.encoding, s.data)
            for s in summary.schemas.values()
        }
        channels = {
            c.id: w.register_channel(
                c.topic, c.message_encoding, schemas[c.schema_id], c.metadata
            )
            for c in summary.channels.values()
        }
        for _, ch, msg in r.iter_messages(log_time_order=False):
            data = msg.data
            if ch.topic in topics:
                # CDR: 4 bytes of encapsulation, then std_msgs/Header's
                # stamp (int32 sec, uint32 nanosec).
                sec, ns = struct.unpack_from("<iI", data, 4)
                t = sec * 10**9 + ns + topics[ch.topic]
                data = bytearray(data)
                struct.pack_into("<iI", data, 4, t // 10**9, t % 10**9)
                data = bytes(data)
            w.add_message(
                channels[ch.id], msg.log_time, data, msg.publish_time, msg.sequence
            )
        w.finish()


def draw(bin_: str, d: int, work: Path) -> dict:
    raw, ses = work / f"seen-{d}-raw.mcap", work / f"seen-{d}.mcap"
    truth_json, rep_json = work / f"seen-{d}-sim.json", work / f"seen-{d}-cal.json"
    subprocess.run(
        [bin_, "simulate", "--shots", "20", "--seed", "1", "--profile", "competitive",
         "--detection-seed", str(d), "--out", str(raw), "--json", str(truth_json)],
        check=True, capture_output=True,
    )
    shift_stamps(raw, ses, MOVED_MS)
    subprocess.run(
        [bin_, "calibrate", str(ses), "--out", str(work / f"seen-{d}-cal.mcap"),
         "--time-offsets", "--json", str(rep_json)],
        check=True, capture_output=True,
    )
    sim = json.loads(truth_json.read_text())
    rep = json.loads(rep_json.read_text())
    truth = {
        int(k): c["clock_offset_us"] / 1e3 + MOVED_MS.get(int(k), 0.0)
        for k, c in sim["cameras"].items()
    }
    ref = int(rep["clock_reference"].split("_")[1])
    err = {
        int(n.split("_")[1]): c["clock_offset_ms"] - (truth[int(n.split("_")[1])] - truth[ref])
        for n, c in rep["cameras"].items()
        if c["after"]["n"] > 0
    }
    cov = rep["bundle"]["clock_covariance_ms2"]
    ids = [int(n.split("_")[1]) for n in cov["cameras"]]
    e = np.array([err[i] for i in ids])
    chi2 = float(e @ np.linalg.solve(np.array(cov["ms2"]), e))
    return {
        "draw": d,
        "reference": ref,
        "errors_ms": err,
        "std_ms": [rep["bundle"]["clock_std_ms"][f"camera_{i}"] for i in ids],
        "chi2": chi2,
        "dof": len(ids),
        "undone": rep["bundle"]["undone"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--draws", type=int, nargs="+", required=True)
    ap.add_argument("--bin", default="target/release/ballrig")
    ap.add_argument("--dir", default="/tmp/clock-draws")
    a = ap.parse_args()
    work = Path(a.dir)
    work.mkdir(parents=True, exist_ok=True)
    rows = []
    for d in a.draws:
        r = draw(a.bin, d, work)
        rows.append(r)
        errs = " ".join(f"{v:+.3f}" for _, v in sorted(r["errors_ms"].items()))
        worst = max(abs(v) for v in r["errors_ms"].values())
        print(
            f"draw {d}: against camera_{r['reference']} {errs} ms, largest {worst:.3f}; "
            f"std {min(r['std_ms']):.3f}-{max(r['std_ms']):.3f}; chi^2 {r['chi2']:.1f} "
            f"on {r['dof']}{' (adjustment undone)' if r['undone'] else ''}",
            flush=True,
        )
    worst = np.array([max(abs(v) for v in r["errors_ms"].values()) for r in rows])
    chi2, dof = sum(r["chi2"] for r in rows), sum(r["dof"] for r in rows)
    print(
        f"{len(rows)} draws: largest error within 0.2 ms in {(worst < 0.2).sum()}, "
        f"median {np.median(worst):.3f} ms, largest {worst.max():.3f} ms; "
        f"chi^2 {chi2:.1f} on {dof} degrees of freedom"
    )
    (work / "draws.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
