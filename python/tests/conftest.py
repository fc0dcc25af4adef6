"""Shared fixtures: the repository paths and the command line the Python results are compared
with (the Rust binary `target/release/tiltlens`, or $TILTLENS_BIN)."""

import os
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SCENES = REPO / "scenes"


def cli_binary() -> str:
    b = os.environ.get("TILTLENS_BIN") or str(REPO / "target" / "release" / "tiltlens")
    if not Path(b).is_file():
        pytest.fail(f"the tiltlens binary {b} is missing: run `cargo build --release` (python/run_tests.sh does)")
    return b


@pytest.fixture(scope="session")
def tiltlens_bin() -> str:
    return cli_binary()


def run_cli(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    p = subprocess.run([cli_binary(), *args], capture_output=True, text=True)
    if check and p.returncode != 0:
        raise AssertionError(f"tiltlens {' '.join(args)} failed ({p.returncode}):\n{p.stderr}")
    return p
