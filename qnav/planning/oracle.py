"""The oracle (`planner.mode=oracle`): model-predictive control on the simulator's own state. PRIVILEGED.

It reads what no robot senses: every obstacle's true position and velocity, and it predicts with the
simulator's own functions (`physics.move_robot`, `physics.move_objects`, the contact and goal rules of a
tick), so its predictions are exact. It is an upper bound for the goal task, not a robot method.

Each tick, for every world, it scores `samples` action sequences over `horizon` ticks (actions held `repeat`
ticks each, a random cut of the previous plan followed by random actions), plus the previous plan shifted by
a tick and each action held throughout: reaching the goal scores highest (earlier better), a contact lowest
(later better), else the geodesic distance gained along the path (the guide's field, per horizon at
terminal speed) plus `clearance` x the smallest clearance (capped at the safety distance). It acts the best
sequence's first action and keeps the sequence for the next tick. The obstacles do not react to the robot, so
their futures are computed once per tick for all sequences.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import torch
from torch import Tensor

from qnav.planning.guide import Guide
from qnav.sim import ConfigError
from qnav.sim.physics import Physics, move_objects, move_robot


@dataclass
class OracleConfig:
    """The privileged planner's search (`planner.oracle.*`)."""

    samples: int = 64  # random sequences per world and tick (besides the previous plan and the 4 constant ones)
    horizon: int = 30  # ticks each sequence is simulated
    repeat: int = 5  # ticks each sampled action is held
    clearance: float = 0.1  # weight of the smallest clearance (over the safety distance) against progress
    seed: int = 0  # the sampler's generator

    def __post_init__(self) -> None:
        for name in ("samples", "horizon", "repeat"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"planner.oracle.{name}: must be > 0, got {getattr(self, name)}")
        if self.clearance < 0:
            raise ConfigError(f"planner.oracle.clearance: must be >= 0, got {self.clearance}")


def imagined_tick(p: Physics, robot_pos, robot_vel, action, obstacles, present, goal):
    """One tick of B x S imagined robots against the B worlds' obstacles where they stand (B, N, 2), as
    `physics.advance` and `goal_events` check them: (position, velocity, obstacle gap (B, S), at goal (B, S))."""
    robot_pos, robot_vel, _ = move_robot(p, robot_pos, robot_vel, action)
    b = goal.shape[0]
    pos = robot_pos.view(b, -1, 2)
    if obstacles.shape[1]:
        reach = p.robot_radius + p.object_radius
        gap = torch.linalg.vector_norm(obstacles[:, None] - pos[:, :, None], dim=-1) - reach
        gap = torch.where(present[:, None], gap, torch.inf).amin(-1)
    else:
        gap = torch.full(pos.shape[:2], torch.inf, device=pos.device)
    at_goal = torch.linalg.vector_norm(pos - goal[:, None], dim=-1) < p.goal_tolerance
    return robot_pos, robot_vel, gap, at_goal


def propose(plan: Tensor, samples: int, repeat: int, generator: torch.Generator) -> Tensor:
    """(B, samples + 5, H) sequences from the previous plan (B, H): it shifted by a tick, each action held, then
    `samples` random cuts of it followed by random actions held `repeat` ticks each."""
    device = plan.device
    b, h = plan.shape
    shifted = torch.cat([plan[:, 1:], plan[:, -1:]], 1)
    held = torch.arange(4, device=device)[None, :, None].expand(b, 4, h)
    draws = torch.randint(0, 4, (b, samples, -(-h // repeat)), generator=generator, device=device)
    cut = torch.randint(0, h, (b, samples, 1), generator=generator, device=device)
    fresh = draws.repeat_interleave(repeat, -1)[..., :h]
    mutated = torch.where(torch.arange(h, device=device) < cut, shifted[:, None], fresh)
    return torch.cat([shifted[:, None], held, mutated], 1)


class Oracle:
    """The planner for the B worlds of `world` (it reads their state each call; `guide` gives the path)."""

    def __init__(self, world, guide: Guide, config: OracleConfig | None = None) -> None:
        self.cfg = cfg = config or OracleConfig()
        self.world, self.guide = world, guide
        c = world.config
        self.safety, self.terminal_speed = max(c.safety_distance, 1e-6), c.terminal_speed
        self.generator = torch.Generator(device=world.device).manual_seed(cfg.seed)
        self.plan = torch.zeros(world.num_worlds, cfg.horizon, dtype=torch.long, device=world.device)
        strided = {"cpp.enable_tiling_heuristics": False}  # as the world's own graphs (`compile_plan`)
        self.tick, self.move_objects = partial(imagined_tick, world.physics), partial(move_objects, world.physics)
        if world.compiled:
            self.tick = torch.compile(self.tick, dynamic=False, options=strided)
            self.move_objects = torch.compile(self.move_objects, dynamic=False, options=strided)

    def propose(self) -> Tensor:
        return propose(self.plan, self.cfg.samples, self.cfg.repeat, self.generator)

    def simulate(self, plans: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """(positions (B, S, H, 2), obstacle gap (B, S, H), at goal (B, S, H)) of the sequences `plans`
        (B, S, H) from the worlds' current state."""
        w = self.world
        b, s, h = plans.shape
        obstacles, velocities = w.obj_pos, w.obj_vel
        present = w.obj_alive & ~w.obj_target
        robot_pos = w.robot_pos.repeat_interleave(s, 0)
        robot_vel = w.robot_vel.repeat_interleave(s, 0)
        flat = plans.reshape(b * s, h)
        positions, gaps, at_goal = [], [], []
        for t in range(h):
            robot_pos, robot_vel, gap, reached = self.tick(robot_pos, robot_vel, flat[:, t], obstacles, present, w.goal)
            positions.append(robot_pos.view(b, s, 2))
            gaps.append(gap)
            at_goal.append(reached)
            if w.config.object_speed > 0:
                obstacles, velocities = self.move_objects(obstacles, velocities, w.obj_alive)
        return torch.stack(positions, 2), torch.stack(gaps, 2), torch.stack(at_goal, 2)

    def __call__(self, observation: Tensor) -> Tensor:
        plans = self.propose()
        positions, gap, at_goal = self.simulate(plans)
        h = plans.shape[-1]
        ticks = torch.arange(1, h + 1, device=plans.device, dtype=torch.float32)
        first_contact = torch.where(gap < 0, ticks, torch.inf).amin(-1)
        first_goal = torch.where(at_goal, ticks, torch.inf).amin(-1)
        here = self.guide.geodesic(self.world.robot_pos)
        gained = (here[:, None] - self.guide.geodesic(positions[:, :, -1])) / (h * self.terminal_speed)
        nearest = gap.amin(-1).clamp(0, self.safety) / self.safety
        score = torch.nan_to_num(gained, nan=-1.0, posinf=-1.0, neginf=-1.0).clamp(-1, 1) + self.cfg.clearance * nearest
        score = torch.where(first_contact < torch.inf, -3.0 + first_contact / h, score)
        reached = (first_goal < torch.inf) & (first_goal <= first_contact)  # a goal wins its tick's contact
        score = torch.where(reached, 3.0 - first_goal / h, score)
        best = score.argmax(-1)
        self.plan = plans.gather(1, best[:, None, None].expand(-1, 1, h))[:, 0]
        return self.plan[:, 0]
