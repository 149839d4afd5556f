"""How long WaterWorld's item stocks take to settle (docs/metrics.md, "The accounting"): from worlds reset
together (with the evaluation's random initial ages), each kind's stock change per 1k robot-ticks in successive
windows, and whether both stay within `FLOW_TOLERANCE` of their supply.

Usage: `.venv/bin/python docs/results/waterworld_burn_in.py <random | greedy | potential_field | brain folder>
[worlds] [ticks] [window]` (defaults: 32 worlds, 40,000 ticks, windows of 5,000; evaluation seed 0).
"""

from __future__ import annotations

import sys

import torch

from qnav.agents.brain import load_brain
from qnav.baselines import BASELINES, make_baseline
from qnav.eval.metrics import item_accounting
from qnav.eval.rollout import rollout
from qnav.sim import make_scenario


def main(policy: str, worlds: str = "32", ticks: str = "40000", window: str = "5000") -> None:
    torch.set_num_threads(1)
    scenario = make_scenario("waterworld")
    act = make_baseline(policy, scenario) if policy in BASELINES else load_brain(policy).act
    frame, _ = rollout(scenario, act, int(worlds), int(ticks), 0, compile=True)
    columns = ["ticks", "targets added", "targets' stock change", "obstacles added", "obstacles' stock change"]
    print("| " + " | ".join([*columns, "balanced", "reward / 1k"]) + " |\n|---|---:|---:|---:|---:|---:|---:|")
    for start in range(0, int(ticks), int(window)):
        rows = frame[(frame["step"] > start) & (frame["step"] <= start + int(window))]
        f = item_accounting(rows)
        cells = [f"{start}-{start + int(window)}"]
        for kind in ("targets", "obstacles"):
            cells += [f"{f[f'{kind}_added_per_1k']:.2f}", f"{f[f'{kind}_stock_change_per_1k']:+.2f}"]
        cells += ["yes" if f["flow_balanced"] else "no", f"{1000 * rows['reward'].mean():.2f}"]
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main(*sys.argv[1:])
