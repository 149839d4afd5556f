"""Where and how a command's runs are recorded (`tracking.*`): plain settings, checked before any run exists."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from enum import StrEnum
from urllib.parse import urlparse

from qnav.agents.config import check_positive
from qnav.sim import ConfigError

TRACKING_SCHEMES = ("sqlite", "http", "https", "postgresql", "mysql", "mssql", "databricks", "file")


class Direction(StrEnum):
    """Which way a figure is better: a sweep's ranking, a study's objective."""

    maximize = "maximize"
    minimize = "minimize"


def check_tracking_uri(field_name: str, uri: str | None) -> None:
    """An MLflow tracking URI (None: the default store), or a `ConfigError` naming the field."""
    if uri is None:
        return
    scheme = urlparse(uri).scheme.split("+")[0]
    if scheme not in TRACKING_SCHEMES:
        raise ConfigError(
            f"{field_name}: {uri!r} is not an MLflow tracking URI (e.g. sqlite:///outputs/mlflow.db, http://host:5000)"
        )


@dataclass
class StoreConfig:
    """The MLflow store a command reads or writes (`tracking.tracking_uri`, the same field in every command)."""

    tracking_uri: str | None = None  # null: $MLFLOW_TRACKING_URI, else sqlite:///outputs/mlflow.db

    def __post_init__(self) -> None:
        check_tracking_uri("tracking.tracking_uri", self.tracking_uri)

    def take_alias(self, alias: str | None) -> None:
        """`compare` and `ui` took a top-level `tracking_uri` before 2026-12-18: still honoured, with a warning."""
        if alias is None:
            return
        check_tracking_uri("tracking_uri", alias)
        if self.tracking_uri is not None and self.tracking_uri != alias:
            raise ConfigError("tracking_uri: the deprecated alias and tracking.tracking_uri differ: pass the latter")
        warnings.warn("tracking_uri= is deprecated: pass tracking.tracking_uri=", FutureWarning, stacklevel=2)
        self.tracking_uri = alias


@dataclass
class TrackingConfig(StoreConfig):
    experiment: str | None = None  # null: qnav-<scenario name>
    run_name: str | None = None  # null: <scenario>-<network>-<epsilon>-s<seed>
    log_every: int = 1  # collector batches per logged metric row
    checkpoint_every: int = 2_000_000  # frames between checkpoints (also one at the end): 4 in `make train`'s 8M
    checkpoint_replay: bool = True  # the replay memory in checkpoint.pt (its cost: BENCHMARKS.md); false: refilled
    sweep_metric: str = "reward_per_step"  # a multirun's parent run names the job best at this final metric
    sweep_goal: Direction = Direction.maximize
    register: bool = False  # train: register the brain as MLflow model qnav-<scenario> (models:/qnav-<scenario>/<v>)

    def __post_init__(self) -> None:
        super().__post_init__()
        check_positive(self, "tracking.", "log_every", "checkpoint_every")
