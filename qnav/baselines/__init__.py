"""Model-based and classic policies, judged by the same evaluation code as the learned brain.

Each reads only the laser observation (what the robot senses), never the simulator's state.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum

import torch
from torch import Tensor

from qnav.sim import ScenarioConfig
from qnav.sim.physics import ACTION_DELTAS
from qnav.sim.world import World

Policy = Callable[[Tensor], Tensor]  # observations (B, D) -> actions (B,): a baseline, a brain, a navigator


def random_policy(generator: torch.Generator | None = None) -> Policy:
    """A uniformly random action per world, from `generator`."""

    def act(observation: Tensor) -> Tensor:
        return torch.randint(0, 4, observation.shape[:1], generator=generator, device=observation.device)

    return act


@dataclass
class PotentialFieldConfig:
    """Attraction to sensed targets, repulsion from sensed obstacles and walls inside `influence`.

    Defaults tuned by a 12-point grid on the dynamic scenario (attraction 1, 2 x repulsion 0.25, 0.5, 1 x
    influence 0.25, 0.4; evaluation seeds 100-102, not those of the reports): best reward per step
    0.0187 at (1, 1, 0.4); see docs/results/potential_field_tuning.md.
    """

    attraction: float = 1.0  # gain on targets, weighted by closeness (1 - range)
    repulsion: float = 1.0  # gain on obstacles: (1/range - 1/influence), range in units of max_range
    wall_repulsion: float = 0.2  # the same for walls
    influence: float = 0.4  # repulsion acts below this fraction of the laser range
    damping: float = 0.5  # subtracts this times the (normalised) own velocity


def _rays(observation: Tensor, n_rays: int) -> Tensor:
    return observation[:, : 5 * n_rays].reshape(-1, n_rays, 5)


def _best_action(force: Tensor) -> Tensor:
    """The action whose velocity change best aligns with `force` (B, 2)."""
    deltas = torch.tensor(ACTION_DELTAS, device=force.device)
    return (force @ deltas.T).argmax(dim=-1)


def _ray_dirs(scenario: ScenarioConfig, device) -> Tensor:
    return World.ray_directions(scenario).to(device)


def greedy_policy(scenario: ScenarioConfig, generator: torch.Generator | None = None) -> Policy:
    """Head for the nearest sensed target, ignoring obstacles; a random action when none is seen."""
    n_rays = scenario.sensor.n_rays
    wander = random_policy(generator)

    def act(observation: Tensor) -> Tensor:
        rays = _rays(observation, n_rays)
        nearest, ray = rays[..., 1].min(dim=-1)
        towards = _best_action(_ray_dirs(scenario, observation.device)[ray])
        return torch.where(nearest < 1.0, towards, wander(observation))

    return act


def potential_field_policy(scenario: ScenarioConfig, gains: PotentialFieldConfig | None = None) -> Policy:
    """The model-based method the paper argues against: a force from the laser, mapped to the best action."""
    gains = gains or PotentialFieldConfig()
    n_rays = scenario.sensor.n_rays

    def act(observation: Tensor) -> Tensor:
        rays = _rays(observation, n_rays)
        dirs = _ray_dirs(scenario, observation.device)  # (K, 2)
        wall, target, obstacle = rays[..., 0], rays[..., 1], rays[..., 2]
        pull = gains.attraction * torch.where(target < 1, 1 - target, 0.0)
        push = gains.repulsion * (1 / obstacle.clamp_min(1e-3) - 1 / gains.influence).clamp_min(0)
        push = push + gains.wall_repulsion * (1 / wall.clamp_min(1e-3) - 1 / gains.influence).clamp_min(0)
        force = (pull - push) @ dirs - gains.damping * observation[:, 5 * n_rays : 5 * n_rays + 2]
        return _best_action(force)

    return act


class Baseline(StrEnum):
    random = "random"
    greedy = "greedy"
    potential_field = "potential_field"


BASELINES = tuple(Baseline)


def make_baseline(
    name: Baseline | str, scenario: ScenarioConfig, seed: int = 0, gains: PotentialFieldConfig | None = None
) -> Policy:
    generator = torch.Generator().manual_seed(seed)
    if name == Baseline.random:
        return random_policy(generator)
    if name == Baseline.greedy:
        return greedy_policy(scenario, generator)
    if name == Baseline.potential_field:
        return potential_field_policy(scenario, gains)
    raise ValueError(f"policy: unknown baseline {name!r} (choose from {', '.join(BASELINES)})")
