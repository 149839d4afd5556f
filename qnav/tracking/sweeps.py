"""Parent and child runs of a sweep or a study, and the summary its parent run gets at the end.

A sweep is one parent run (tag `qnav.sweep_id`, the sweep's overrides as params) and one child run per job
(tag `mlflow.parentRunId`), so MLflow's runs table folds the jobs under their sweep. Plain arguments only: the
Hydra side lives in `qnav.cli.sweep` (and `qnav.cli.app.multirun_job`, which tells a job its overrides).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import pandas as pd
from mlflow.entities import Metric

from qnav.eval.metrics import POOL_IGNORE
from qnav.tracking import experiment_name, setup_experiment

ENV = "QNAV_SWEEP"  # how a sweep's jobs, in whatever process a launcher starts, find their parent run
STUDY_PARENT_ENV = "QNAV_STUDY_PARENT"  # `qnav study` runs each arm as a sweep folded under the study's run
SUMMARY_COLUMNS = ("run_id", "tags.mlflow.runName", "tags.qnav.job_overrides", "status")


@dataclass(frozen=True)
class Sweep:
    sweep_id: str
    parent_run_id: str
    experiment_id: str
    tracking_uri: str
    swept: tuple[str, ...] = ()  # the keys the sweep varies

    def child_tags(self, overrides: list[str], job: int | str | None = None) -> dict[str, str]:
        """Parent link, the job's overrides (all, and the swept ones that tell it apart), its number."""
        varied = [o for o in overrides if o.partition("=")[0].lstrip("+~") in self.swept]
        tags = {
            "mlflow.parentRunId": self.parent_run_id,
            "qnav.sweep_id": self.sweep_id,
            "qnav.overrides": " ".join(overrides),
            "qnav.job_overrides": " ".join(varied),
        }
        if job is not None:
            tags["qnav.job"] = str(job)
        return tags

    def export(self) -> None:
        """Put the sweep where jobs see it: the environment launchers pass on (joblib, submitit, SLURM)."""
        os.environ[ENV] = json.dumps(asdict(self))

    @staticmethod
    def current() -> Sweep | None:
        raw = os.environ.get(ENV)
        if not raw:
            return None
        fields = json.loads(raw)
        return Sweep(**{**fields, "swept": tuple(fields.get("swept", ()))})


def open_experiment(
    tracking_cfg: Any, scenario_name: str, job: tuple[list[str], int | str | None] | None
) -> tuple[str, dict[str, str]]:
    """The experiment of this job's run, and the tags that make the run a child of its sweep (none outside one).

    `job`: the multirun job's overrides and number (None: not a multirun job). A multirun job goes into its
    sweep's experiment, whatever scenario it runs, so the jobs fold under the parent.
    """
    import mlflow

    sweep = Sweep.current()
    if sweep is None or job is None:
        uri = tracking_cfg.tracking_uri
        return setup_experiment(uri, experiment_name(tracking_cfg, scenario_name)), {}
    mlflow.set_tracking_uri(sweep.tracking_uri)
    overrides, number = job
    return sweep.experiment_id, sweep.child_tags(overrides, number)


def job_name(name: str, tags: dict[str, str]) -> str:
    """A job's run name tells it apart from its siblings: `<name> [<its swept overrides>]`."""
    return f"{name} [{tags['qnav.job_overrides']}]" if tags.get("qnav.job_overrides") else name


def start_parent(
    tracking_uri: str,
    experiment_id: str,
    sweep_id: str,
    name: str,
    params: dict,
    tags: dict[str, str],
    swept: tuple[str, ...] = (),
) -> Sweep:
    """Create (not activate) the parent run; jobs attach to it as children."""
    from mlflow import MlflowClient

    client = MlflowClient(tracking_uri)
    run = client.create_run(
        experiment_id, run_name=name, tags={"qnav.sweep_id": sweep_id, "qnav.command": "sweep", **tags}
    )
    for key, value in params.items():
        client.log_param(run.info.run_id, key, str(value)[:6000])
    return Sweep(sweep_id, run.info.run_id, experiment_id, tracking_uri, tuple(swept))


def children(tracking_uri: str, sweep: Sweep) -> pd.DataFrame:
    """The sweep's job runs as MLflow's `search_runs` frame (one row each, oldest first)."""
    import mlflow

    mlflow.set_tracking_uri(tracking_uri)
    runs = mlflow.search_runs(
        experiment_ids=[sweep.experiment_id],
        filter_string=f"tags.`mlflow.parentRunId` = '{sweep.parent_run_id}'",
        output_format="pandas",
        order_by=["attributes.start_time ASC"],
    )
    return runs.reset_index(drop=True)


def summary_table(runs: pd.DataFrame) -> pd.DataFrame:
    """Jobs x their final metrics, as plain column names, with a short `job` label of the swept values."""
    if runs.empty:
        return pd.DataFrame(columns=["run_id"])
    metric_columns = [c for c in runs.columns if c.startswith("metrics.")]
    keep = [c for c in SUMMARY_COLUMNS if c in runs.columns] + sorted(metric_columns)
    frame = runs[keep].copy()
    frame.columns = [_label(c) for c in keep]
    names = frame["runName"] if "runName" in frame.columns else frame["run_id"].str[:8]
    if "qnav.job_overrides" in frame.columns:  # the swept values, short: "n_obstacles=10 object_speed=2.5"
        short = frame["qnav.job_overrides"].fillna("").map(_short)
        names = short.where(short != "", names)
    frame.insert(1, "job", names)
    return frame


def _short(overrides: str) -> str:
    """ "algo.gamma=0.90701863 network=mlp" -> "gamma=0.907 network=mlp": what a chart's axis can hold."""
    return " ".join(f"{k.rsplit('.', 1)[-1]}={_number(v)}" for k, _, v in (o.partition("=") for o in overrides.split()))


def _number(value: str) -> str:
    try:
        return f"{float(value):.4g}" if "." in value or "e" in value.lower() else value
    except ValueError:
        return value


def _label(column: str) -> str:
    return column.removeprefix("metrics.").removeprefix("tags.").removeprefix("mlflow.")


def recipes(frame: pd.DataFrame) -> tuple[pd.Series, pd.Series]:
    """Per job, its recipe (the swept overrides less the training seed and the like, `POOL_IGNORE`) and its
    seed: jobs of one recipe are pooled (metrics.md: a claim about a config is made over training seeds)."""
    overrides = frame.get("qnav.job_overrides", pd.Series("", index=frame.index)).fillna("")

    def split(text: str) -> tuple[str, str]:
        kept, seed = [], ""
        for item in text.split():
            key, _, value = item.partition("=")
            if key.lstrip("+~") in POOL_IGNORE:
                seed = value if key.lstrip("+~") == "seed" else seed
            else:
                kept.append(item)
        return _short(" ".join(kept)) or "(one recipe)", seed

    parts = overrides.map(split)
    return parts.str[0], parts.str[1]


def finish_parent(
    sweep: Sweep,
    out_dir: str | Path,
    metric: str,
    goal: str = "maximize",
    plot_metrics: list[str] | None = None,
    failed: bool = False,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Summarise the jobs into the parent run (CSV, Markdown, PNGs of the jobs and of the recipes pooled over
    training seeds, the best recipe's metrics) and end it: FAILED when `failed` or any job failed, else FINISHED
    (the parent is ended whatever goes wrong here). Returns (jobs, recipes best first)."""
    from mlflow import MlflowClient

    client = MlflowClient(sweep.tracking_uri)
    frame, pooled = pd.DataFrame(), pd.DataFrame()
    try:
        frame, pooled = _summarise(client, sweep, Path(out_dir), metric, goal, plot_metrics or [metric])
        failed = failed or frame.empty or ("status" in frame.columns and (frame["status"] == "FAILED").any())
    finally:
        client.set_terminated(sweep.parent_run_id, "FAILED" if failed else "FINISHED")
    return frame, pooled


def _summarise(
    client, sweep: Sweep, out_dir: Path, metric: str, goal: str, plot_metrics: list[str]
) -> tuple[pd.DataFrame, pd.DataFrame]:
    from qnav.eval.compare import bar_chart, pool_seeds

    out_dir.mkdir(parents=True, exist_ok=True)
    frame = summary_table(children(sweep.tracking_uri, sweep))
    frame.to_csv(out_dir / "sweep_summary.csv", index=False)
    markdown = frame.to_markdown(index=False, floatfmt=".4g") if len(frame) else "(no jobs logged)"
    (out_dir / "sweep_summary.md").write_text(f"# sweep {sweep.sweep_id}\n\n{markdown}\n")
    files = [out_dir / "sweep_summary.csv", out_dir / "sweep_summary.md"]
    # the recipes: finished jobs that differ only in their training seed pooled, ranked by the pooled figure
    recipe, seed = recipes(frame) if len(frame) else (pd.Series(dtype=str), pd.Series(dtype=str))
    labels = {"job", *(_label(c) for c in SUMMARY_COLUMNS)}
    metric_names = [  # the figures themselves: their intervals over evaluation seeds give way to the pooled ones
        c
        for c in frame.columns
        if c not in labels and pd.api.types.is_numeric_dtype(frame[c]) and not c.endswith(("_ci95", "_n"))
    ]
    done = frame["status"] == "FINISHED" if "status" in frame.columns else pd.Series(True, index=frame.index)
    pooled = pool_seeds(frame[done], recipe[done], metric_names, seed[done]) if done.any() else pd.DataFrame()
    if metric in pooled.columns:
        pooled = pooled.sort_values(metric, ascending=goal != "maximize", kind="stable")
    pooled.to_csv(out_dir / "sweep_recipes.csv", index=False)
    shown = [m for m in plot_metrics if m in frame.columns]
    recipe_columns = ["recipe", "runs", "seeds"] + [c for m in shown for c in (m, f"{m}_ci95", f"{m}_n")]
    recipe_md = pooled[[c for c in recipe_columns if c in pooled.columns]].to_markdown(index=False, floatfmt=".4g")
    (out_dir / "sweep_recipes.md").write_text(
        f"# sweep {sweep.sweep_id}: recipes\n\nJobs that differ only in their training seed, pooled: the mean over "
        f"them, ± a 95% Student's t interval over them, n of them; ranked by {metric} ({goal}).\n\n{recipe_md}\n"
    )
    files += [out_dir / "sweep_recipes.csv", out_dir / "sweep_recipes.md"]
    if shown:
        files.append(bar_chart(frame, shown, out_dir / "sweep_summary.png", label="job"))
        files.append(bar_chart(pooled.assign(run_id=pooled["recipe"]), shown, out_dir / "sweep_recipes.png", "recipe"))
    for path in files:
        client.log_artifact(sweep.parent_run_id, str(path))
    client.log_metric(sweep.parent_run_id, "jobs", len(frame))
    if metric in pooled.columns and pooled[metric].notna().any():
        best = pooled.iloc[0]  # the best recipe, not the luckiest job
        client.set_tag(sweep.parent_run_id, "qnav.best_recipe", best["recipe"])
        client.set_tag(sweep.parent_run_id, "qnav.best_seeds", best.get("seeds", ""))
        metrics = {f"best.{k}": float(v) for k, v in best.items() if k not in ("recipe", "seeds") and pd.notna(v)}
        client.log_batch(sweep.parent_run_id, metrics=[Metric(k, v, _now_ms(), 0) for k, v in metrics.items()])
    return frame, pooled


def _now_ms() -> int:
    return int(time.time() * 1000)
