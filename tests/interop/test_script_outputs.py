"""Every Python script that writes a file refuses an output that is one of
its inputs (the same path, a hard link, a symlink, a file inside an input
folder) or another of its outputs, naming the flag, before it writes
anything: the inputs are byte for byte as they were. (ros/bag_to_session.py
has its own test in test_bag_import.py; all share clients/python/ballrig_paths.py.)"""
import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def digest(p):
    return hashlib.sha256(Path(p).read_bytes()).hexdigest()


def run(script, *args):
    return subprocess.run([sys.executable, str(ROOT / script), *map(str, args)],
                          capture_output=True, text=True, timeout=120)


def test_gtsam_compare_never_writes_over_its_session(ballrig, tmp_path):
    session = tmp_path / "s.mcap"
    shutil.copy(ROOT / "fixtures/default.mcap", session)
    before = digest(session)
    hard = tmp_path / "hard.json"
    os.link(session, hard)
    soft = tmp_path / "soft.json"
    soft.symlink_to(session)
    for flags, says in [
        (["--json", session], "--json"),
        (["--json", hard], "--json"),
        (["--dump", soft], "--dump"),
        (["--json", tmp_path / "x.json", "--dump", tmp_path / "x.json"], "also --json's output"),
    ]:
        r = run("bench/gtsam_compare.py", session, "--ballrig", ballrig, "--shots", "1", *flags)
        assert r.returncode != 0, (flags, r.stdout)
        assert says in r.stderr and "nothing was written" in r.stderr, (flags, r.stderr)
        assert digest(session) == before, flags
    assert not (tmp_path / "x.json").exists()


def test_train_never_writes_over_its_datasets(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    (data / "shots.npz").write_bytes(b"a dataset")
    test = tmp_path / "held-out.npz"
    test.write_bytes(b"held out")
    link = tmp_path / "model.onnx"
    link.symlink_to(test)
    for out, says in [
        (data / "spin_tcn.onnx", "inside the --data dataset"),
        (link, "is the --test dataset"),
        (tmp_path / "spin_tcn.json", "also --out's output"),
    ]:
        r = run("training/train.py", "--data", data, "--test", test, "--out", out)
        assert r.returncode != 0, (out, r.stdout)
        assert says in r.stderr and "nothing was written" in r.stderr, (out, r.stderr)
    assert (data / "shots.npz").read_bytes() == b"a dataset"
    assert test.read_bytes() == b"held out"
    assert sorted(p.name for p in data.iterdir()) == ["shots.npz"]
