"""A training run's checkpoint: one versioned record of everything the run carries on with, written so that a kill
or a full disk never costs the last good one (the last two are kept), read back with one line naming what is wrong.

The record is a plain dict of tensors, numbers and lists (`torch.load(weights_only=True)` reads it, nothing is
unpickled): `format`, `qnav_version`, the `network` it trained, and the loop's state, which `Checkpoint` alone
writes and reads back.
"""

from __future__ import annotations

import contextlib
import errno
import json
import logging
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict
from torchrl.objectives import HardUpdate

import qnav
from qnav.agents.dqn import load_replay_state, replay_state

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


@dataclass
class Progress:
    """How far a run has come: what the loop counts, and what a checkpoint keeps of it."""

    frames: int = 0  # collected
    updates: int = 0  # gradient steps
    batches: int = 0  # collector batches (the logging cadence counts on over a resume)
    history: list[dict[str, float]] = field(default_factory=list)  # the learning curve: one row per logged batch
    learning_starts: int = 0  # the frame the updates start at (not kept: warm-up again when the replay is not)


class Checkpoint:
    """A DQN run's checkpoint in `run_dir`: `save` writes the loop's parts (`qnav.training.loop.Parts`) and its
    `Progress`; `resume` and `resume_collection` read the same keys back (the only place that names them).

    A resumed run is the uninterrupted one bit for bit: networks, optimizer and lr schedule, exploration, the
    target updater's count, the weights' average, the replay memory (with its priorities), the worlds (in this
    process, or in the collector processes), the collector's carried step and every generator."""

    def __init__(self, run_dir: Path, network: dict[str, Any], run_id: str | None, keep_replay: bool) -> None:
        self.run_dir, self.network, self.run_id, self.keep_replay = run_dir, network, run_id, keep_replay
        found = latest_checkpoint(run_dir)
        self.record, self.path = found if found is not None else (None, run_dir / CHECKPOINT)

    def save(self, parts: Any, collector: Any, progress: Progress) -> None:
        record = {
            "loss": parts.loss_module.state_dict(),
            "optimizer": parts.optimizer.state_dict(),
            "egreedy": parts.exploration.state_dict(),
            "frames": progress.frames,
            "updates": progress.updates,
            "batches": progress.batches,
            "history": progress.history,
            "torch_rng": torch.get_rng_state(),
            "mlflow_run_id": self.run_id,
        }
        if isinstance(parts.target_updater, HardUpdate):
            record["target_counter"] = parts.target_updater.counter
        if parts.lr_schedule is not None:
            record["lr_schedule"] = parts.lr_schedule.state_dict()
        if parts.weight_average is not None:
            record["weight_average"] = parts.weight_average.state_dict()
        if self.keep_replay:
            record["replay"] = replay_state(parts.replay)
        if parts.workers:
            record["collector"] = collector.state_dict()
        else:
            record |= {"world": parts.env.world.snapshot(), "carrier": collector._carrier.to_dict()}
        save_checkpoint(self.run_dir, record, self.network)

    def resume(self, parts: Any, warmup_frames: int) -> Progress:
        """The learner's parts as the checkpoint left them, and its progress; a fresh `Progress` without one."""
        state = self.record
        if state is None:
            return Progress(learning_starts=warmup_frames)
        try:
            parts.loss_module.load_state_dict(state["loss"])
            parts.optimizer.load_state_dict(state["optimizer"])
        except (RuntimeError, KeyError, ValueError) as error:  # tensors of other shapes, or other parameter groups
            raise CheckpointError(f"{self.path}: does not fit this run's networks ({first_line(error)})") from None
        if parts.lr_schedule is not None and "lr_schedule" in state:
            parts.lr_schedule.load_state_dict(state["lr_schedule"])
        parts.exploration.load_state_dict(state["egreedy"])
        if "target_counter" in state:
            parts.target_updater.counter = state["target_counter"]
        if parts.weight_average is not None and "weight_average" in state:
            parts.weight_average.load_state_dict(state["weight_average"])
        progress = Progress(state["frames"], state["updates"], state.get("batches", 0), state.get("history", []))
        if "replay" in state:
            load_replay_state(parts.replay, state["replay"])
        else:
            progress.learning_starts = progress.frames + warmup_frames
            log.info("the checkpoint holds no replay memory: it refills, and the run differs from an uninterrupted one")
        return progress

    def collector_state(self, workers: int) -> dict[str, Any] | None:
        """The collector processes' worlds and batches, for `make_collector` to carry on from."""
        return self.record.get("collector") if self.record is not None and workers else None

    def resume_collection(self, parts: Any, collector: Any) -> None:
        """The worlds, the collector's carried step and torch's generator, once the collector has started (its start
        reset the worlds and may have drawn random numbers)."""
        state = self.record
        if state is None:
            return
        if parts.workers and "collector" not in state:
            log.info("the checkpoint holds no collector processes' state: the run differs from an uninterrupted one")
        elif not parts.workers and "world" in state:  # the collector's carried step has no public setter
            parts.env.world.restore(state["world"])
            collector._carrier.update(TensorDict.from_dict(state["carrier"], batch_size=parts.env.batch_size))
        torch.set_rng_state(state["torch_rng"])
        log.info("resumed from %s at %d frames", self.path, state["frames"])
