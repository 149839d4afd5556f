"""Hydra multirun -> MLflow: a parent run per sweep, one child run per job, a summary when the sweep ends.

`SweepCallback` is a Hydra callback (in `hydra.callbacks` of train.yaml and evaluate.yaml). It runs in the
process that launches the jobs: before any job starts it creates the MLflow store, the experiment and the
parent run (so parallel jobs never race on a fresh SQLite store) and exports the sweep to the environment that
every launcher (basic, joblib, submitit local or SLURM) hands to its jobs; when the sweep ends it writes the
summary into the parent run. Jobs attach themselves with `qnav.tracking.sweeps.open_experiment`.
"""

from __future__ import annotations

import atexit
import os
import secrets
import sys
import time
from pathlib import Path
from typing import Any

from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from qnav import tracking
from qnav.cli.app import check_launcher, job_configs, mark_started, sweep_overrides
from qnav.tracking import experiment_name
from qnav.tracking.sweeps import ENV, STUDY_PARENT_ENV, Sweep, finish_parent, start_parent


def sweep_definition(config: DictConfig) -> tuple[dict[str, str], tuple[str, ...]]:
    """The sweep's overrides as params (the command line's win) and the keys it varies."""
    params, swept, texts = {}, set(), sweep_overrides(config)
    for text, override in zip(texts, OverridesParser.create().parse_overrides(texts), strict=True):
        key = override.get_key_element().lstrip("+~")
        params[f"sweep.{key}"] = text.partition("=")[2]
        if override.is_sweep_override():
            swept.add(key)
    return params, tuple(sorted(swept))


def check_jobs(config: DictConfig, config_name: str) -> int:
    """Compose and validate every job's config before any job runs: a bad value in job 7 stops the sweep before
    job 0 has spent anything. Returns the number of jobs."""
    jobs = job_configs(config, config_name)
    return -1 if jobs is None else len(jobs)


class SweepCallback(Callback):
    def __init__(self, command: str) -> None:
        self.command = command
        self.sweep: Sweep | None = None
        self.heartbeat: tracking.Heartbeat | None = None  # the parent run's, while this process runs the sweep

    def __getstate__(self) -> dict[str, Any]:
        """Launchers pickle the callbacks with the jobs (submitit, SLURM): the heartbeat stays in this process."""
        return {**self.__dict__, "heartbeat": None}

    def on_multirun_start(self, config: DictConfig, config_name: str | None = None, **kwargs: Any) -> None:
        mark_started()
        check_launcher(config.hydra.launcher)
        try:
            jobs = check_jobs(config, config_name or self.command)
            self._start(config, jobs)
        except Exception as error:  # Hydra would only warn and run the jobs without their parent run
            print(f"qnav: cannot start the sweep's MLflow parent run: {type(error).__name__}: {error}", file=sys.stderr)
            raise SystemExit(1) from error

    def _start(self, config: DictConfig, jobs: int) -> None:
        uri = config.tracking.tracking_uri or tracking.default_tracking_uri()
        experiment_id = tracking.setup_experiment(uri, experiment_name(config.tracking, config.scenario.name))
        name = config.hydra.runtime.choices.get("sweep") or "multirun"
        sweep_id = f"{name}-{time.strftime('%Y%m%d-%H%M%S')}-{secrets.token_hex(2)}"
        sweep_dir = str(Path(str(config.hydra.sweep.dir)).resolve())
        tags = {"qnav.sweep_command": self.command, "qnav.sweep_dir": sweep_dir}
        if os.environ.get(STUDY_PARENT_ENV):  # an arm of `qnav study`: its sweep folds under the study's run
            tags["mlflow.parentRunId"] = os.environ[STUDY_PARENT_ENV]
        params, swept = sweep_definition(config)
        self.sweep = start_parent(uri, experiment_id, sweep_id, sweep_id, params, tags, swept)
        self.heartbeat = tracking.Heartbeat(self.sweep.parent_run_id)
        self.sweep.export()
        count = f"{jobs} jobs" if jobs >= 0 else "jobs"
        print(f"qnav: sweep {sweep_id}: parent run {self.sweep.parent_run_id}, {count} in {sweep_dir}")
        # A failed job ends a multirun before on_multirun_end: the parent run is then ended at exit, as FAILED.
        atexit.register(self._finish, config, True)

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        self._finish(config, failed=False)

    def _finish(self, config: DictConfig, failed: bool) -> None:
        if self.sweep is None:
            return
        sweep, self.sweep = self.sweep, None
        os.environ.pop(ENV, None)
        if self.heartbeat is not None:
            self.heartbeat.stop()
        metric, goal = config.tracking.sweep_metric, str(config.tracking.sweep_goal)
        plotted = list(dict.fromkeys([metric, "targets_per_1k", "contacts_per_1k", "collision_index_mean"]))
        frame, pooled = finish_parent(sweep, Path(str(config.hydra.sweep.dir)), metric, goal, plotted, failed)
        shown = [c for c in ("job", "status", metric) if c in frame.columns]
        print(f"qnav: sweep {sweep.sweep_id} done, {len(frame)} jobs:")
        if len(frame):
            print(frame[shown].to_markdown(index=False, floatfmt=".4g"))
        if len(pooled) < len(frame):  # some jobs differ only in their seed: the recipes, best first
            shown = [c for c in ("recipe", "runs", metric, f"{metric}_ci95") if c in pooled.columns]
            print("recipes pooled over training seeds (± a 95% t interval over them), best first:")
            print(pooled[shown].to_markdown(index=False, floatfmt=".4g"))
        print(f"qnav compare sweep={sweep.sweep_id}   # the whole table; the parent run holds the summary")
