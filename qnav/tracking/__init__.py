"""MLflow: the project's store, experiments, runs, flattened params. Only plain arguments come in."""

from __future__ import annotations

import os
import subprocess
from collections.abc import Mapping
from pathlib import Path
from typing import Any

OUTPUTS = Path("outputs")
EXPERIMENT_KIND = ("mlflow.experimentKind", "custom_model_development")


def default_tracking_uri() -> str:
    """`MLFLOW_TRACKING_URI` when set, else the embedded store `sqlite:///outputs/mlflow.db`."""
    uri = os.environ.get("MLFLOW_TRACKING_URI", "").strip()
    if uri:
        return uri
    OUTPUTS.mkdir(exist_ok=True)
    return f"sqlite:///{(OUTPUTS / 'mlflow.db').resolve()}"


def setup_experiment(tracking_uri: str | None, experiment: str) -> str:
    """Point MLflow at the store, create the experiment once (artifacts under outputs/mlartifacts), return its id."""
    import mlflow

    uri = tracking_uri or default_tracking_uri()
    mlflow.set_tracking_uri(uri)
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


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5, check=False)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"
