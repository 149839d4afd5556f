"""The `qnav` command in a process of its own, as a user runs it: what the end-to-end tests start."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

TINY = "debug=tiny"  # conf/debug/tiny.yaml: a training run through every stage in seconds
# A tune space fixes algo.total_frames by a value override, which wins over any config group, tiny's too: its
# trials are tiny with the frames named again after the space's
TINY_TRIAL = [TINY, "algo.total_frames=3072"]
# a tiny `qnav evaluate`; scenario.max_steps: whole episodes, so the run-on past the window is short
EVALUATE_TINY = ["num_envs=4", "steps=40", "seeds=[0,1]", "record_steps=20", "gif_every=10", "scenario.max_steps=100"]
EVALUATE_TINY.append("progress=false")


def command(*args: str) -> list[str]:
    return [sys.executable, "-m", "qnav.cli", *args]


def default_sigint() -> None:
    """Ctrl-C reaches the child even when the tests themselves run with SIGINT ignored (in the background)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


class Qnav:
    """`qnav <args>` run from `cwd` (its outputs/ land there), with no MLflow store but what a command names:
    `store` is one in `cwd` (mlflow.db); `train` is a tiny training run into it."""

    def __init__(self, cwd: Path):
        self.cwd = cwd
        self.store = f"sqlite:///{cwd / 'mlflow.db'}"

    def environment(self, env: dict[str, str] | None) -> dict[str, str]:
        return {**os.environ, "MLFLOW_TRACKING_URI": "", **(env or {})}

    def __call__(self, *args: str, env: dict[str, str] | None = None, timeout: float = 600):
        """Run it to the end: the finished process, its stdout and stderr as text."""
        return subprocess.run(
            command(*args), capture_output=True, text=True, timeout=timeout, cwd=self.cwd, env=self.environment(env)
        )

    def start(self, *args: str, env: dict[str, str] | None = None, **popen) -> subprocess.Popen:
        """Start it and return at once (`popen`: Popen's stdout, stderr, ...; text by default)."""
        popen.setdefault("text", True)
        return subprocess.Popen(
            command(*args), cwd=self.cwd, env=self.environment(env), preexec_fn=default_sigint, **popen
        )

    def train_args(self, *overrides: str) -> list[str]:
        return ["train", TINY, f"tracking.tracking_uri={self.store}", *overrides]

    def train(self, *overrides: str, **run):
        """A tiny `qnav train` into `store`, run to the end; `overrides` come after the tiny run's."""
        return self(*self.train_args(*overrides), **run)

    def start_train(self, *overrides: str, **popen) -> subprocess.Popen:
        """A tiny `qnav train` into `store`, left running."""
        return self.start(*self.train_args(*overrides), **popen)
