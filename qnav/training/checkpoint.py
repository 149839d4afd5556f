"""A training run's checkpoint: one versioned record of everything the run carries on with, written so that a kill
or a full disk never costs the last good one (the last two are kept), read back with one line naming what is wrong.

The record is a plain dict of tensors, numbers and lists (`torch.load(weights_only=True)` reads it, nothing is
unpickled): `format`, `qnav_version`, the `network` it trained, and the loop's state (`qnav.training.loop`).
"""

from __future__ import annotations

import contextlib
import errno
import json
import logging
import os
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

import qnav

CHECKPOINT = "checkpoint.pt"
PREVIOUS = "checkpoint.previous.pt"  # the one before the last: a resume falls back on it if the last is damaged
FORMAT = 2  # 2: `format`, `qnav_version` and `network` recorded; 1: the same loop state without them
READABLE = (1, FORMAT)
log = logging.getLogger("qnav")


class CheckpointError(ValueError):
    """A checkpoint that cannot be resumed from; the message is one line that names the file."""


def first_line(error: BaseException) -> str:
    """An exception's message on one line (torch's and zipfile's span several)."""
    text = str(error).strip().splitlines()
    return f"{type(error).__name__}: {text[0]}" if text else type(error).__name__


def save_checkpoint(run_dir: Path, state: dict[str, Any], network: dict[str, Any]) -> Path:
    """Write `state` as `run_dir`'s checkpoint: into a temporary file first, then the last checkpoint becomes the
    previous one and the new one takes its place. A write that fails (a full disk) removes its partial file and
    leaves both earlier checkpoints as they were."""
    path, temporary = run_dir / CHECKPOINT, run_dir / f"{CHECKPOINT}.tmp"
    record = {"format": FORMAT, "qnav_version": qnav.__version__, "network": network, **state}
    try:
        with open(temporary, "wb") as file:
            torch.save(record, file)
    except OSError as error:
        with contextlib.suppress(OSError):
            temporary.unlink()
        if error.errno == errno.ENOSPC:
            kept = f"the last good checkpoint {path} is intact" if path.exists() else "no checkpoint was written yet"
            message = f"no space left on the device writing {path} ({kept}): free some, then resume={run_dir}"
            raise OSError(errno.ENOSPC, message, str(path)) from None
        raise
    if path.exists():
        os.replace(path, run_dir / PREVIOUS)
    os.replace(temporary, path)
    return path


def read_checkpoint(path: Path) -> dict[str, Any]:
    """One checkpoint file's record, or a `CheckpointError` naming the file and what is wrong with it."""
    try:
        record = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as error:  # truncated, garbled, not torch's format, or holding objects it will not unpickle
        raise CheckpointError(f"{path}: damaged, torch cannot read it ({first_line(error)})") from None
    if not isinstance(record, dict) or not {"frames", "loss", "optimizer"} <= record.keys():
        raise CheckpointError(f"{path}: not a qnav training checkpoint")
    written = record.get("format", 1)
    if written not in READABLE:
        version = record.get("qnav_version", "an unknown version")
        raise CheckpointError(
            f"{path}: checkpoint format {written} (qnav {version}), which qnav {qnav.__version__} cannot resume "
            f"(it reads formats {', '.join(map(str, READABLE))}): start a new run"
        )
    return record


def latest_checkpoint(run_dir: Path) -> tuple[dict[str, Any], Path] | None:
    """The newest checkpoint in `run_dir` that reads, else the previous one (saying why); None when none was
    written. A `CheckpointError` (one line, each file named) when every one there is damaged."""
    problems = []
    for path in (run_dir / CHECKPOINT, run_dir / PREVIOUS):
        if not path.exists():
            continue
        try:
            record = read_checkpoint(path)
        except CheckpointError as error:
            problems.append(str(error))
            continue
        if problems:
            log.warning("%s: resuming from the previous checkpoint, %s", problems[0], path)
        return record, path
    if problems:
        raise CheckpointError("; ".join(problems))
    return None


def check_network(record: dict[str, Any], path: Path, network: dict[str, Any]) -> None:
    """A `CheckpointError` when the checkpoint trained another network than `network` (the run's config)."""
    trained = record.get("network")
    if trained is not None and trained != network:
        differ = sorted(k for k in trained.keys() | network.keys() if trained.get(k) != network.get(k))
        shown = ", ".join(f"{k}: {trained.get(k)!r} there, {network.get(k)!r} here" for k in differ)
        raise CheckpointError(f"{path}: trained another network than this run's config ({shown})")


def network_record(network_cfg: Any) -> dict[str, Any]:
    """A network config as the plain values a checkpoint holds (its enums as their names)."""
    return json.loads(json.dumps(asdict(network_cfg), default=str))
