import os
import subprocess
import sys
from pathlib import Path

import qnav  # noqa: F401  (before torch: the tests run with the numerics the `qnav` command has, qnav/cpu.py)

# isort: split
import pytest
import torch
from helpers.cli import Qnav

torch.set_num_threads(1)
os.environ.setdefault("MLFLOW_TRACKING_URI", "")  # tests choose their own store
PYTHON_BIN = Path(sys.executable).parent


@pytest.fixture
def rng():
    return torch.Generator().manual_seed(1234)


@pytest.fixture
def run_qnav(tmp_path) -> Qnav:
    """The `qnav` command in a process of its own, run from `tmp_path` (tests/helpers/cli.py); a test that uses it
    is marked `subprocess`."""
    return Qnav(tmp_path)


def pytest_collection_modifyitems(items):
    for item in items:
        if "run_qnav" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.subprocess)


def starts_qnav(args) -> bool:
    """Whether a process's arguments start the qnav command (`python -m qnav.cli`, the `qnav` script)."""
    args = [str(a) for a in args] if isinstance(args, list | tuple) else str(args).split()
    return args[1:3] == ["-m", "qnav.cli"] or Path(args[0]) == PYTHON_BIN / "qnav"


class UnmarkedProcess(subprocess.Popen):
    def __init__(self, args, *more, **options):
        if starts_qnav(args):
            raise AssertionError("a test not marked subprocess starts qnav: mark it (make test-fast leaves it out)")
        super().__init__(args, *more, **options)


@pytest.fixture(autouse=True)
def qnav_processes_are_marked(request, monkeypatch):
    """A test of the fast tier (make test-fast) that starts the qnav command must say so with the `subprocess`
    marker (the run_qnav fixture adds it): each start costs seconds of imports."""
    if not any(request.node.get_closest_marker(m) for m in ("subprocess", "slow", "cluster")):
        monkeypatch.setattr(subprocess, "Popen", UnmarkedProcess)
