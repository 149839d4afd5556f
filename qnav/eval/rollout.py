"""Batched evaluation rollouts: targets, contacts and reward per step, with a 95% interval over seeds."""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable

import torch
from torch import Tensor

from qnav.sim import ScenarioConfig, World

Policy = Callable[[Tensor], Tensor]  # observations (B, D) -> actions (B,)
EVAL_SEED_OFFSET = 1_000_000  # evaluation seeds start here; training seeds stay below


def random_policy(generator: torch.Generator | None = None) -> Policy:
    def act(observation: Tensor) -> Tensor:
        return torch.randint(0, 4, observation.shape[:1], generator=generator, device=observation.device)

    return act


def _ci95(values: list[float]) -> float:
    """Half-width of a normal 95% interval of the mean over independent seeds."""
    if len(values) < 2:
        return float("nan")
    return 1.96 * statistics.stdev(values) / math.sqrt(len(values))


@torch.no_grad()
def evaluate(
    scenario: ScenarioConfig,
    policy: Policy,
    num_envs: int = 64,
    steps: int = 1000,
    seeds: tuple[int, ...] = (0, 1, 2),
    device: str = "cpu",
) -> dict[str, float]:
    """Run `policy` for `steps` ticks in `num_envs` worlds per seed; per-1k figures with 95% intervals."""
    per_seed: dict[str, list[float]] = {"targets_per_1k": [], "contacts_per_1k": [], "reward_per_step": []}
    for seed in seeds:
        world = World(scenario, num_envs, device=device, seed=EVAL_SEED_OFFSET + seed)
        caught = contacts = reward = 0.0
        for _ in range(steps):
            out = world.step(policy(world.obs))
            caught += float(out.caught.sum())
            contacts += float(out.contacts.sum())
            reward += float(out.reward.sum())
            done = out.terminated | out.truncated
            if bool(done.any()):
                world.reset(done)
        frames = num_envs * steps
        per_seed["targets_per_1k"].append(1000 * caught / frames)
        per_seed["contacts_per_1k"].append(1000 * contacts / frames)
        per_seed["reward_per_step"].append(reward / frames)
    result = {}
    for name, values in per_seed.items():
        result[name] = statistics.fmean(values)
        result[f"{name}_ci95"] = _ci95(values)
    return result
