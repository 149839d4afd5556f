"""A study's figures and verdicts: every method's per-seed scores on each scenario, the table of means, the
paired comparisons of metrics.md and the pictures, written as Markdown, CSV and PNG (`qnav study`'s report)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from qnav.eval import stats
from qnav.eval.plots import save_figure, subplots


@dataclass
class Method:
    """One arm as evaluated on one scenario: a learned arm (a score table per training seed) or a fixed policy."""

    name: str
    learned: bool
    runs: dict[int, pd.DataFrame] = field(default_factory=dict)  # training seed (0 for a fixed policy) -> seeds.csv
    privileged: bool = False  # reads the simulator's state (a ceiling), not the laser

    @property
    def kind(self) -> str:
        return "learned" if self.learned else "privileged" if self.privileged else "fixed"

    def matrix(self, metric: str, eval_seeds: list[int]) -> np.ndarray:
        """Scores as runs (training seeds, in order) x the evaluation seeds."""
        rows = []
        for _, table in sorted(self.runs.items()):
            by_seed = table.set_index("seed")[metric] if metric in table.columns else pd.Series(dtype=float)
            rows.append([float(by_seed.get(s, np.nan)) for s in eval_seeds])
        return np.array(rows, dtype=np.float64)

    def interval(self, metric: str, eval_seeds: list[int]) -> tuple[float, float, int]:
        """The mean ± a 95% t interval over training seeds (a learned arm) or evaluation seeds (a fixed policy)."""
        scores = self.matrix(metric, eval_seeds)
        return stats.t_interval(scores.mean(axis=1) if self.learned else scores[0])


@dataclass
class Scenario:
    name: str
    methods: dict[str, Method] = field(default_factory=dict)


def summary(scenario: Scenario, metrics: list[str], eval_seeds: list[int]) -> pd.DataFrame:
    """One row per method: each metric's mean, interval half-width and n (the table of the report)."""
    rows = []
    for method in scenario.methods.values():
        row = {"method": method.name, "kind": method.kind, "runs": len(method.runs)}
        for metric in metrics:
            mean, half, n = method.interval(metric, eval_seeds)
            row |= {metric: mean, f"{metric}_ci95": half, f"{metric}_n": n}
        rows.append(row)
    return pd.DataFrame(rows)


def pairs(scenario: Scenario, reference: str | None) -> list[tuple[str, str]]:
    """What a study compares: the reference arm with every other method, then every other learned arm with each
    fixed policy (a learned arm against a learned one only with the reference, to keep the family small)."""
    names = list(scenario.methods)
    learned = [n for n in names if scenario.methods[n].learned]
    fixed = [n for n in names if not scenario.methods[n].learned]
    first = reference if reference in names else (learned or names)[0]
    out = [(first, other) for other in names if other != first]
    out += [(arm, policy) for arm in learned if arm != first for policy in fixed]
    if not learned:  # fixed policies alone: each pair once, per evaluation seed
        out = [(a, b) for i, a in enumerate(fixed) for b in fixed[i + 1 :]]
    return out


def comparisons(
    scenario: Scenario, metrics: list[str], eval_seeds: list[int], reference: str | None = None, reps: int = 2000
) -> pd.DataFrame:
    """The paired difference (t interval, n, verdict), the IQM of each side with its stratified bootstrap interval,
    and the probability of improvement with its interval, per pair and metric."""
    rows, iqms = [], {}  # each method's IQM interval once per metric (the bootstrap is seeded: the same every pair)

    def iqm_of(name: str, metric: str, scores) -> tuple[float, float, float]:
        if (name, metric) not in iqms:
            iqms[name, metric] = stats.stratified_bootstrap(stats.iqm, scores, reps=reps)
        return iqms[name, metric]

    for a, b in pairs(scenario, reference):
        for metric in metrics:
            scores_a = scenario.methods[a].matrix(metric, eval_seeds)
            scores_b = scenario.methods[b].matrix(metric, eval_seeds)
            diff = stats.paired_difference(metric, a, scores_a, b, scores_b)
            lower = metric in stats.LOWER_IS_BETTER
            poi, poi_low, poi_high = stats.stratified_bootstrap(
                lambda x, y, lower=lower: stats.probability_of_improvement(x, y, lower), scores_a, scores_b, reps=reps
            )
            iqm_a, iqm_b = iqm_of(a, metric, scores_a), iqm_of(b, metric, scores_b)
            rows.append(
                {
                    "a": a,
                    "b": b,
                    "metric": metric,
                    "difference": diff.mean,
                    "difference_ci95": diff.half_width,
                    "n": diff.n,
                    "paired_over": diff.over,
                    "verdict": diff.verdict,
                    "iqm_a": iqm_a[0],
                    "iqm_a_low": iqm_a[1],
                    "iqm_a_high": iqm_a[2],
                    "iqm_b": iqm_b[0],
                    "iqm_b_low": iqm_b[1],
                    "iqm_b_high": iqm_b[2],
                    "p_improvement": poi,
                    "p_improvement_low": poi_low,
                    "p_improvement_high": poi_high,
                }
            )
    return pd.DataFrame(rows)


def summary_markdown(table: pd.DataFrame, metrics: list[str]) -> str:
    header = "| method | kind | " + " | ".join(metrics) + " |"
    lines = [header, "|---|---|" + "---:|" * len(metrics)]
    for row in table.to_dict("records"):
        cells = [stats.format_interval(row[m], row[f"{m}_ci95"], int(row[f"{m}_n"])) for m in metrics]
        lines.append(f"| {row['method']} | {row['kind']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def comparisons_markdown(table: pd.DataFrame) -> str:
    lines = [
        "| A vs B | figure | A - B (95% t, paired) | verdict | IQM A [95% bootstrap] | IQM B | P(A better) [95%] |",
        "|---|---|---:|---|---:|---:|---:|",
    ]
    for row in table.to_dict("records"):
        diff = stats.format_interval(row["difference"], row["difference_ci95"], int(row["n"]))
        over = "training" if row["paired_over"] == "training seeds" else "evaluation"
        lines.append(
            f"| {row['a']} vs {row['b']} | {row['metric']} | {diff}, over {over} seeds | {row['verdict']} | "
            f"{row['iqm_a']:.4g} [{row['iqm_a_low']:.4g}, {row['iqm_a_high']:.4g}] | "
            f"{row['iqm_b']:.4g} [{row['iqm_b_low']:.4g}, {row['iqm_b_high']:.4g}] | "
            f"{row['p_improvement']:.2f} [{row['p_improvement_low']:.2f}, {row['p_improvement_high']:.2f}] |"
        )
    return "\n".join(lines)


def scatter(scenarios: list[Scenario], eval_seeds: list[int], path: Path, x="contacts_per_1k", y="reward_per_step"):
    """Reward against contacts: one point per brain (its mean over evaluation seeds), one per fixed policy."""
    fig, axes = subplots(1, len(scenarios), figsize=(5.5 * len(scenarios), 4.5), squeeze=False)
    for ax, scenario in zip(axes[0], scenarios, strict=True):
        for method in scenario.methods.values():
            xs = method.matrix(x, eval_seeds).mean(axis=1)
            ys = method.matrix(y, eval_seeds).mean(axis=1)
            ax.scatter(xs, ys, label=method.name, marker="o" if method.learned else "s", s=40, alpha=0.8)
        ax.set_xlabel(f"{x} (lower is better)")
        ax.set_ylabel(y)
        ax.set_title(scenario.name)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return save_figure(fig, path)


def learning_bands(curves: dict[str, list[pd.DataFrame]], path: Path, metric: str = "reward_per_step") -> Path:
    """`metric` during training per arm, the mean over training seeds with a band from the lowest to the highest
    seed, against frames and against wall time."""
    fig, axes = subplots(1, 2, figsize=(12, 4.5))
    for arm, runs in curves.items():
        runs = [r for r in runs if metric in r.columns and len(r)]
        if not runs:
            continue
        for ax, axis in zip(axes, ("frames", "seconds"), strict=True):
            grid = np.linspace(0, min(float(r[axis].max()) for r in runs), 100)
            values = np.array([np.interp(grid, r[axis], r[metric]) for r in runs])
            (line,) = ax.plot(grid, values.mean(axis=0), label=f"{arm} (n = {len(runs)})")
            ax.fill_between(grid, values.min(axis=0), values.max(axis=0), color=line.get_color(), alpha=0.2)
    for ax, label in zip(axes, ("frames", "wall time (s)"), strict=True):
        ax.set_xlabel(label)
        ax.set_ylabel(f"{metric} (training batches)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return save_figure(fig, path)
