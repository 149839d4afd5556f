"""The laser: rays cast against the walls and the live objects, and the observation read from the hits.

Pure tensor functions of a frozen record (`Laser`). A reading is `cast` (the nearest wall and object along
each ray, with what the ray reports of that object), then `reading` (5 values per ray and the robot's own
velocity: docs/world.md's 152); compiled, the two are one graph.
`goal_inputs` are the optional extras after the reading (`sensor.goal_inputs`), a few ops on (B, 2).
`perceive` turns an exact reading into a robot's laser's (range noise, dropped rays), given the draws.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from qnav.sim import geometry
from qnav.sim.config import CircleRange, RayDirection, ScenarioConfig
from qnav.sim.graphs import as_mask

VALUES_PER_RAY = ("wall_range", "target_range", "obstacle_range", "sensed_vx", "sensed_vy")


def ray_directions(config: ScenarioConfig) -> Tensor:
    """Unit vectors (K, 2) of the laser's rays, in observation order."""
    angles = torch.tensor(config.sensor.ray_angles(), dtype=torch.float64)
    first, second = torch.cos(angles), torch.sin(angles)
    if config.sensor.direction is RayDirection.sin_cos:
        first, second = second, first
    return torch.stack((first, second), dim=-1).to(torch.float32)


def slot_count(config: ScenarioConfig) -> int | None:
    """How many objects in the laser's reach the compiled casting loop visits per world (None: all of them).

    The expected count plus four standard deviations (Poisson) plus 4, a multiple of 4; worlds with more are
    read again eagerly (see `geometry.cast_circles`). Not in waterworld's sensor mode, whose quirk has no such
    simple bound on the reach.
    """
    c, sensor = config, config.sensor
    sensed = c.total_objects  # the goal task's beacon is cast apart (`beacon_range`)
    reach = sensor.max_range + c.object_radius + 1
    expected = sensed * min(1.0, math.pi * reach * reach / (c.width * c.height))
    slots = 4 * math.ceil((expected + 4 * math.sqrt(expected) + 4) / 4)
    return slots if slots < sensed and sensor.circle_range is not CircleRange.waterworld else None


@dataclass(frozen=True, eq=False)
class Laser:
    """One scenario's laser and the walls it sees: one layout's, or with a leading (P,) a pool of P layouts
    (`layout_pool`), of which a reading takes each world's by its `layout` index."""

    ray_dirs: Tensor  # (K, 2) with columns contiguous (a transposed (2, K)): graphs load ux and uy as vectors
    max_range: float
    seg_a: Tensor  # (S, 2) wall starts
    seg_e: Tensor  # (S, 2) wall end - start
    segments: Tensor  # (S, 4) rows of seg_a and seg_e: the compiled casting loop reads one row per wall
    inv_denom: Tensor  # (S, K) 1 / (ray x wall), inf where parallel: the casting loop's per-ray constants
    object_radius: float
    waterworld: bool  # the demo's item and wall tests (`sensor.circle_range: waterworld`)
    slots: int | None  # see `slot_count`
    obj_vel_scale: float  # sensed object velocities are multiplied by this (1 / object_speed when normalised)
    own_vel_scale: float  # the robot's own velocity likewise (1 / terminal speed)

    @classmethod
    def of(cls, config: ScenarioConfig, seg_a: Tensor, seg_e: Tensor) -> Laser:
        c, sensor = config, config.sensor
        dirs = ray_directions(c).to(seg_a.device)
        denom = dirs[:, 0, None] * seg_e[..., None, :, 1] - dirs[:, 1, None] * seg_e[..., None, :, 0]  # (P,) K, S
        return cls(
            ray_dirs=dirs.T.contiguous().T,
            max_range=sensor.max_range,
            seg_a=seg_a,
            seg_e=seg_e,
            segments=torch.cat((seg_a, seg_e), -1).contiguous(),
            inv_denom=(1.0 / denom).transpose(-1, -2).contiguous(),
            object_radius=c.object_radius,
            waterworld=sensor.circle_range is CircleRange.waterworld,
            slots=slot_count(c),
            obj_vel_scale=1.0 / c.object_speed if sensor.normalize_velocity and c.object_speed > 0 else 1.0,
            own_vel_scale=1.0 / c.terminal_speed if sensor.normalize_velocity else 1.0,
        )


def sensed_centres(laser: Laser, obstacle_range: Tensor) -> Tensor:
    """(..., K, 2) where each ray's obstacle is guessed to be, relative to the robot, from its obstacle range
    (..., K) over the max range: one radius past the point the ray hits, along the ray (the planners' guess)."""
    return (obstacle_range * laser.max_range + laser.object_radius)[..., None] * laser.ray_dirs


def sense(
    laser: Laser,
    robot_pos,
    robot_vel,
    obj_pos,
    obj_vel,
    obj_target,
    obj_alive,
    beacon=None,
    layout=None,
    unroll: bool = False,
):
    """(overflow, reading) of the state: `cast`, then `reading`; `beacon` (B, 2): the goal task's, if shown;
    `layout` (B,): each world's layout in the laser's pool (`layout_pool`).

    `unroll` is the compiled form, one graph for any number of worlds: loops with running minima that carry
    each ray's hit along (no gathers by ray), so inductor fuses casting and reading into vectorised loops."""
    overflow, *hits = cast(laser, robot_pos, obj_pos, obj_vel, obj_target, obj_alive, unroll, layout)
    return overflow, reading(laser, robot_vel, *hits, robot_pos=robot_pos, beacon=beacon)


def beacon_range(laser: Laser, robot_pos: Tensor, beacon: Tensor) -> Tensor:
    """(B, K) range along each ray to the beacon, a circle of the objects' radius (inf where a ray misses it)."""
    q = beacon - robot_pos
    ux, uy = laser.ray_dirs[:, 0], laser.ray_dirs[:, 1]
    return geometry._ray_circle(q[:, 0, None], q[:, 1, None], ux, uy, laser.max_range, laser.object_radius, False)[0]


def cast(
    laser: Laser, robot_pos, obj_pos, obj_vel, obj_target, obj_alive, unroll: bool = False, layout=None
) -> tuple[Tensor | None, ...]:
    """(overflow, the rays' nearest wall (B, K), and their nearest live object's key, range, target flag (0/1)
    and sensed velocity x, y (B, K) each; no object: the wall alone).

    `unroll` is the compiled form: unrolled loops over the walls and the objects in reach (`Laser.slots`);
    `overflow` (B,) flags the worlds with more (see `geometry.cast_circles`), None without slots. `layout` (B,)
    picks each world's walls from the laser's pool."""
    segments, inv_denom, seg_a, seg_e = laser.segments, laser.inv_denom, laser.seg_a, laser.seg_e
    if layout is not None:
        segments, inv_denom, seg_a, seg_e = segments[layout], inv_denom[layout], seg_a[layout], seg_e[layout]
    if unroll:
        ux, uy = laser.ray_dirs[:, 0], laser.ray_dirs[:, 1]
        ox, oy = robot_pos[:, 0, None], robot_pos[:, 1, None]
        wall_t = geometry.cast_segments_unrolled(ox, oy, ux, uy, laser.max_range, segments, inv_denom, laser.waterworld)
    else:
        wall_t = geometry.cast_segments(robot_pos, laser.ray_dirs, laser.max_range, seg_a, seg_e, laser.waterworld)
    if not obj_pos.shape[1]:
        return None, wall_t
    scale = laser.obj_vel_scale
    payload = (as_mask(obj_target).float(), obj_vel[..., 0] * scale, obj_vel[..., 1] * scale)
    *hits, overflow = geometry.cast_circles(
        robot_pos,
        laser.ray_dirs,
        laser.max_range,
        obj_pos,
        laser.object_radius,
        as_mask(obj_alive),  # bool or the graphs' uint8
        laser.waterworld,
        payload,
        unroll,
        laser.slots if unroll else None,
    )
    return overflow, wall_t, *hits


def reading(
    laser: Laser,
    robot_vel,
    wall_t,
    key=None,
    hit_range=None,
    is_target=None,
    sensed_vx=None,
    sensed_vy=None,
    robot_pos=None,
    beacon=None,
) -> Tensor:
    """The (B, 152) observation from the casting's results: 5 values per ray, then the robot's velocity.

    `beacon` (B, 2), the goal task's, seen from `robot_pos` (B, 2): it shows in a ray's target value where no
    wall is nearer, and hides nothing (it is not an object: the walls and objects behind it read as without it)."""
    max_range = laser.max_range
    B, K = wall_t.shape
    ones = torch.ones_like(wall_t)
    if key is not None:
        item = key < wall_t  # walls win ties (tested first in the demo)
        target, obstacle = item & (is_target > 0.5), item & (is_target < 0.5)
        target_val = torch.where(target, hit_range / max_range, ones)
        obstacle_val = torch.where(obstacle, hit_range / max_range, ones)
        sensed_vx, sensed_vy = torch.where(item, sensed_vx, 0.0), torch.where(item, sensed_vy, 0.0)
        wall_val = torch.where(~item & (wall_t <= max_range), wall_t / max_range, ones)
    else:
        target_val = obstacle_val = ones
        sensed_vx = sensed_vy = torch.zeros_like(wall_t)
        wall_val = torch.where(wall_t <= max_range, wall_t / max_range, ones)
    if beacon is not None:  # walls win ties, as for the objects
        beacon_t = beacon_range(laser, robot_pos, beacon)
        target_val = torch.minimum(target_val, torch.where(beacon_t < wall_t, beacon_t / max_range, ones))
    rays = torch.stack((wall_val, target_val, obstacle_val, sensed_vx, sensed_vy), dim=-1)
    return torch.cat((rays.reshape(B, K * 5), robot_vel * laser.own_vel_scale), dim=-1)


def perceive(reading: Tensor, noise: Tensor | None, dropped: Tensor | None) -> Tensor:
    """The exact `reading` (n, 5 K + 2) as a robot's laser returns it (`sensor.range_noise`, `sensor.drop_prob`).

    `noise` (n, K): each ray's range error over the max range, added to the ray's range values that hold a hit
    (below 1), clamped to [0, 1] (the sensed velocity stays); `dropped` (n, K) bool: rays that return nothing,
    read as nothing in range (ranges 1, velocities 0). The robot's own velocity is kept."""
    n, K = reading.shape[0], (noise if noise is not None else dropped).shape[1]
    rays = reading[:, : 5 * K].reshape(n, K, 5)
    ranges, velocities = rays[..., :3], rays[..., 3:]
    if noise is not None:
        ranges = torch.where(ranges < 1, (ranges + noise[..., None]).clamp(0, 1), ranges)
    if dropped is not None:
        ranges = ranges.masked_fill(dropped[..., None], 1.0)
        velocities = velocities.masked_fill(dropped[..., None], 0.0)
    return torch.cat((torch.cat((ranges, velocities), -1).reshape(n, 5 * K), reading[:, 5 * K :]), -1)


def goal_inputs(robot_pos: Tensor, beacon: Tensor, goal_range: float) -> Tensor:
    """(B, 3) `GOAL_INPUTS`: cos and sin of the bearing from the robot to the beacon (from +x towards +y, as the
    rays; 0, 0 on the beacon itself) and the distance between them / `goal_range` (`sensor.goal_range`), at most 1."""
    offset = beacon - robot_pos
    distance = offset.norm(dim=-1, keepdim=True)
    return torch.cat((offset / distance.clamp_min(1e-6), (distance / goal_range).clamp_max(1.0)), -1)
