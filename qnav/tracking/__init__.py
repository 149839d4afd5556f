"""MLflow: the project's store, experiments, runs, flattened params. Only plain arguments come in."""

from __future__ import annotations

import contextlib
import hashlib
import os
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any
from unittest import mock

from qnav.cpu import mkl_shim_loaded

OUTPUTS = Path("outputs")
EXPERIMENT_KIND = ("mlflow.experimentKind", "custom_model_development")
HEARTBEAT = "qnav.heartbeat"  # tag: the unix time a live run's process last said it is alive
BEAT_EVERY_S = 60.0
STALE_AFTER_S = 180.0  # three missed beats: the run's process is gone (Optuna's heartbeat judges trials so)
LOCK_TRIES = 3  # opening a SQLite store another process holds locked: each try waits MLflow's busy timeout (20 s)


class StoreLocked(RuntimeError):
    """The SQLite store stayed locked by another process through every try; the message is one line."""


def retry_while_locked(uri: str, call: Any) -> Any:
    """`call()`, tried again while the SQLite store is locked by another process, `LOCK_TRIES` times at most."""
    import mlflow

    for attempt in range(1, LOCK_TRIES + 1):
        try:
            return call()
        except mlflow.exceptions.MlflowException as error:
            if "database is locked" not in str(error):
                raise
            if attempt == LOCK_TRIES:
                waited = f"{LOCK_TRIES} waits of 20 s"
                raise StoreLocked(
                    f"{uri}: locked by another process through {waited}: run this again once it is done"
                ) from None


def default_tracking_uri() -> str:
    """`MLFLOW_TRACKING_URI` when set, else the embedded store `sqlite:///outputs/mlflow.db`."""
    uri = os.environ.get("MLFLOW_TRACKING_URI", "").strip()
    if uri:
        return uri
    OUTPUTS.mkdir(exist_ok=True)
    return f"sqlite:///{(OUTPUTS / 'mlflow.db').resolve()}"


def point_at_store(tracking_uri: str | None, location: str | None) -> None:
    """Before reading a brain from MLflow (`runs:/...`, `models:/...`): use the store the command names."""
    from qnav.agents.brain import MLFLOW_URIS

    if location and location.startswith(MLFLOW_URIS):
        import mlflow

        mlflow.set_tracking_uri(tracking_uri or default_tracking_uri())


def experiment_name(tracking_cfg: Any, scenario_name: str) -> str:
    """The experiment a command's run goes into: `tracking.experiment`, else one per scenario, `qnav-<scenario>`."""
    return tracking_cfg.experiment or f"qnav-{scenario_name}"


def setup_experiment(tracking_uri: str | None, experiment: str) -> str:
    """Point MLflow at the store, create the experiment once (artifacts under outputs/mlartifacts), return its id."""
    import mlflow

    uri = tracking_uri or default_tracking_uri()
    mlflow.set_tracking_uri(uri)
    retry_while_locked(uri, mark_stale_runs)
    found = mlflow.get_experiment_by_name(experiment)
    if found is not None:
        return found.experiment_id
    location = None
    if uri.startswith("sqlite:///"):  # artifacts beside the database: outputs/mlartifacts/<experiment>
        location = (Path(uri.removeprefix("sqlite:///")).parent / "mlartifacts" / experiment).resolve().as_uri()
    try:
        experiment_id = mlflow.create_experiment(experiment, artifact_location=location, tags=dict([EXPERIMENT_KIND]))
    except mlflow.exceptions.MlflowException:  # created meanwhile by a parallel job
        experiment_id = mlflow.get_experiment_by_name(experiment).experiment_id
    return experiment_id


class Heartbeat:
    """A thread that tags run `run_id` with the time every `BEAT_EVERY_S` until stopped, so that a run whose
    process died (SIGKILL, a lost node) can be told from a live one; a store that is away just misses beats."""

    def __init__(self, run_id: str) -> None:
        from mlflow import MlflowClient

        self.run_id, self.client, self.stopped = run_id, MlflowClient(), threading.Event()
        self.beat()
        self.thread = threading.Thread(target=self._run, name=f"heartbeat-{run_id[:8]}", daemon=True)
        self.thread.start()

    def beat(self) -> None:
        with contextlib.suppress(Exception):
            self.client.set_tag(self.run_id, HEARTBEAT, str(int(time.time())))

    def _run(self) -> None:
        while not self.stopped.wait(BEAT_EVERY_S):
            self.beat()

    def stop(self) -> None:
        self.stopped.set()
        self.thread.join(timeout=10)


def mark_stale_runs() -> list[str]:
    """End KILLED every RUNNING run of the current store whose heartbeat is older than `STALE_AFTER_S` (its process
    died without ending it), saying so in tag `qnav.error` and on stderr; runs that never beat are left alone.
    Returns their ids."""
    import mlflow
    from mlflow import MlflowClient

    now, client, ended = time.time(), MlflowClient(), []
    running = mlflow.search_runs(
        search_all_experiments=True, filter_string="attributes.status = 'RUNNING'", output_format="list"
    )
    for run in running:
        beat = run.data.tags.get(HEARTBEAT)
        if beat is None or not beat.isdigit() or now - int(beat) < STALE_AFTER_S:
            continue
        since = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(int(beat)))
        client.set_tag(run.info.run_id, "qnav.error", f"no heartbeat since {since}: its process died")
        client.set_terminated(run.info.run_id, "KILLED")
        print(f"qnav: run {run.info.run_id} last beat at {since}: its process died, now KILLED", file=sys.stderr)
        ended.append(run.info.run_id)
    return ended


@contextlib.contextmanager
def tracked_run(**start_run: Any) -> Iterator[Any]:
    """`mlflow.start_run(**start_run)` that never stays RUNNING: a run that raises ends FAILED with the error
    kept (tag `qnav.error`, artifact `error.txt` with the traceback), one stopped by Ctrl-C or SIGTERM (`kill`,
    SLURM's `scancel`) ends KILLED; while it runs, its `Heartbeat` beats."""
    import mlflow

    with mlflow.start_run(**start_run) as run:
        heartbeat = Heartbeat(run.info.run_id)
        try:
            yield run
        except BaseException as error:
            interrupted = isinstance(error, KeyboardInterrupt)  # Ctrl-C, or SIGTERM (`qnav.cli.app.Terminated`)
            with contextlib.suppress(Exception):  # the store itself may be what failed
                message = f"{type(error).__name__}: {error}"
                if interrupted:
                    message = f"interrupted ({str(error) or 'Ctrl-C'})"
                mlflow.set_tag("qnav.error", message[:5000])
                if not interrupted:
                    mlflow.log_text(traceback.format_exc(), "error.txt")
            mlflow.end_run("KILLED" if interrupted else "FAILED")
            raise
        finally:
            heartbeat.stop()


def last_step(run_id: str, metric: str) -> int:
    """The largest step `metric` was logged at in run `run_id` (-1: never): a resumed run logs only after it."""
    from mlflow.tracking import MlflowClient

    return max((m.step for m in MlflowClient().get_metric_history(run_id, metric)), default=-1)


class MetricRows:
    """Rows of a run's metrics (one per step), sent to the store together every `every_s` seconds and on `flush`,
    each row with the time it was made: a SQLite store spends about 10 ms of CPU on a row logged alone, which at
    one row a collector batch was a tenth of a training run, and under 2 ms a row in batches."""

    def __init__(self, run_id: str | None, prefix: str, every_s: float = 10.0) -> None:
        self.run_id, self.prefix, self.every_s = run_id, prefix, every_s
        self.pending: list[Any] = []
        self.sent_at = time.monotonic()

    def add(self, step: int, row: Mapping[str, float]) -> None:
        if self.run_id is None:  # no run: nothing to send
            return
        from mlflow.entities import Metric

        now = int(time.time() * 1000)
        self.pending += [Metric(f"{self.prefix}{k}", float(v), now, step) for k, v in row.items()]
        if time.monotonic() - self.sent_at >= self.every_s:
            self.flush()

    def flush(self) -> None:
        """Send the pending rows (asynchronously: training goes on while the store writes them)."""
        if self.pending:
            log_batches(self.run_id, self.pending, synchronous=False)
        self.pending, self.sent_at = [], time.monotonic()


def log_batches(run_id: str, metrics: list[Any], synchronous: bool = True) -> None:
    """Log MLflow `Metric`s to run `run_id` in batches of MLflow's most metrics in one call (1000)."""
    from mlflow import MlflowClient

    client = MlflowClient()
    for start in range(0, len(metrics), 1000):
        client.log_batch(run_id, metrics=metrics[start : start + 1000], synchronous=synchronous)


def catch_up(run_id: str, history: list[dict[str, float]], prefix: str) -> int:
    """Log the rows of a run's metric history (one per step, `frames` its step) whose step the store lacks: those
    lost while the store was away, after MLflow's bounded retries. Returns how many rows were logged."""
    import mlflow
    from mlflow import MlflowClient
    from mlflow.entities import Metric

    mlflow.flush_async_logging()
    client, now = MlflowClient(), int(time.time() * 1000)
    have = {m.step for m in client.get_metric_history(run_id, f"{prefix}frames_per_s")}
    missing = [row for row in history if int(row["frames"]) not in have]
    metrics = [Metric(f"{prefix}{k}", float(v), now, int(row["frames"])) for row in missing for k, v in row.items()]
    log_batches(run_id, [m for m in metrics if m.key != f"{prefix}frames"])
    return len(missing)


def log_brain_model(brain_dir: Path, obs_dim: int, register_as: str | None = None) -> str:
    """Log a brain folder as the MLflow model `brain_model` of the active run (models from code, no pickle), with
    qnav's code inside it so that it installs where qnav is on no index (`model_code`); `register_as`: also a new
    version of that registered model. Returns the model's URI."""
    import tempfile

    import mlflow
    import numpy as np
    from mlflow.models import infer_signature

    from qnav.tracking.model_code import portable_model_arguments

    quiet = mock.patch.dict(os.environ, {"MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR": "false"})  # our own copy
    with quiet, tempfile.TemporaryDirectory() as folder:
        info = mlflow.pyfunc.log_model(
            name="brain_model",
            python_model=str(Path(__file__).with_name("brain_model.py")),
            artifacts={"brain": str(brain_dir)},
            signature=infer_signature(np.zeros((2, obs_dim), np.float32), np.zeros(2, dtype=np.int64)),
            registered_model_name=register_as,
            **portable_model_arguments(obs_dim, folder),
        )
    return info.model_uri


def flatten(config: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """{"algo": {"lr": 1e-3}} -> {"algo.lr": 1e-3}; lists are kept as their string."""
    flat: dict[str, Any] = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, f"{name}."))
        else:
            flat[name] = value
    return flat


def _git(*args: str) -> str | None:
    """A git command's output in qnav's own checkout (not the working directory's repository); None outside one."""
    try:
        out = subprocess.run(
            ["git", *args], capture_output=True, text=True, timeout=5, check=False, cwd=Path(__file__).parent
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def git_commit() -> str:
    """The commit qnav's code is at ("unknown" for an installed wheel)."""
    return _git("rev-parse", "HEAD") or "unknown"


# What decides a run's result: the package, its configs and sweeps, its build. Documentation and tests do not, so
# a study's reports copied into docs/ leave the code clean and a docs-only commit keeps its trained runs.
CODE_PATHS = ("qnav", "conf", "sweeps", "pyproject.toml")


def git_dirty() -> bool:
    """Whether qnav's tracked code (`CODE_PATHS`) differs from that commit (the run's code is then not the
    commit's)."""
    return bool(_git("status", "--porcelain", "--untracked-files=no", "--", *(f":/{p}" for p in CODE_PATHS)))


def code_version() -> str:
    """The git objects of `CODE_PATHS` at HEAD, hashed: the same for two commits that differ only outside the code
    ("unknown" outside a checkout)."""
    trees = _git("rev-parse", *(f"HEAD:{p}" for p in CODE_PATHS))
    return hashlib.sha1(trees.encode()).hexdigest()[:12] if trees else "unknown"


def code_tags() -> dict[str, str]:
    """The MLflow tags that say which code made a run, and with which matrix kernels (qnav/cpu.py)."""
    return {
        "mlflow.source.git.commit": git_commit(),
        "qnav.git_dirty": str(git_dirty()).lower(),
        "qnav.mkl_shim": str(mkl_shim_loaded()).lower(),
    }
