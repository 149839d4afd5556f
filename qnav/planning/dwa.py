"""A* + DWA: a dynamic-window local planner on the global path, sensing only with the laser (`planner.mode=dwa`).

The robot cannot command a velocity, only push (accelerate, then damp: docs/world.md), so each candidate is
a velocity to hold: `directions` headings x `speeds` levels up to `max_speed` x terminal speed, and standing
still. Each tick the planner predicts, with the robot's own model, the trajectory of every candidate over
`horizon` ticks: `commit` ticks tracking the candidate, then braking (`track`: each tick the push whose
velocity after damping is nearest the wanted one), so what the robot can reach soon (the dynamic window) is
in the prediction itself, and a candidate is admissible, as in DWA, when the robot can still stop after it.
Obstacles are where the laser's rays hit them (a radius further along the ray), moving at the sensed velocity
(constant velocity); walls are the rays' wall hits. A trajectory is admissible when it keeps `margin` from
every predicted obstacle and `wall_margin` from every wall point. Among those the score is `progress` x the
rate made good along the A* path (the guide's geodesic distance field, counted up to the laser's range; a
trajectory that reaches the goal makes all of it) + `heading` x the candidate's velocity toward the guide's
waypoint + `clearance` x the smallest predicted clearance over `clearance_cap` + `speed` x its speed, each a
fraction of terminal speed or of the cap. With none admissible it takes the candidate whose first violation
comes latest. It acts the best candidate's first push.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from qnav.planning.guide import Guide
from qnav.sim import ConfigError, ScenarioConfig
from qnav.sim.physics import ACTION_DELTAS
from qnav.sim.sensing import Laser, sensed_centres


@dataclass
class DWAConfig:
    """The dynamic window's candidates, prediction and score (`planner.dwa.*`).

    heading, margin and max_speed tuned by a 3 x 2 x 2 grid (+ margins 0.5, 1) on both goal presets, seeds
    100-102 (not the reports'): best mean success at (2, 2, 0.7), margins 0.5-2 within noise; see
    docs/results/dwa_tuning.md.
    """

    horizon: int = 20  # ticks each candidate is predicted over: `commit` holding its velocity, then braking
    commit: int = 6  # ticks the candidate's velocity is held before the brake
    directions: int = 16  # headings of the candidate velocities
    speeds: int = 3  # speed levels per heading, evenly up to max_speed
    max_speed: float = 0.7  # the fastest candidate, as a fraction of the terminal speed
    margin: float = 2.0  # clearance (world units) a trajectory keeps from every predicted obstacle
    wall_margin: float = 1.0  # and from every wall point the laser sees
    progress: float = 1.0  # weight of the rate made good along the path (geodesic), over terminal speed
    heading: float = 2.0  # weight of the candidate's velocity toward the guide's waypoint, over terminal speed
    clearance: float = 0.2  # weight of the smallest predicted clearance, over clearance_cap
    clearance_cap: float = 30.0  # clearance beyond this earns nothing more (world units)
    speed: float = 0.0  # weight of the candidate's speed, over terminal speed
    # mode shield: the margin the dynamic window's way out after an action keeps; 8 had the best mean success
    # of 4, 8, 12 on both goal presets, seeds 100-101 (the goal_local brain; docs/results/goal.md)
    shield_margin: float = 8.0

    def __post_init__(self) -> None:
        for name in ("horizon", "commit", "directions", "speeds", "max_speed", "clearance_cap"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"planner.dwa.{name}: must be > 0, got {getattr(self, name)}")
        for name in ("margin", "wall_margin", "progress", "heading", "clearance", "speed", "shield_margin"):
            if getattr(self, name) < 0:
                raise ConfigError(f"planner.dwa.{name}: must be >= 0, got {getattr(self, name)}")
        if self.commit > self.horizon:
            raise ConfigError(f"planner.dwa.commit: must be <= planner.dwa.horizon, got {self.commit}")
        if self.max_speed > 1:
            raise ConfigError(f"planner.dwa.max_speed: must be <= 1 (the terminal speed), got {self.max_speed}")


def track(velocity: Tensor, wanted: Tensor, pushes: Tensor, damping: float) -> Tensor:
    """The action whose velocity after the tick is nearest `wanted`: (...) actions for (..., 2) velocities;
    `pushes` (4, 2) is each action's velocity change."""
    after = (velocity[..., None, :] + pushes) * damping
    return (after - wanted[..., None, :]).norm(dim=-1).argmin(-1)


def candidate_velocities(cfg: DWAConfig, terminal_speed: float) -> Tensor:
    """(1 + directions x speeds, 2): standing still, then each heading at each speed level."""
    angles = torch.arange(cfg.directions) * (2 * math.pi / cfg.directions)
    levels = torch.arange(1, cfg.speeds + 1) / cfg.speeds * cfg.max_speed * terminal_speed
    headings = torch.stack([angles.cos(), angles.sin()], -1)
    return torch.cat([torch.zeros(1, 2), (levels[:, None, None] * headings[None]).reshape(-1, 2)])


def squared_norm(vectors: Tensor) -> Tensor:
    """|v|^2 over the trailing axis of 2, on x and y apart (a trailing axis of 2 is slow to reduce)."""
    return vectors[..., 0] * vectors[..., 0] + vectors[..., 1] * vectors[..., 1]


def nearest_point_gap(trajectory: Tensor, points: Tensor, seen: Tensor) -> Tensor:
    """(B, C, H) distance from each predicted position (B, C, H, 2) to the nearest of `points` (B, H, K, 2)
    where `seen` (B, K); inf where none is."""
    dx = trajectory[..., 0, None] - points[:, None, ..., 0]
    dy = trajectory[..., 1, None] - points[:, None, ..., 1]
    squared = torch.where(seen[:, None, None], dx * dx + dy * dy, torch.inf)
    return squared.amin(-1).sqrt()


class DynamicWindow:
    """The planner for B worlds: `guide` gives each robot's pose, goal and path; `act` reads only the laser.
    With `compile`, `act` runs as one `torch.compile`d graph (as the world's own, with `compile_sim`)."""

    def __init__(
        self,
        scenario: ScenarioConfig,
        laser: Laser,
        guide: Guide,
        config: DWAConfig | None = None,
        compile: bool = False,
    ) -> None:
        self.cfg = cfg = config or DWAConfig()
        self.guide, self.laser = guide, laser
        self.n_rays = scenario.sensor.n_rays
        self.robot_radius, self.object_radius = scenario.robot_radius, scenario.object_radius
        self.goal_tolerance, self.terminal_speed = scenario.goal_tolerance, scenario.terminal_speed
        self.damping = scenario.damping
        self.object_speed = 1.0 / laser.obj_vel_scale  # sensed velocities back to world units per tick
        self.own_speed = 1.0 / laser.own_vel_scale
        device = laser.ray_dirs.device
        self.pushes = torch.tensor(ACTION_DELTAS, device=device) * scenario.accel
        self.velocities = candidate_velocities(cfg, scenario.terminal_speed).to(device)
        self.ticks = torch.arange(1, cfg.horizon + 1, device=device, dtype=torch.float32)
        if compile:
            self.act = torch.compile(self.act, dynamic=False)
            self.shield = torch.compile(self.shield, dynamic=False)

    def own_velocity(self, observation: Tensor) -> Tensor:
        return observation[:, 5 * self.n_rays : 5 * self.n_rays + 2] * self.own_speed

    def predict(self, observation: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """(first actions (B, C), trajectories (B, C, H, 2) relative to the robot, obstacle clearance
        (B, C, H), wall clearance (B, C, H)) of every candidate, from the laser reading alone."""
        b, c = observation.shape[0], self.velocities.shape[0]
        velocity = self.own_velocity(observation)[:, None].expand(b, c, 2)
        first, trajectory = self.roll(velocity, self.velocities.expand(b, c, 2), self.cfg.commit)
        return first, trajectory, *self.gaps(observation, trajectory)

    def roll(self, velocity: Tensor, wanted: Tensor, commit: int, horizon: int | None = None) -> tuple[Tensor, Tensor]:
        """(first actions, trajectories (..., H, 2) relative to the start) from `velocity` (..., 2): `commit`
        ticks tracking `wanted`, then braking, over `horizon` ticks (the configured one if None)."""
        position, trajectory, first = torch.zeros_like(velocity), [], None
        for t in range(self.cfg.horizon if horizon is None else horizon):
            action = track(velocity, wanted if t < commit else torch.zeros_like(wanted), self.pushes, self.damping)
            first = action if first is None else first
            velocity = (velocity + self.pushes[action]) * self.damping
            position = position + velocity
            trajectory.append(position)
        return first, torch.stack(trajectory, -2)

    def gaps(self, observation: Tensor, trajectory: Tensor) -> tuple[Tensor, Tensor]:
        """(obstacle clearance, wall clearance), each (B, C, H), of trajectories (B, C, H, 2) relative to the
        robot: obstacles where the laser sees them, moving at their sensed velocity; walls still."""
        b = observation.shape[0]
        rays = observation[:, : 5 * self.n_rays].reshape(b, self.n_rays, 5)
        dirs, reach = self.laser.ray_dirs, self.laser.max_range
        wall, obstacle = rays[..., 0], rays[..., 2]
        centre = sensed_centres(self.laser, obstacle)  # (B, K, 2)
        moving = centre[:, None] + rays[:, None, :, 3:5] * self.object_speed * self.ticks[None, :, None, None]
        obstacle_gap = nearest_point_gap(trajectory, moving, obstacle < 1) - (self.robot_radius + self.object_radius)
        walls = ((wall * reach)[..., None] * dirs)[:, None]  # (B, 1, K, 2): still
        wall_gap = nearest_point_gap(trajectory, walls, wall < 1) - self.robot_radius
        return obstacle_gap, wall_gap

    def safe_actions(self, observation: Tensor) -> Tensor:
        """(B, 4) bool: each action after which the dynamic window still has an admissible candidate (keeping
        `shield_margin` from the obstacles and `wall_margin` from the walls the laser sees), i.e. the planner
        can still take over: the shield's test. (Braking alone is no way out: a moving obstacle hits a robot
        that stands.)"""
        b, c, h = observation.shape[0], self.velocities.shape[0], self.cfg.horizon
        velocity = self.own_velocity(observation)[:, None]
        after = (velocity + self.pushes) * self.damping  # (B, 4, 2): the velocity, and the position, a tick on
        start = after[:, :, None].expand(b, 4, c, 2)
        _, rest = self.roll(start, self.velocities.expand(b, 4, c, 2), self.cfg.commit, h - 1)
        trajectory = torch.cat([start[..., None, :], start[..., None, :] + rest], -2).reshape(b, 4 * c, h, 2)
        clear = self.admissible(observation, *self.gaps(observation, trajectory), self.cfg.shield_margin)
        return clear.all(-1).reshape(b, 4, c).any(-1)

    def shield(self, observation: Tensor, action: Tensor) -> tuple[Tensor, Tensor]:
        """(action, kept) (B,): `action` where it is safe (`safe_actions`), else the planner's own choice (a
        learned local policy kept where the dynamic window can still take over), and where it was kept."""
        kept = self.safe_actions(observation).gather(1, action[:, None])[:, 0]
        return torch.where(kept, action, self.act(observation)), kept

    def admissible(
        self, observation: Tensor, obstacle_gap: Tensor, wall_gap: Tensor, margin: float | None = None
    ) -> Tensor:
        """(B, C, H) bool: where each predicted trajectory keeps its margins (`margin`: the obstacles', if not
        the configured one), or, where the robot is nearer than a margin already, comes no nearer than it is (a
        robot against a wall would otherwise find every way out inadmissible, and stay)."""
        margin = self.cfg.margin if margin is None else margin
        b = observation.shape[0]
        rays = observation[:, : 5 * self.n_rays].reshape(b, self.n_rays, 5)
        obstacle_now, wall_now = (rays[..., [2, 0]].amin(1) * self.laser.max_range - self.robot_radius).unbind(-1)
        obstacle_need = obstacle_now.clamp(max=margin)[:, None, None]
        wall_need = wall_now.clamp(max=self.cfg.wall_margin)[:, None, None]
        return (obstacle_gap >= obstacle_need) & (wall_gap >= wall_need)

    def __call__(self, observation: Tensor) -> Tensor:
        return self.act(observation)

    def act(self, observation: Tensor) -> Tensor:
        """The first push of the best admissible candidate, per world (B,)."""
        cfg, guide = self.cfg, self.guide
        first, trajectory, obstacle_gap, wall_gap = self.predict(observation)
        clear = self.admissible(observation, obstacle_gap, wall_gap)
        safe = clear.all(-1)  # (B, C)
        # progress counts up to where the laser has seen: past it a trajectory may cross an unseen wall
        seen = (squared_norm(trajectory) <= (self.laser.max_range - self.robot_radius) ** 2).long().cumprod(-1)
        used = seen.sum(-1).clamp_min(1)  # (B, C) ticks of each trajectory inside the seen range
        last = trajectory.gather(2, (used - 1)[..., None, None].expand(-1, -1, 1, 2))[:, :, 0]
        here = guide.geodesic(guide.position)[:, None]
        there = guide.geodesic(guide.position[:, None] + last)
        goal = (guide.goal - guide.position)[:, None, None]
        at_goal = (squared_norm(trajectory - goal) < self.goal_tolerance**2) & (seen > 0)
        reach_tick = torch.where(at_goal, self.ticks, torch.inf).amin(-1)
        # the rate made good along the path, as a fraction of terminal speed (reaching the goal: all of it)
        gained = torch.where(at_goal.any(-1), here / reach_tick, (here - there) / used) / self.terminal_speed
        gained = torch.nan_to_num(gained, nan=-1.0, posinf=-1.0, neginf=-1.0).clamp(-1.0, 1.0)
        nearest = obstacle_gap.amin(-1).clamp(0, cfg.clearance_cap) / cfg.clearance_cap
        speed = self.velocities.norm(dim=-1) / self.terminal_speed
        heading = guide.direction @ self.velocities.T / self.terminal_speed
        score = cfg.progress * gained + cfg.heading * heading + cfg.clearance * nearest + cfg.speed * speed
        # none admissible: the candidate whose first violation comes latest, then the clearest
        lasts = clear.long().cumprod(-1).sum(-1).float() + nearest
        pick = torch.where(safe.any(-1), torch.where(safe, score, -torch.inf).argmax(-1), lasts.argmax(-1))
        return first.gather(1, pick[:, None])[:, 0]
