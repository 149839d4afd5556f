"""The figures of one `qnav evaluate` run under the statistics qnav used before 2026-12-15 and under metrics.md's.

Usage: python docs/results/statistics_then_and_now.py <run dir> [<run dir> ...]   (each holds steps.parquet)
Before: a normal 1.96 interval, `min_clearance` and `collision_index_max` averaged over seeds, episode figures
over the episodes that ended inside the window. Now: qnav.eval's figures (Student's t, extremes, whole episodes).
"""

import sys
from pathlib import Path

import numpy as np
import pandas as pd

from qnav.eval.metrics import step_figures, with_intervals

SHOWN = ["reward_per_step", "min_clearance", "episode_return", "episode_length", "episodes_without_contact"]
SHOWN += ["success_rate", "collision_rate", "timeout_rate"]


def before(frame: pd.DataFrame, safety_distance: float) -> dict[str, float]:
    window = frame[frame["in_window"]].drop(columns=["in_window", "counted"])
    return step_figures(window, safety_distance)  # no `counted`: every episode seen, kept if it ended in the window


def normal(per_seed: list[dict[str, float]]) -> dict[str, float]:
    out = {}
    for key in per_seed[0]:
        values = np.array([f[key] for f in per_seed if key in f])
        out[key] = values.mean()
        out[f"{key}_ci95"] = 1.96 * values.std(ddof=1) / np.sqrt(len(values)) if len(values) > 1 else np.nan
    return out


def main() -> None:
    rows = []
    for run in map(Path, sys.argv[1:]):
        steps = pd.read_parquet(run / "steps.parquet")
        safety = float((run / ".hydra" / "config.yaml").read_text().split("safety_distance:")[1].split()[0])
        seeds = sorted(steps["seed"].unique())
        old = normal([before(steps[steps["seed"] == s], safety) for s in seeds])
        new = with_intervals([step_figures(steps[steps["seed"] == s], safety) for s in seeds])
        for key in SHOWN:
            if key in new or key in old:
                rows.append(
                    {
                        "run": run.name,
                        "figure": key,
                        "before": f"{old.get(key, np.nan):.4g} ± {old.get(key + '_ci95', np.nan):.2g}",
                        "now": f"{new.get(key, np.nan):.4g}"
                        + (f" ± {new[key + '_ci95']:.2g}" if key + "_ci95" in new else " (extreme)"),
                        "n": len(seeds),
                    }
                )
    print(pd.DataFrame(rows).to_markdown(index=False))


if __name__ == "__main__":
    main()
