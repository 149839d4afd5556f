"""Comparisons that metrics.md accepts: paired differences with Student's t intervals, and rliable's
interquartile mean (stratified bootstrap) and probability of improvement over training seeds.

A score matrix here is runs x tasks: one row per training seed (a fixed policy has one row), one column per
evaluation seed, each cell a figure measured on that seed's worlds. Every arm of a study is evaluated on the
same worlds, so columns line up across arms and differences are paired.

rliable itself is not a dependency: it brings arch, statsmodels and seaborn for what is here a few lines of
numpy (its estimators are reproduced as its paper defines them: Agarwal et al., NeurIPS 2021).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats as scipy_stats

LOWER_IS_BETTER = frozenset(
    {
        "contacts_per_1k",
        "collision_index_mean",
        "collision_index_p95",
        "collision_index_max",
        "collision_index_violation_rate",
        "still_rate",
        "collision_rate",
        "timeout_rate",
        "time_to_goal",
        "path_ratio",
    }
)


def t_interval(values: np.ndarray | list[float], level: float = 0.95) -> tuple[float, float, int]:
    """(mean, half-width of the Student's t interval, n); the half-width is nan below two values."""
    values = np.asarray(values, dtype=np.float64)
    values = values[np.isfinite(values)]
    n = len(values)
    if n == 0:
        return math.nan, math.nan, 0
    mean = float(values.mean())
    if n < 2:
        return mean, math.nan, n
    half = float(scipy_stats.t.ppf(0.5 + level / 2, n - 1) * values.std(ddof=1) / math.sqrt(n))
    return mean, half, n


def format_interval(mean: float, half: float, n: int, digits: int = 4) -> str:
    """`0.0291 ± 0.0071 (n = 3)`; with one value `0.0291 (n = 1)`, never `± nan`."""
    if not math.isfinite(mean):
        return "n/a"
    if not math.isfinite(half):
        return f"{mean:.{digits}g} (n = {n})"
    return f"{mean:.{digits}g} ± {half:.2g} (n = {n})"


@dataclass(frozen=True)
class PairedDifference:
    """`a - b` paired over the units named in `over`, its t interval, and what it lets one say."""

    metric: str
    a: str
    b: str
    mean: float
    half_width: float
    n: int
    over: str  # "training seeds" or "evaluation seeds"

    @property
    def lower_is_better(self) -> bool:
        return self.metric in LOWER_IS_BETTER

    @property
    def verdict(self) -> str:
        """`a beats b`, `b beats a`, or `no difference shown` (the interval holds 0, or n < 2)."""
        if not (math.isfinite(self.half_width) and abs(self.mean) > self.half_width):
            return "no difference shown"
        a_higher = self.mean > 0
        return f"{self.a} beats {self.b}" if a_higher != self.lower_is_better else f"{self.b} beats {self.a}"

    @property
    def a_beats_b(self) -> bool:
        return self.verdict == f"{self.a} beats {self.b}"


def paired_difference(metric: str, a: str, scores_a: np.ndarray, b: str, scores_b: np.ndarray) -> PairedDifference:
    """The paired difference of two arms' score matrices (runs x tasks, the same tasks).

    metrics.md's rule: with several runs on either side (a learned arm), the unit is the training seed: each
    run's mean over tasks, minus the other arm's matching run (two learned arms: the same training seed) or its
    only run (a fixed policy). Two fixed policies (one run each) are paired per evaluation seed."""
    scores_a, scores_b = np.atleast_2d(scores_a), np.atleast_2d(scores_b)
    if scores_a.shape[1] != scores_b.shape[1]:
        raise ValueError(f"{a} and {b} were not evaluated on the same seeds ({scores_a.shape} vs {scores_b.shape})")
    runs_a, runs_b = len(scores_a), len(scores_b)
    if runs_a == 1 and runs_b == 1:
        diff, over = (scores_a - scores_b)[0], "evaluation seeds"
    elif runs_a == runs_b or 1 in (runs_a, runs_b):
        diff, over = scores_a.mean(axis=1) - scores_b.mean(axis=1), "training seeds"
    else:
        raise ValueError(f"{a} has {runs_a} training seeds and {b} {runs_b}: a paired comparison needs them matched")
    mean, half, n = t_interval(diff)
    return PairedDifference(metric, a, b, mean, half, n, over)


def iqm(scores: np.ndarray) -> float | np.ndarray:
    """The interquartile mean: the mean of the middle 50% of all scores (rliable's aggregate). A stack of score
    matrices (..., runs, tasks) gives one IQM per matrix."""
    scores = np.asarray(scores, dtype=np.float64)
    flat = np.sort(scores.reshape(*scores.shape[:-2], -1) if scores.ndim > 2 else scores.ravel(), axis=-1)
    value = scipy_stats.trim_mean(flat, 0.25, axis=-1)
    return float(value) if np.ndim(value) == 0 else value


def stratified_bootstrap(
    statistic, *matrices: np.ndarray, reps: int = 2000, level: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """(statistic, low, high) of `statistic(*matrices)`: a percentile interval from resampling each matrix's runs
    with replacement within each task (rliable's stratified bootstrap); one run per matrix gives no spread.

    `statistic` takes stacks of matrices (reps, runs, tasks) as well as single ones (iqm and
    probability_of_improvement do), so all resamples are judged in one call."""
    matrices = tuple(np.atleast_2d(np.asarray(m, dtype=np.float64)) for m in matrices)
    rng = np.random.default_rng(seed)
    picks = [np.empty((reps, *m.shape), dtype=np.int64) for m in matrices]
    for rep in range(reps):  # the draws in the order of one resample at a time: the same intervals as ever
        for m, pick in zip(matrices, picks, strict=True):
            pick[rep] = rng.integers(0, m.shape[0], size=m.shape)
    pairs = zip(matrices, picks, strict=True)
    samples = [np.take_along_axis(np.broadcast_to(m, pick.shape), pick, axis=1) for m, pick in pairs]
    tail = (1 - level) / 2 * 100
    low, high = np.percentile(statistic(*samples), [tail, 100 - tail])
    return float(statistic(*matrices)), float(low), float(high)


def probability_of_improvement(
    scores_a: np.ndarray, scores_b: np.ndarray, lower_is_better: bool = False
) -> float | np.ndarray:
    """P(a run of A scores better than a run of B on a task), averaged over tasks (rliable's, ties count half).
    Stacks of matrices (..., runs, tasks) give one probability per pair of matrices."""
    scores_a, scores_b = np.atleast_2d(scores_a), np.atleast_2d(scores_b)
    if lower_is_better:
        scores_a, scores_b = -scores_a, -scores_b
    x, y = scores_a[..., :, None, :], scores_b[..., None, :, :]  # (..., runs of A, runs of B, tasks)
    value = ((x > y) + 0.5 * (x == y)).mean(axis=(-3, -2)).mean(axis=-1)
    return float(value) if np.ndim(value) == 0 else value
