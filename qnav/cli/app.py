"""What every subcommand shares: a Hydra entry point over conf/, typed and validated before any work."""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import functools
import logging
import math
import shutil
import signal
import sys
import threading
import types
import typing
from collections.abc import Callable
from enum import Enum
from pathlib import Path
from typing import Any, NoReturn

import hydra
from hydra import compose
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.hydra_config import HydraConfig
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import ChoiceSweep
from hydra.errors import HydraException
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from qnav.agents.config import choice_error
from qnav.cli import schema
from qnav.sim import ConfigError
from qnav.tracking import StoreLocked

log = logging.getLogger("qnav")
_started = False  # whether Hydra composed a config and ran a job (or a multirun's first callback)


def mark_started(value: bool = True) -> None:
    """Composition is over: a failure from here on is not a bad override (module-level: jobs pickle by name)."""
    global _started
    _started = value


def to_object(cfg: DictConfig) -> Any:
    """The composed config as its dataclasses, running their value checks (no NaN or infinity anywhere)."""
    check_finite(OmegaConf.to_container(cfg, resolve=True))
    return OmegaConf.to_object(cfg)


def check_finite(node: Any, path: str = "") -> None:
    """`ConfigError` naming the first float in a config tree that is NaN or infinite."""
    if isinstance(node, float) and not math.isfinite(node):
        raise ConfigError(f"{path}: must be a finite number, got {node}")
    children = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, child in children:
        check_finite(child, f"{path}[{key}]" if isinstance(key, int) else f"{path}.{key}" if path else str(key))


def run_dir() -> Path:
    """The Hydra run (or sweep job) directory of this job."""
    return Path(HydraConfig.get().runtime.output_dir)


def multirun_job() -> tuple[list[str], int | None] | None:
    """This job's command-line overrides and number when Hydra runs it as a multirun job; None in a single run."""
    hydra_cfg = HydraConfig.get()
    if hydra_cfg.mode != RunMode.MULTIRUN:
        return None
    return list(OmegaConf.to_container(hydra_cfg.overrides.task)), hydra_cfg.job.get("num")


def choice_field(node_type: Any, key: str) -> type[Enum] | None:
    """The enum of the field a dotted key names in a config dataclass (`algo.kind` -> `AlgoKind`), if it is one."""
    for part in key.split("."):
        if not dataclasses.is_dataclass(node_type):
            return None
        node_type = typing.get_type_hints(node_type).get(part)
        if typing.get_origin(node_type) in (types.UnionType, typing.Union):  # X | None
            present = [arg for arg in typing.get_args(node_type) if arg is not type(None)]
            node_type = present[0] if len(present) == 1 else None
        if typing.get_origin(node_type) is list:  # a list of choices: each item is checked
            node_type = typing.get_args(node_type)[0]
    return node_type if isinstance(node_type, type) and issubclass(node_type, Enum) else None


def check_choices(node_type: Any, args: list[str]) -> None:
    """A command-line value that is none of a choice field's members (`policy=potentail_field`, also inside a
    sweep) ends the command with one line naming the field and its choices, exit code 2, before Hydra composes
    anything (its own message for it spans five lines)."""
    parser = OverridesParser.create()
    for arg in args:
        if arg.startswith("-") or "=" not in arg:
            continue
        try:
            override = parser.parse_override(arg)
        except HydraException:
            continue  # Hydra reports it
        choices = choice_field(node_type, override.key_or_group)
        if choices is None or override.is_delete() or override.package is not None:
            continue
        value = override.value()
        values = value.list if isinstance(value, ChoiceSweep) else [value]
        for item in [part for v in values for part in (v if isinstance(v, list) else [v])]:
            if not isinstance(item, str) or item.startswith("${"):
                continue
            if item.removeprefix(f"{choices.__name__}.") not in choices.__members__:
                print(f"qnav: {choice_error(override.key_or_group, item, choices)}", file=sys.stderr)
                raise SystemExit(2)


def discard_run_dir() -> None:
    """Remove what Hydra made for a job that never started (its .hydra/ and log), leaving anything else."""
    out = run_dir()
    if not out.is_dir():
        return
    own = {".hydra", f"{HydraConfig.get().job.name}.log"}
    entries = {entry.name for entry in out.iterdir()}
    if entries <= own:
        for name in entries:
            if (out / name).is_dir():
                shutil.rmtree(out / name)
            else:
                (out / name).unlink()
        out, cwd = out.resolve(), Path.cwd().resolve()
        with contextlib.suppress(OSError):  # and the empty folders above it, up to the working directory
            out.rmdir()
            for folder in out.parents:
                if folder == cwd or cwd not in folder.parents:
                    break
                folder.rmdir()


def fail(message: str) -> NoReturn:
    """End a command on bad input before it started any work: one line, exit code 2, no run dir left."""
    discard_run_dir()
    print(f"qnav: {message}", file=sys.stderr)
    raise SystemExit(2)


class Terminated(KeyboardInterrupt):
    """SIGTERM (`kill`, SLURM's `scancel`) as an interruption: runs end KILLED, collector processes stop."""


def _terminate(signum: int, frame: Any) -> None:
    raise Terminated("SIGTERM")


def hydra_app(config_name: str) -> Callable[[Callable[[Any], Any]], Callable[[], Any]]:
    """Wrap `fn(cfg_object)` as the Hydra app of `conf/<config_name>.yaml`.

    A value that no world can have (`ConfigError`) ends the command with its message and exit code 2,
    before any run is created.
    """

    def decorate(fn: Callable[[Any], Any]) -> Callable[[], Any]:
        @functools.wraps(fn)
        def job(cfg: DictConfig) -> Any:
            mark_started()
            if threading.current_thread() is threading.main_thread():  # joblib's threads cannot install it
                signal.signal(signal.SIGTERM, _terminate)
            try:
                typed = to_object(cfg)
            except ConfigError as error:
                fail(f"invalid config: {error}")
            try:
                return fn(typed)
            except (OSError, StoreLocked) as error:  # a full disk (the run ended FAILED, its checkpoints kept), a lock
                full = isinstance(error, OSError) and error.errno == errno.ENOSPC
                if not (full or isinstance(error, StoreLocked)) or multirun_job() is not None:
                    raise
                print(f"qnav: {error.strerror if full else error}", file=sys.stderr)
                raise SystemExit(1) from None

        def main() -> Any:
            schema.register(config_name)
            check_choices(schema.SCHEMAS[config_name], sys.argv[1:])
            mark_started(False)
            try:
                return hydra.main(version_base="1.3", config_path=schema.CONF_DIR, config_name=config_name)(job)()
            except SystemExit as end:  # Hydra ends a config it cannot compose with code 1: bad input is 2
                if end.code == 1 and not _started:
                    raise SystemExit(2) from None
                raise
            except KeyboardInterrupt as stop:  # one line, the shell's exit code for the signal
                print(f"qnav: interrupted ({str(stop) or 'Ctrl-C'})", file=sys.stderr)
                raise SystemExit(143 if isinstance(stop, Terminated) else 130) from None

        return main

    return decorate


JOBLIB_LAUNCHER = "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher"
JOBLIB_FIXED = {"backend": (None, "loky"), "prefer": ("processes",), "require": (None,)}  # what Hydra's runs


def check_launcher(launcher: DictConfig) -> None:
    """Refuse, before a sweep starts anything, a joblib setting that Hydra's joblib launcher would ignore or fail
    on: it runs every job in a loky process of its own (no threads, no shared memory), one line, exit code 2."""
    if launcher.get("_target_") != JOBLIB_LAUNCHER:
        return
    for key, allowed in JOBLIB_FIXED.items():
        value = launcher.get(key)
        if value not in allowed:
            print(
                f"qnav: hydra.launcher.{key}={value}: Hydra's joblib launcher runs every job in a loky process of "
                f"its own whatever this says: drop hydra.launcher.{key}",
                file=sys.stderr,
            )
            raise SystemExit(2)


def sweep_overrides(config: DictConfig) -> list[str]:
    """What the basic sweeper expands: `hydra.sweeper.params` first, then the command line's overrides."""
    params = [f"{k}={v}" for k, v in (config.hydra.sweeper.get("params") or {}).items()]
    return params + [str(o) for o in config.hydra.overrides.task]


def job_configs(config: DictConfig, config_name: str) -> list[Any] | None:
    """Every job's config, typed and checked (exit code 2 on the first bad one); None: another sweeper than
    Hydra's basic one expands the jobs its own way."""
    if config.hydra.sweeper._target_ != "hydra._internal.core_plugins.basic_sweeper.BasicSweeper":
        return None
    parsed = OverridesParser.create().parse_overrides(sweep_overrides(config))
    jobs, typed = [job for batch in BasicSweeper.split_arguments(parsed, None) for job in batch], []
    for number, job in enumerate(jobs):
        try:
            typed.append(to_object(compose(config_name, overrides=job)))
        except (ConfigError, HydraException, OmegaConfBaseException) as error:
            print(f"qnav: sweep job #{number} ({' '.join(job)}) is invalid: {error}", file=sys.stderr)
            raise SystemExit(2) from None
    return typed
