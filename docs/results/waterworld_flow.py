"""WaterWorld's item flow at steady state (agent.md, "WaterWorld, 2026-12-20"): per 1k robot-ticks, the targets
and obstacles eaten and aged out, the items added, the box's population and the robot's speed, in the
evaluation's own window (64 worlds, a 10,000-tick burn-in, then 2,605 ticks, random initial ages).

Usage: `.venv/bin/python docs/results/waterworld_flow.py <oracle | potential_field | random | brain> [seed]`
(`brain`: a brain folder or `pretrained:waterworld`; `seed`: the evaluation seed, 0 by default). `oracle` removes
every target the tick it is alive and, each tick, puts the robot at rest on the grid point farthest from the
poison: what a policy that takes every target as it appears and touches no obstacle would score.
"""

from __future__ import annotations

import sys
from collections import Counter
from dataclasses import replace

import torch

from qnav.agents.brain import load_brain
from qnav.baselines import BASELINES, make_baseline
from qnav.eval.rollout import EVAL_SEED_OFFSET, STEADY_STATE_BURN_IN
from qnav.sim import World
from qnav.sim.config import make_scenario

NUM_ENVS, TICKS = 64, 2605  # the evaluation's window per seed: 64 x 2,605 x 3 seeds > 500k robot-ticks


def park_away_from_poison(world: World, grid: torch.Tensor) -> None:
    """The robot, at rest, on the grid point farthest from every obstacle's next position."""
    poison = world.obj_alive & ~world.obj_target
    distance = (grid[None, :, None] - (world.obj_pos + world.obj_vel)[:, None]).norm(dim=-1)  # (B, G, N)
    clearance = distance.masked_fill(~poison[:, None], float("inf")).min(-1).values
    world.robot_pos.copy_(grid[clearance.argmax(-1)])
    world.robot_vel.zero_()


def main(policy: str, seed: str = "0") -> None:
    torch.set_num_threads(1)
    scenario = replace(make_scenario("waterworld"), random_initial_age=True)  # as the evaluation does
    oracle = policy == "oracle"
    if oracle:
        act = lambda obs: torch.zeros(len(obs), dtype=torch.long)  # any: the robot is placed each tick
    elif policy in BASELINES:
        act = make_baseline(policy, scenario)
    else:
        act = load_brain(policy).act
    xs, ys = torch.meshgrid(
        torch.linspace(15, scenario.width - 15, 20), torch.linspace(15, scenario.height - 15, 14), indexing="ij"
    )
    grid = torch.stack([xs.flatten(), ys.flatten()], -1)
    world = World(scenario, NUM_ENVS, seed=EVAL_SEED_OFFSET + int(seed))
    n = Counter()
    for tick in range(STEADY_STATE_BURN_IN + TICKS):
        alive, target, age = world.obj_alive.clone(), world.obj_target.clone(), world.obj_age.clone()
        if oracle:
            park_away_from_poison(world, grid)
        with torch.no_grad():
            out = world.step(act(world.obs))
        renewed = world.obj_alive & alive & (world.obj_age < age)  # removed and refilled in the same tick
        removed, added = alive & (~world.obj_alive | renewed), world.obj_alive & (~alive | renewed)
        caught, touched = out.caught.sum().item(), out.contacts.sum().item()
        counts = {
            "targets eaten": caught,
            "obstacles eaten": touched,
            "targets aged": (removed & target).sum().item() - caught,
            "obstacles aged": (removed & ~target).sum().item() - touched,
            "targets added": (added & world.obj_target).sum().item(),
            "obstacles added": (added & ~world.obj_target).sum().item(),
        }
        if oracle:  # the targets alive now were all added this tick: each one is eaten at once
            eaten = world.obj_alive & world.obj_target
            counts["targets eaten"] += eaten.sum().item()
            world.obj_alive &= ~eaten
        if tick >= STEADY_STATE_BURN_IN:
            n.update(counts)
            n["items"] += world.obj_alive.sum().item()
            n["of them targets"] += (world.obj_alive & world.obj_target).sum().item()
            n["speed"] += world.robot_vel.norm(dim=-1).sum().item()
    per_1k, per_tick = 1000 / (NUM_ENVS * TICKS), 1 / (NUM_ENVS * TICKS)
    figures = {k: n[k] * (per_tick if k in ("items", "of them targets", "speed") else per_1k) for k in n}
    figures["reward per 1k"] = figures["targets eaten"] - figures["obstacles eaten"]
    print(f"{policy}, evaluation seed {seed}: " + ", ".join(f"{k} {v:.2f}" for k, v in figures.items()))


if __name__ == "__main__":
    main(*sys.argv[1:])
