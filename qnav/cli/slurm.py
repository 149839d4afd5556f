"""Hydra's SLURM launcher (hydra-submitit-launcher), made to wait for every job and to say how each one ended.

`conf/hydra/launcher/slurm.yaml` names `hydra_plugins.qnav_launcher.SlurmLauncher` (Hydra takes launchers only
from its plugin namespace), whose `launch` is `launch` here. Over the plugin's own launcher this one:
- waits for all jobs, even when one fails, with a progress bar and a line per job as it ends;
- reads job states from `squeue --states=all` on a cluster without accounting storage, where submitit's `sacct`
  calls fail and would print a warning on every poll;
- ends FAILED or KILLED a job's MLflow run that SLURM stopped before qnav could (`scancel --signal=KILL`, a node
  lost, the memory limit), with the SLURM state as `qnav.error`;
- tags the sweep's parent run with the jobs that did not complete (`qnav.failed_jobs`) and exits 1 after the
  sweep's summary, instead of raising the first failure before the other jobs are collected.
"""

from __future__ import annotations

import functools
import logging
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hydra.core.singleton import Singleton
from hydra.core.utils import JobReturn, JobStatus, filter_overrides
from hydra_plugins.hydra_submitit_launcher import submitit_launcher
from hydra_plugins.hydra_submitit_launcher.config import BaseQueueConf
from omegaconf import OmegaConf
from tqdm import tqdm

from qnav.tracking.sweeps import Sweep

log = logging.getLogger(__name__)
INIT_KEYS = ("submitit_folder", "max_num_timeout")  # the executor's own arguments, not sbatch's
POLL_S = 2.0


@functools.cache
def accounting_enabled() -> bool:
    """Whether this cluster keeps accounting (`sacct` works): `scontrol show config` says which storage it has."""
    try:
        config = subprocess.run(["scontrol", "show", "config"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        return True  # keep submitit's own watcher
    return "accounting_storage/none" not in config


def queue_watcher() -> Any:
    """A submitit watcher that asks `squeue --states=all` (jobs the controller still holds, `MinJobAge`, 300 s by
    default) instead of `sacct`, for clusters without accounting storage."""
    from submitit.slurm.slurm import SlurmInfoWatcher

    class QueueWatcher(SlurmInfoWatcher):
        def _make_command(self) -> list[str] | None:
            ids = sorted({x.split("_")[0] for x in self._registered - self._finished})
            return ["squeue", "--states=all", "--format=%i|%T|%N", f"--jobs={','.join(ids)}"] if ids else None

        def read_info(self, string: bytes | str) -> dict[str, dict[str, str]]:
            text = string.decode() if isinstance(string, bytes) else string
            return super().read_info(text.replace("JOBID|STATE|NODELIST", "JobID|State|NodeList", 1))

    return QueueWatcher(delay_s=10)  # squeue is cheap: a state change shows within 10 s


def launch(
    launcher: submitit_launcher.SlurmLauncher, job_overrides: Sequence[Sequence[str]], initial_job_idx: int
) -> Sequence[JobReturn]:
    """Submit the jobs as one SLURM array, wait for all of them, and say how each ended."""
    import submitit

    assert launcher.config is not None
    params = dict(launcher.params)
    executor = submitit.AutoExecutor(
        cluster="slurm", folder=params.pop("submitit_folder"), slurm_max_num_timeout=params.pop("max_num_timeout", 0)
    )
    generic = set(OmegaConf.structured(BaseQueueConf).keys())  # timeout_min, mem_gb, ...: submitit maps them
    executor.update_parameters(**{k if k in generic else f"slurm_{k}": v for k, v in params.items()})
    sweep_dir = Path(str(launcher.config.hydra.sweep.dir))
    sweep_dir.mkdir(parents=True, exist_ok=True)

    overrides = {initial_job_idx + i: list(o) for i, o in enumerate(job_overrides)}
    swept = set(sweep.swept) if (sweep := Sweep.current()) else set()
    labels = {n: " ".join(varied(filter_overrides(o), swept)) for n, o in overrides.items()}
    state = Singleton.get_state()
    arguments = [(o, "hydra.sweep.dir", n, f"job_id_for_{n}", state) for n, o in overrides.items()]
    jobs = dict(zip(overrides, executor.map_array(launcher, *zip(*arguments, strict=True)), strict=True))
    if not accounting_enabled():
        watcher = queue_watcher()
        for job in jobs.values():
            job.watcher = watcher
            watcher.register_job(job.job_id)
    for number, job in jobs.items():
        log.info(f"SLURM job {job.job_id}: #{number} {labels[number]}")
    print(f"qnav: {len(jobs)} SLURM jobs submitted, their logs in {sweep_dir}/.submitit/", file=sys.stderr)

    results: dict[int, JobReturn] = {}
    failed: dict[int, str] = {}
    progress = bool(OmegaConf.select(launcher.config, "progress", default=True))
    with tqdm(total=len(jobs), desc="SLURM jobs", unit="job", disable=not progress) as bar:
        while len(results) < len(jobs):
            for number, job in jobs.items():
                if number in results or not job.done():
                    continue
                results[number], failure = collect(job)
                if failure:
                    failed[number] = failure
                bar.write(
                    f"qnav: SLURM job {job.job_id} (#{number} {labels[number]}): {failure or 'COMPLETED'}", sys.stderr
                )
                bar.update()
            if len(results) < len(jobs):
                time.sleep(POLL_S)
    if failed:
        close_orphans(failed, {n: j.job_id for n, j in jobs.items()})
        for number, failure in failed.items():
            print(f"qnav: sweep job #{number} ({labels[number]}) did not complete: {failure}", file=sys.stderr)
        raise SystemExit(1)  # the sweep's callback ends the parent run FAILED, with the summary of what ran
    return [results[n] for n in overrides]


def varied(overrides: list[str], swept: set[str]) -> list[str]:
    """A job's own values: the overrides of the keys its sweep varies (all of them when it varies none)."""
    return [o for o in overrides if o.partition("=")[0].lstrip("+~") in swept] or overrides


def collect(job: Any) -> tuple[JobReturn, str]:
    """The job's JobReturn, and how it failed ("" when it completed)."""
    try:
        return job.results()[0], ""
    except Exception as error:  # a failure of any kind is reported, not raised
        slurm_state = job.watcher.get_state(job.job_id, mode="force")
        lines = [line.strip() for line in str(error).splitlines() if line.strip()]
        last = next((line for line in reversed(lines) if line.startswith("qnav:")), lines[-1] if lines else "")
        outcome = JobReturn(status=JobStatus.FAILED)
        outcome._return_value = error
        return outcome, f"{slurm_state}: {last[:300]}"


def close_orphans(failed: dict[int, str], job_ids: dict[int, str]) -> None:
    """End the MLflow runs of failed jobs that stayed RUNNING (the process died before qnav could end them),
    and name the failed jobs on the parent run."""
    sweep = Sweep.current()
    if sweep is None:
        return
    from mlflow import MlflowClient

    client = MlflowClient(sweep.tracking_uri)
    running = f"tags.`mlflow.parentRunId` = '{sweep.parent_run_id}' and attributes.status = 'RUNNING'"
    for run in client.search_runs([sweep.experiment_id], running):
        number = int(run.data.tags.get("qnav.job", -1))
        if number in failed:
            client.set_tag(run.info.run_id, "qnav.error", f"SLURM job {job_ids[number]} ended {failed[number]}"[:5000])
            client.set_terminated(run.info.run_id, "KILLED" if failed[number].startswith("CANCELLED") else "FAILED")
    client.set_tag(sweep.parent_run_id, "qnav.failed_jobs", " ".join(f"#{n}" for n in sorted(failed)))
