"""Shared fixtures: the ballrig binary and the repository root."""
import json
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SHARED = ROOT.parent / "shared"


def pytest_configure(config):
    # A check that needs ../shared runs only when asked for (`-m shared`,
    # tests/interop.rs's ignored test, which .ci/run runs where ../shared
    # is present); there, what it needs missing is a failure, never a skip.
    config.addinivalue_line("markers", "shared: needs ../shared/data beside this clone")


@pytest.fixture(scope="session")
def shared_data():
    data = SHARED / "data"
    if not data.is_dir():
        pytest.fail(f"{data} is not beside this clone: this check needs it")
    return data


@pytest.fixture(scope="session")
def ballrig():
    exe = os.environ.get("BALLRIG_BIN")
    if not exe:
        pytest.fail("BALLRIG_BIN is not set: run these through `cargo test` (tests/interop.rs)")
    return exe


@pytest.fixture(scope="session")
def root():
    return ROOT


def dump(ballrig, session, tmp_path):
    """Every message ballrig reads from `session`, as dicts."""
    out = tmp_path / (Path(session).stem + ".jsonl")
    info = subprocess.run(
        [ballrig, "info", str(session), "--json", "-", "--dump", str(out)],
        capture_output=True, text=True,
    )
    summary = json.loads(info.stdout)
    with open(out) as f:
        return info.returncode, summary, [json.loads(line) for line in f]
