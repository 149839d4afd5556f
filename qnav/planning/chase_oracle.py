"""The chase task's ceiling (`oracle` in a study's tables): model-predictive search on the simulator's own
state. PRIVILEGED: an upper reference for the chase presets, not a robot method.

It reads what no robot senses, every object's true position and velocity, and predicts with the simulator's
own functions (`physics.move_robot` with its walls, `physics.move_objects` with its bounces, the catch and
contact rule of a tick), so its predictions are exact until something respawns. Each tick it scores, for every
world, `samples` action sequences over `horizon` ticks (as `qnav.planning.oracle` proposes them: the previous
plan shifted, each action held, random sequences of actions held `repeat` ticks) by the scenario's own reward,
discounted per tick: each target caught before the first contact, the first contact, and the safety penalty
inside the safety distance; a sequence that reaches no target is ranked by how close it ends to one. It acts
the best sequence's first action and keeps the sequence for the next tick.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import torch
from torch import Tensor

from qnav.planning.oracle import propose
from qnav.sim import ConfigError
from qnav.sim.physics import move_objects, move_robot


@dataclass
class ChaseOracleConfig:
    samples: int = 64  # random sequences per world and tick (besides the previous plan and the 4 constant ones)
    horizon: int = 20  # ticks each sequence is simulated
    repeat: int = 4  # ticks each sampled action is held
    discount: float = 0.97  # per tick: an early catch counts more than a late one
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("samples", "horizon", "repeat"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"oracle.{name}: must be > 0, got {getattr(self, name)}")
        if not 0 < self.discount <= 1:
            raise ConfigError(f"oracle.discount: must be in (0, 1], got {self.discount}")


class ChaseOracle:
    """The planner of the B worlds of `world`; call it as a policy (it ignores the observation)."""

    def __init__(self, world, config: ChaseOracleConfig | None = None) -> None:
        self.cfg = cfg = config or ChaseOracleConfig()
        self.world, self.physics = world, world.physics
        self.generator = torch.Generator(device=world.device).manual_seed(cfg.seed)
        self.plan = torch.zeros(world.num_worlds, cfg.horizon, dtype=torch.long, device=world.device)
        self.reach = world.physics.robot_radius + world.physics.object_radius
        self.move_robot, self.move_objects = partial(move_robot, self.physics), partial(move_objects, self.physics)
        if world.compiled:  # the imagined ticks are most of the cost: as the world's own graphs
            options = {"cpp.enable_tiling_heuristics": False}
            self.move_robot = torch.compile(self.move_robot, dynamic=False, options=options)
            self.move_objects = torch.compile(self.move_objects, dynamic=False, options=options)
            self.score = torch.compile(self.score, dynamic=False, options=options)

    def propose(self) -> Tensor:
        return propose(self.plan, self.cfg.samples, self.cfg.repeat, self.generator)

    def objects_ahead(self, h: int) -> Tensor:
        """(B, H, N, 2): where the objects stand when each of the next `h` ticks checks its events."""
        w = self.world
        pos, vel, ahead = w.obj_pos, w.obj_vel, []
        for _ in range(h):
            ahead.append(pos)
            if w.config.object_speed > 0:
                pos, vel = self.move_objects(pos, vel, w.obj_alive)
        return torch.stack(ahead, 1)

    def robots_ahead(self, plans: Tensor) -> Tensor:
        """(B, S, H, 2): the robot's position after each tick of each sequence."""
        w = self.world
        b, s, h = plans.shape
        pos, vel = w.robot_pos.repeat_interleave(s, 0), w.robot_vel.repeat_interleave(s, 0)
        flat, ahead = plans.reshape(b * s, h), []
        for t in range(h):
            pos, vel, _ = self.move_robot(pos, vel, flat[:, t])
            ahead.append(pos.view(b, s, 2))
        return torch.stack(ahead, 2)

    def score(self, robots: Tensor, objects: Tensor) -> Tensor:
        """(B, S): each sequence's discounted reward under the scenario's own terms."""
        w, p, cfg = self.world, self.physics, self.cfg
        h = robots.shape[2]
        gap = torch.linalg.vector_norm(robots[:, :, :, None] - objects[:, None], dim=-1) - self.reach  # (B,S,H,N)
        alive = w.obj_alive[:, None, None]
        target, obstacle = alive & w.obj_target[:, None, None], alive & ~w.obj_target[:, None, None]
        ticks = torch.arange(h, device=robots.device, dtype=torch.float32)[None, None, :, None]
        weight = cfg.discount ** ticks[..., 0]  # (1, 1, H)
        first_contact = torch.where((gap < 0) & obstacle, ticks, torch.inf).amin((-1, -2))  # (B, S)
        first_catch = torch.where((gap < 0) & target, ticks, torch.inf).amin(-2)  # (B, S, N)
        end = first_contact if p.terminate_on_contact else torch.full_like(first_contact, torch.inf)
        caught = (first_catch < torch.inf) & (first_catch <= end[..., None])  # a catch in the contact's tick counts
        value = p.reward.target * torch.where(caught, cfg.discount**first_catch, 0.0).sum(-1)
        touched = torch.where((gap < 0) & obstacle, 1.0, 0.0).amax(-1)  # (B, S, H): a contact this tick
        live = (ticks[..., 0] <= end[..., None]).float()  # ticks until the episode would end
        value = value + p.reward.obstacle * (touched * weight * live).sum(-1)
        clearance = torch.where(obstacle, gap, torch.inf).amin(-1)  # (B, S, H)
        if p.reward.safety_penalty > 0 and p.safety_distance > 0:
            shortfall = (1 - clearance.clamp_min(0) / p.safety_distance).clamp_min(0)
            value = value - p.reward.safety_penalty * (shortfall * weight * live).sum(-1)
        nearest = torch.where(target[:, :, 0], gap[:, :, -1], torch.inf).amin(-1)  # at the horizon
        closeness = -torch.nan_to_num(nearest, posinf=1e4) / (h * w.config.terminal_speed)
        return value + 1e-3 * closeness.clamp(-1, 0)

    def __call__(self, observation: Tensor) -> Tensor:
        plans = self.propose()
        scores = self.score(self.robots_ahead(plans), self.objects_ahead(plans.shape[-1]))
        best = scores.argmax(-1)
        h = plans.shape[-1]
        self.plan = plans.gather(1, best[:, None, None].expand(-1, 1, h))[:, 0]
        return self.plan[:, 0]
