"""Run comparisons as pandas DataFrames built from MLflow's `search_runs`."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from qnav.eval.metrics import POOL_IGNORE, t_half_width
from qnav.eval.plots import save_figure, subplots


def search(
    experiments: list[str] | None = None,
    filter_string: str = "",
    tags: dict[str, str] | None = None,
    sweep: str | None = None,
    run_ids: list[str] | None = None,
) -> pd.DataFrame:
    """Runs of the given experiments (all `qnav-*` ones when empty) matching every condition."""
    import mlflow

    clauses = [filter_string] if filter_string else []
    clauses += [f"tags.`{key}` = '{value}'" for key, value in (tags or {}).items()]
    if sweep:  # its jobs, not the parent run that sums them up
        clauses += [f"tags.`qnav.sweep_id` = '{sweep}'", "tags.`qnav.command` != 'sweep'"]
    names = experiments or [e.name for e in mlflow.search_experiments() if e.name.startswith("qnav")]
    if not names:
        return pd.DataFrame()
    runs = mlflow.search_runs(experiment_names=names, filter_string=" and ".join(clauses), output_format="pandas")
    if run_ids and len(runs):
        runs = runs[runs["run_id"].isin(run_ids)]
    return runs.reset_index(drop=True)


def table(runs: pd.DataFrame, metrics: list[str], columns: list[str]) -> pd.DataFrame:
    """run_id, the chosen columns and each metric with its `_ci95` and `_n` when logged."""
    keep = ["run_id"] + [c for c in columns if c in runs.columns]
    for metric in metrics:
        for name in (f"metrics.{metric}", f"metrics.{metric}_ci95", f"metrics.{metric}_n"):
            if name in runs.columns:
                keep.append(name)
    out = runs[keep].copy()
    out.columns = [c.removeprefix("metrics.").removeprefix("tags.") for c in out.columns]
    return out


def recipe_label(runs: pd.DataFrame, ignore: tuple[str, ...] = POOL_IGNORE) -> pd.Series:
    """Per run, the params that set it apart from the other runs (`algo.gamma=0.99 network=mlp`), leaving out
    `ignore` (the training seed, ...): runs with the same label are brains of one recipe."""
    params = [c for c in runs.columns if c.startswith("params.") and c.removeprefix("params.") not in ignore]
    varying = [c for c in params if runs[c].fillna("").nunique() > 1]
    if not varying:
        return pd.Series("(all runs)", index=runs.index)
    cells = runs[varying].fillna("").astype(str)
    return cells.apply(lambda row: " ".join(f"{c.removeprefix('params.')}={v}" for c, v in row.items()), axis=1)


def pool_seeds(frame: pd.DataFrame, recipe: pd.Series, metrics: list[str], seed: pd.Series | None = None):
    """One row per recipe (runs that differ only in their training seed): each metric's mean over the runs,
    `<metric>_ci95` a Student's t half-width over them, `<metric>_n` how many have it (metrics.md: a claim about
    a method is made over training seeds). Rows sorted as the recipes first appear."""
    rows = []
    for label, group in frame.groupby(recipe.values, sort=False):
        row = {"recipe": label, "runs": len(group)}
        if seed is not None:
            row["seeds"] = " ".join(sorted(seed.loc[group.index].dropna().astype(str), key=_natural))
        for metric in metrics:
            if metric not in group.columns:
                continue
            values = group[metric].dropna().astype(float).to_numpy()
            if len(values):
                row |= {metric: values.mean(), f"{metric}_ci95": t_half_width(values), f"{metric}_n": len(values)}
        rows.append(row)
    return pd.DataFrame(rows)


def _natural(text: str):
    return (0, int(text), "") if text.lstrip("-").isdigit() else (1, 0, text)


def bar_chart(frame: pd.DataFrame, metrics: list[str], path: str | Path, label: str = "mlflow.runName") -> Path:
    """One panel per metric, a bar per run, 95% intervals as error bars."""
    present = [m for m in metrics if m in frame.columns]
    names = frame[label].fillna(frame["run_id"].str[:8]) if label in frame.columns else frame["run_id"].str[:8]
    height = 3 + 0.055 * min(max(names.astype(str).str.len(), default=0), 80)  # room for the rotated labels
    fig, axes = subplots(1, max(len(present), 1), figsize=(4 * max(len(present), 1), height), squeeze=False)
    for ax, metric in zip(axes[0], present, strict=False):
        errors = frame[f"{metric}_ci95"] if f"{metric}_ci95" in frame.columns else None
        ax.bar(range(len(frame)), frame[metric], yerr=errors, capsize=3, color="tab:blue", alpha=0.8)
        ax.set_xticks(range(len(frame)), names, rotation=60, ha="right", fontsize=7)
        ax.set_title(metric)
        ax.grid(axis="y", alpha=0.3)
    return save_figure(fig, path)
