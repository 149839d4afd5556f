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
STILL_PX = 1.0  # a tick in which the robot moves less than this (px) counts as standing still (`still_rate`)


def collision_index(clearance: Tensor | np.ndarray | float, safety_distance: float):
    """CI of a clearance (surface distance to the nearest obstacle); inf (no obstacle) gives 0."""
    sigma = safety_distance / 2
    if isinstance(clearance, Tensor):
        d = clearance.clamp_min(0)
        return torch.exp(-(d * d) / (2 * sigma * sigma))
    d = np.maximum(np.asarray(clearance, dtype=np.float64), 0)
    value = np.exp(-(d * d) / (2 * sigma * sigma))
    return float(value) if value.ndim == 0 else value


# Params that tell brains of one recipe apart without changing the recipe: pooled over, never grouped by
POOL_IGNORE = ("seed", "resume", "tracking.run_name", "tracking.experiment", "tracking.tracking_uri")
EXTREMES = {"min_clearance": min, "collision_index_max": max}  # pooled over seeds as extremes, not means


def step_figures(steps: pd.DataFrame, safety_distance: float) -> dict[str, float]:
    """Aggregates over one seed: per-1k rates, safety and CI statistics, episode figures.

    `steps` has one row per world and tick with columns clearance, caught, contacts, reward, episode (the
    episode's global id) and done (the episode ended at this step); optionally `moved` (px the robot went in the
    tick: gives `still_rate`), `in_window` (the tick lies in the evaluation window) and `counted` (the row belongs
    to an episode that started inside the window). Step figures are over the window's rows, episode figures over
    the whole counted episodes (metrics.md).
    """
    window = steps[steps["in_window"]] if "in_window" in steps.columns else steps
    n = len(window)
    ci = collision_index(window["clearance"].to_numpy(), safety_distance)
    out = {
        "targets_per_1k": 1000 * window["caught"].sum() / n,
        "contacts_per_1k": 1000 * window["contacts"].sum() / n,
        "reward_per_step": window["reward"].mean(),
        "safety_rate": float((window["clearance"] >= safety_distance).mean()),
        "collision_index_mean": float(ci.mean()),
        "collision_index_p95": float(np.quantile(ci, 0.95)),
        "collision_index_max": float(ci.max()),
        "collision_index_violation_rate": float((ci > CI_SAFE).mean()),
        "min_clearance": float(window["clearance"].min()),
    }
    if "moved" in window.columns:
        out["still_rate"] = float((window["moved"] < STILL_PX).mean())
    if "targets_added" in window.columns:
        out |= item_accounting(window)
    episodes = episode_table(steps)
    ended = episodes[episodes["finished"]]
    if len(ended):
        out["episodes"] = len(ended)
        out["episode_return"] = float(ended["return"].mean())
        out["episode_length"] = float(ended["length"].mean())
        out["episodes_without_contact"] = float((ended["contacts"] == 0).mean())
        if "reached" in ended.columns:
            out |= goal_figures(ended)
    return {k: float(v) for k, v in out.items()}


FLOW_TOLERANCE = 0.03  # a stock may drift by 3% of its supply over the window before it counts as unsteady
FLOW_SIGMAS = 3.0  # ... and only when the drift is this many standard errors (over worlds) from 0, not noise


def item_accounting(window: pd.DataFrame) -> dict[str, float]:
    """A continuing world's item flow per 1k robot-ticks (metrics.md): per kind, the items added, eaten by the
    robot and aged out, and the stock's change (added - eaten - aged, 0 at steady state). `flow_balanced` is 0
    when a kind's stock drifts by more than `FLOW_TOLERANCE` of its supply and by more than `FLOW_SIGMAS`
    standard errors of its per-world change, else 1."""
    per_1k = 1000 / len(window)
    out, balanced = {}, True
    for kind, eaten in (("targets", "caught"), ("obstacles", "contacts")):
        flow = window[f"{kind}_added"] - window[eaten] - window[f"{kind}_aged"]
        per_world = flow.groupby(window["world"]).sum() if "world" in window.columns else flow
        added, aged = window[f"{kind}_added"].sum() * per_1k, window[f"{kind}_aged"].sum() * per_1k
        change = flow.sum() * per_1k
        out |= {f"{kind}_added_per_1k": added, f"{kind}_aged_per_1k": aged, f"{kind}_stock_change_per_1k": change}
        noise = FLOW_SIGMAS * per_world.std(ddof=1) / math.sqrt(len(per_world)) * len(per_world) * per_1k
        balanced &= not (abs(change) > FLOW_TOLERANCE * added and abs(change) > noise)
    out["flow_balanced"] = float(balanced)
    return out


def goal_figures(episodes: pd.DataFrame) -> dict[str, float]:
    """The goal task's figures over whole episodes, as crowd-navigation benchmarks report them: how each
    ended (success, collision, timeout: shares that sum to 1) and, for successes, steps and path length; with a
    `geodesic` column (each episode's shortest length) also the path against it and SPL (Anderson et al. 2018)."""
    success = episodes["reached"] > 0
    collision = ~success & (episodes["contacts"] > 0)
    out = {
        "success_rate": float(success.mean()),
        "collision_rate": float(collision.mean()),
        "timeout_rate": float((~success & ~collision).mean()),
    }
    if success.any():
        out["time_to_goal"] = float(episodes.loc[success, "length"].mean())
        out["path_length"] = float(episodes.loc[success, "path"].mean())
    if "geodesic" in episodes.columns:
        shortest, path, ticks = episodes["geodesic"], episodes["path"], episodes["length"]
        out["spl"] = float((success * shortest / np.maximum(path, shortest)).mean())
        if success.any():
            out["geodesic_length"] = float(shortest[success].mean())
            out["path_ratio"] = float((path / shortest)[success].mean())
            out["geodesic_speed"] = float((shortest / ticks)[success].mean())
    return out


def episode_table(steps: pd.DataFrame) -> pd.DataFrame:
    """One row per counted episode (all, without a `counted` column): return, length, targets, contacts,
    smallest clearance, whether it ended; for the goal task also whether it reached the goal, its path and (when
    the rollout measured it) its geodesic length."""
    if "counted" in steps.columns:
        steps = steps[steps["counted"]]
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
    if "geodesic" in steps.columns:
        columns["geodesic"] = grouped["geodesic"].first()
    return pd.DataFrame(columns).reset_index()


def t_half_width(values: list[float] | np.ndarray, confidence: float = 0.95) -> float:
    """Half-width of Student's t interval for the mean of `values` (n - 1 degrees of freedom); nan for n < 2
    or a non-finite value."""
    values = np.asarray(values, dtype=np.float64)
    if len(values) < 2 or not np.isfinite(values).all():
        return math.nan
    import scipy.stats  # a second to import: only when an interval is computed

    t = scipy.stats.t.ppf(0.5 + confidence / 2, len(values) - 1)
    return float(t * values.std(ddof=1) / math.sqrt(len(values)))


def with_intervals(per_seed: list[dict[str, float]]) -> dict[str, float]:
    """Each figure over seeds: the mean with `<name>_ci95` (Student's t half-width) and `<name>_n` (the seeds
    that have it); the extremes (`min_clearance`, `collision_index_max`) as the smallest / largest seen."""
    out: dict[str, float] = {}
    for key in dict.fromkeys(k for figures in per_seed for k in figures):
        values = [figures[key] for figures in per_seed if key in figures]
        if key in EXTREMES:
            out[key] = float(EXTREMES[key](values))
        else:
            out[key] = statistics.fmean(values)
            out[f"{key}_ci95"] = t_half_width(values)
        out[f"{key}_n"] = float(len(values))
    return out
