"""The figures of metrics.md, from the simulator's per-step ground truth (never from the observation).

Collision index (CI): `max_i exp(-d_i^2 / (2 sigma^2))`, `d_i = max(0, clearance_i)`, `sigma = d_safe / 2`:
the Gaussian form of Truong & Ngo's social individual index (Int. J. Social Robotics 2016; IEEE T-ASE 2017),
which the paper cites as the collision index of Truong et al. It is 1 at contact, e^-2 = 0.135 at the safety
distance and falls to 0 far away. Being decreasing in d, its max over obstacles is its value at the smallest
clearance, so the per-step clearance suffices.
"""

from __future__ import annotations

import math
import statistics

import numpy as np
import pandas as pd
import torch
from torch import Tensor

CI_SAFE = 0.14  # CI <= 0.14 means "the safety distance is kept" (e^-2 = 0.1353 at d_safe)


def collision_index(clearance: Tensor | np.ndarray | float, safety_distance: float):
    """CI of a clearance (surface distance to the nearest obstacle); inf (no obstacle) gives 0."""
    sigma = safety_distance / 2
    if isinstance(clearance, Tensor):
        d = clearance.clamp_min(0)
        return torch.exp(-(d * d) / (2 * sigma * sigma))
    d = np.maximum(np.asarray(clearance, dtype=np.float64), 0)
    value = np.exp(-(d * d) / (2 * sigma * sigma))
    return float(value) if value.ndim == 0 else value


def step_figures(steps: pd.DataFrame, safety_distance: float) -> dict[str, float]:
    """Aggregates over all steps of one seed: per-1k rates, safety and CI statistics, episode figures.

    `steps` has one row per world and tick with columns clearance, caught, contacts, reward, episode (the
    episode's global id) and done (the episode ended at this step).
    """
    n = len(steps)
    ci = collision_index(steps["clearance"].to_numpy(), safety_distance)
    out = {
        "targets_per_1k": 1000 * steps["caught"].sum() / n,
        "contacts_per_1k": 1000 * steps["contacts"].sum() / n,
        "reward_per_step": steps["reward"].mean(),
        "safety_rate": float((steps["clearance"] >= safety_distance).mean()),
        "ci_mean": float(ci.mean()),
        "ci_p95": float(np.quantile(ci, 0.95)),
        "ci_max": float(ci.max()),
        "ci_violation_rate": float((ci > CI_SAFE).mean()),
        "min_clearance": float(steps["clearance"].min()),
    }
    episodes = episode_table(steps)
    finished = episodes[episodes["finished"]]
    if len(finished):
        out["episode_return"] = float(finished["return"].mean())
        out["episode_length"] = float(finished["length"].mean())
        out["episodes_without_contact"] = float((finished["contacts"] == 0).mean())
    if "reached" in steps.columns and len(finished):
        out |= goal_figures(finished)
    return {k: float(v) for k, v in out.items()}


def goal_figures(finished: pd.DataFrame) -> dict[str, float]:
    """The goal task's figures over finished episodes, as crowd-navigation benchmarks report them: how each
    ended (success, collision, timeout) and, for successes, steps and path length to the goal."""
    success = finished["reached"] > 0
    collision = ~success & (finished["contacts"] > 0)
    out = {
        "success_rate": float(success.mean()),
        "collision_rate": float(collision.mean()),
        "timeout_rate": float((~success & ~collision).mean()),
    }
    if success.any():
        out["time_to_goal"] = float(finished.loc[success, "length"].mean())
        out["path_length"] = float(finished.loc[success, "path"].mean())
    return out


def episode_table(steps: pd.DataFrame) -> pd.DataFrame:
    """One row per episode: return, length, targets, contacts, smallest clearance, whether it ended; for the goal
    task also whether it reached the goal and the robot's path length."""
    grouped = steps.groupby("episode", sort=True)
    columns = {
        "return": grouped["reward"].sum(),
        "length": grouped.size(),
        "targets": grouped["caught"].sum(),
        "contacts": grouped["contacts"].sum(),
        "min_clearance": grouped["clearance"].min(),
        "finished": grouped["done"].any(),
    }
    if "reached" in steps.columns:
        columns |= {"reached": grouped["reached"].sum(), "path": grouped["moved"].sum()}
    return pd.DataFrame(columns).reset_index()


def with_intervals(per_seed: list[dict[str, float]]) -> dict[str, float]:
    """Mean over seeds of each figure, with `<name>_ci95`: the half-width of a normal 95% interval."""
    out: dict[str, float] = {}
    for key in per_seed[0]:
        values = [figures[key] for figures in per_seed if key in figures]
        out[key] = statistics.fmean(values)
        spread = len(values) > 1 and all(math.isfinite(v) for v in values)  # no obstacle: clearance inf
        out[f"{key}_ci95"] = 1.96 * statistics.stdev(values) / math.sqrt(len(values)) if spread else math.nan
    return out
