"""An evaluation written down: its figures in the active MLflow run, its tables and pictures beside them."""

from __future__ import annotations

from pathlib import Path

import mlflow

from qnav.eval.plots import episode_pictures
from qnav.eval.rollout import Evaluation
from qnav.sim import ScenarioConfig

SUMMARY = (  # the figures a summary table shows, in this order (metrics.md describes each)
    "targets_per_1k",
    "contacts_per_1k",
    "reward_per_step",
    "safety_rate",
    "still_rate",
    "collision_index_mean",
    "collision_index_p95",
    "collision_index_max",
    "collision_index_violation_rate",
    "min_clearance",
    "episode_return",
    "episodes_without_contact",
    "success_rate",  # the goal task's (metrics.md)
    "collision_rate",
    "timeout_rate",
    "time_to_goal",
    "path_length",
    "geodesic_length",
    "path_ratio",
    "geodesic_speed",
    "spl",
)


def summary_table(figures: dict[str, float]) -> str:
    """Markdown: each summary figure, its 95% t interval over evaluation seeds and n (extremes: no interval)."""
    lines = ["| figure | value | 95% CI (±) | n |", "|---|---:|---:|---:|"]
    for key in SUMMARY:
        if key in figures:
            interval = figures.get(f"{key}_ci95")
            shown = "extreme" if interval is None else f"{interval:.2g}"
            lines.append(f"| {key} | {figures[key]:.4g} | {shown} | {figures.get(f'{key}_n', 0):.0f} |")
    return "\n".join(lines)


def log_evaluation(result: Evaluation, scenario: ScenarioConfig, policy: str, name: str, out_dir: Path) -> str:
    """Figures, tables and pictures of an evaluation into `out_dir` and the active MLflow run; the summary."""
    mlflow.log_metrics({k: v for k, v in result.figures.items() if v == v})
    result.steps.to_parquet(out_dir / "steps.parquet")
    result.episodes.to_csv(out_dir / "episodes.csv", index=False)
    result.seed_table().to_csv(out_dir / "seeds.csv", index=False)
    table = summary_table(result.figures)
    window = f"burn-in {result.figures['burn_in']:.0f} ticks, {result.figures['robot_ticks']:,.0f} robot-ticks"
    (out_dir / "summary.md").write_text(f"# {name}\n\n{window}; ± is a 95% t interval over seeds\n\n{table}\n")
    files = [out_dir / f for f in ("steps.parquet", "episodes.csv", "seeds.csv", "summary.md")]
    files += episode_pictures(result.recording, scenario, f"{policy} on {scenario.name}", out_dir)
    for path in files:
        mlflow.log_artifact(str(path))
    return table
