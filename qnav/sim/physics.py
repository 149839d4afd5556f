"""The tick's physics: pure tensor functions of a frozen parameter record (`Physics`), B worlds at once.

`advance` is a tick up to the laser reading, in the WaterWorld demo's order (docs/world.md): act, move the
robot and resolve its wall contact (`move_robot`), age the objects, check catches and contacts against the
objects where they stand, move the objects (bounce), remove old ones (the waterworld rule), reward and end
episodes (`events_and_objects`). Respawns and the reading follow in `World.step`. No function draws random
numbers or has data-dependent shapes, so `torch.compile` can fuse them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import torch
from torch import Tensor

from qnav.sim import geometry
from qnav.sim.config import (
    Boundary,
    ObstacleContact,
    ObstacleMotion,
    Respawn,
    RewardConfig,
    ScenarioConfig,
    SocialForceConfig,
    WallContact,
)
from qnav.sim.graphs import as_flags

ACTION_NAMES = ("left", "right", "forward", "backward")
# action k changes the velocity by accel * ACTION_DELTAS[k]: 0: vx -= a, 1: vx += a, 2: vy -= a, 3: vy += a
ACTION_DELTAS = ((-1.0, 0.0), (1.0, 0.0), (0.0, -1.0), (0.0, 1.0))
NO_COMMAND = len(ACTION_DELTAS)  # the simulator's own action: no velocity change (the latency queue's start)


@dataclass(frozen=True, eq=False)
class Physics:
    """One scenario's constants of the tick, fixed when its world is made."""

    width: float
    height: float
    clamp: bool  # the WaterWorld rule: centres kept in [1, W-1] x [1, H-1], no walls (`boundary: clamp`)
    walls: geometry.Walls | geometry.WorldWalls  # the latter: every world's own (`layout_pool`)
    robot_radius: float
    object_radius: float
    action_deltas: Tensor  # (5, 2) the velocity change of each action: accel * ACTION_DELTAS, then NO_COMMAND's 0
    damping: float
    substeps: int  # robot moves per tick, each shorter than its radius, so it cannot tunnel through a wall
    slide: bool  # on wall contact the robot keeps its tangential velocity (`wall_contact: slide`), else stops
    object_speed: float
    object_collisions: bool
    social_force: SocialForceConfig | None  # the obstacles walk like people (`obstacle_motion: social_force`)
    num_objects: int
    terminate_on_contact: bool  # an obstacle contact ends the episode (`obstacle_contact: terminate`)
    waterworld_respawn: bool  # the demo's trickle refill and ageing (`respawn: waterworld`)
    refill_every: int
    refill_prob: float
    max_age: int
    age_check_every: int
    age_removal_prob: float
    max_steps: int | None
    safety_distance: float
    goal_tolerance: float
    reward: RewardConfig

    @classmethod
    def of(cls, config: ScenarioConfig, walls: geometry.Walls | geometry.WorldWalls, device: torch.device) -> Physics:
        c = config
        clamp = c.boundary is Boundary.clamp
        return cls(
            width=c.width,
            height=c.height,
            clamp=clamp,
            walls=walls,
            robot_radius=c.robot_radius,
            object_radius=c.object_radius,
            action_deltas=torch.tensor((*ACTION_DELTAS, (0.0, 0.0)), device=device) * c.accel,
            damping=c.damping,
            substeps=1 if clamp else substeps_of(c),
            slide=c.wall_contact is WallContact.slide,
            object_speed=c.object_speed,
            object_collisions=c.object_collisions,
            social_force=replace(c.social_force) if c.obstacle_motion is ObstacleMotion.social_force else None,
            num_objects=c.total_objects,
            terminate_on_contact=c.obstacle_contact is ObstacleContact.terminate,
            waterworld_respawn=c.respawn is Respawn.waterworld,
            refill_every=c.refill_every,
            refill_prob=c.refill_prob,
            max_age=c.max_age,
            age_check_every=c.age_check_every,
            age_removal_prob=c.age_removal_prob,
            max_steps=c.max_steps,
            safety_distance=c.safety_distance,
            goal_tolerance=c.goal_tolerance,
            reward=replace(c.reward),
        )


def substeps_of(config: ScenarioConfig) -> int:
    """The robot's moves per tick among walls: each shorter than its radius (at the diagonal terminal speed)."""
    return max(1, math.ceil(math.sqrt(2) * config.terminal_speed / config.robot_radius))


def wall_reach(config: ScenarioConfig) -> float:
    """How far from a circle's centre, after a move, a wall can be that pushes it: its radius plus the move (the
    robot's sub-step at the diagonal terminal speed, an object's at twice its diagonal speed), plus 2 of margin;
    unbounded when objects collide (their speeds are then not bounded per object)."""
    if config.object_collisions:
        return math.inf
    robot = config.robot_radius + math.sqrt(2) * config.terminal_speed / substeps_of(config)
    reach = max(robot, config.object_radius + 2 * math.sqrt(2) * config.object_speed)
    if config.obstacle_motion is ObstacleMotion.social_force:  # the walls that steer an obstacle
        reach = max(reach, config.object_radius + config.social_force.wall_range)
    return reach + 2.0


def advance(p: Physics, robot_pos, robot_vel, action, *state):
    """`move_robot`, then `events_and_objects`: the state after the tick, the slots to respawn, the events."""
    return events_and_objects(p, *move_robot(p, robot_pos, robot_vel, action), *state)


def move_robot(p: Physics, robot_pos: Tensor, robot_vel: Tensor, action: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Accelerate, damp, move and resolve the walls: (position, velocity, wall contact)."""
    robot_vel = (robot_vel + p.action_deltas[action]) * p.damping
    if p.clamp:  # the demo: clamp to [1, W-1] x [1, H-1] and stop
        robot_pos = robot_pos + robot_vel
        hi = torch.tensor([p.width - 1.0, p.height - 1.0], device=robot_pos.device)
        wall_contact = ((robot_pos < 1.0) | (robot_pos > hi)).any(-1)
        robot_pos = torch.minimum(robot_pos.clamp_min(1.0), hi)
        return robot_pos, torch.where(wall_contact[:, None], 0.0, robot_vel), wall_contact
    wall_contact = torch.zeros(robot_pos.shape[0], dtype=torch.bool, device=robot_pos.device)
    for _ in range(p.substeps):
        prev = robot_pos
        robot_pos = robot_pos + robot_vel / p.substeps
        push = torch.stack(
            geometry.segment_push_walls(*robot_pos.unbind(-1), *prev.unbind(-1), p.robot_radius, p.walls), -1
        )
        robot_pos = robot_pos + push
        push_len = torch.linalg.vector_norm(push, dim=-1, keepdim=True)
        touched = push_len > 0
        wall_contact = wall_contact | touched[:, 0]
        if not p.slide:
            robot_vel = torch.where(touched, 0.0, robot_vel)
        else:
            normal = push / push_len.clamp_min(1e-12)
            into = (robot_vel * normal).sum(-1, keepdim=True).clamp_max(0)
            robot_vel = robot_vel - torch.where(touched, into * normal, 0.0)
    return robot_pos, robot_vel, wall_contact


def events_and_objects(
    p: Physics, robot_pos, robot_vel, wall_contact, obj_pos, obj_vel, obj_target, obj_alive, obj_age, steps, clock, rand
):
    """Events, object motion, ageing, rewards and episode ends after the robot has moved.

    The masks come and go as uint8 (`qnav.sim.graphs`); `rand` (B, 1 + N) holds the waterworld rule's draws
    of this tick (the refill, then one age draw per slot), None under other rules. Returns (state, the slots
    to respawn (B, N) uint8, events: reward, terminated, truncated, caught, contacts, wall contact, clearance).
    """
    N = p.num_objects
    clock = clock + 1
    steps = steps + 1

    # events, checked against the objects where they stand. The masks are 0/1 floats here (exact: products
    # and sums of small integers), as inductor's CPU code handles bool tensors element by element.
    obj_age = obj_age + obj_alive.long()
    target_flags, is_target, alive = obj_target, obj_target.float(), obj_alive.float()
    gap = torch.linalg.vector_norm(obj_pos - robot_pos[:, None, :], dim=-1) - (p.robot_radius + p.object_radius)
    touching = torch.where(gap < 0, alive, 0.0)
    caught = (touching * is_target).sum(-1).int()
    contacts = (touching * (1 - is_target)).sum(-1).int()
    obstacle = alive * (1 - is_target)
    clearance = torch.where(obstacle > 0.5, gap, geometry.INF).amin(-1) if N else steps * geometry.INF
    removed = touching * is_target if p.terminate_on_contact else touching
    alive = alive * (1 - removed)
    obj_alive = alive > 0.5

    # the objects move and bounce (the obstacles steered first, where they walk like people)
    if p.object_speed > 0:
        if p.social_force is not None:
            obj_vel = steer_obstacles(p, robot_pos, obj_pos, obj_vel, alive, alive * (1 - is_target))
        obj_pos, obj_vel = move_objects(p, obj_pos, obj_vel, obj_alive)

    # removal by age; the slots that respawn this tick
    if p.waterworld_respawn and N:
        refill_draw, age_draw = rand[:, 0], rand[:, 1:]
        check_age = (clock % p.age_check_every == 0)[:, None]
        obj_alive = obj_alive & ~(check_age & (obj_age > p.max_age) & (age_draw < p.age_removal_prob))
        refill = (obj_alive.sum(-1) < N) & (clock % p.refill_every == 0) & (refill_draw < p.refill_prob)
        first_dead = torch.nn.functional.one_hot((~obj_alive).long().argmax(-1), N).bool()
        need = first_dead & refill[:, None] & ~obj_alive
        need = as_flags(need)
    else:
        need = (1 - alive).to(torch.uint8)

    reward = p.reward.target * caught + p.reward.obstacle * contacts + p.reward.step
    reward = reward + p.reward.wall * wall_contact
    if p.reward.idle != 0:
        reward = reward + p.reward.idle * (torch.linalg.vector_norm(robot_vel, dim=-1) < p.reward.idle_speed)
    if (p.reward.safety_penalty > 0 or p.reward.safety_step > 0) and p.safety_distance > 0:
        near = clearance < p.safety_distance
        shortfall = 1 - clearance.clamp_min(0) / p.safety_distance
        reward = reward - torch.where(near, p.reward.safety_penalty * shortfall + p.reward.safety_step, 0.0)
    terminated = contacts > 0 if p.terminate_on_contact else torch.zeros_like(wall_contact)
    truncated = (steps >= p.max_steps) & ~terminated if p.max_steps is not None else torch.zeros_like(wall_contact)

    alive_flags = as_flags(obj_alive)
    state = (robot_pos, robot_vel, obj_pos, obj_vel, target_flags, alive_flags, obj_age, steps, clock)
    return state, need, (reward.float(), terminated, truncated, caught, contacts, wall_contact, clearance)


def move_objects(p: Physics, pos: Tensor, vel: Tensor, alive: Tensor) -> tuple[Tensor, Tensor]:
    """The live objects' next positions and velocities (the others stay as they are), (B, N, 2) each.

    Works on x and y apart (no trailing axis of 2) and stacks only the results, so the compiled loop
    vectorises over the objects.
    """
    (px, py), (vx, vy) = pos.unbind(-1), vel.unbind(-1)
    mx, my = px + vx, py + vy
    if p.clamp:  # the demo: flip the velocity sign outside [1, W-1] x [1, H-1]
        out_x, out_y = (mx < 1.0) | (mx > p.width - 1.0), (my < 1.0) | (my > p.height - 1.0)
        vx, vy = torch.where(out_x, -vx, vx), torch.where(out_y, -vy, vy)
        mx, my = mx.clamp(1.0, p.width - 1.0), my.clamp(1.0, p.height - 1.0)
    else:
        push_x, push_y = geometry.segment_push_walls(mx, my, px, py, p.object_radius, p.walls)
        mx, my = mx + push_x, my + push_y
        push_len = torch.linalg.vector_norm(torch.stack((push_x, push_y), -1), dim=-1)  # as the original
        scale = push_len.clamp_min(1e-12)
        normal_x, normal_y = push_x / scale, push_y / scale
        into = vx * normal_x + vy * normal_y
        bounce = (push_len > 0) & (into < 0)
        vx = torch.where(bounce, vx - 2 * into * normal_x, vx)
        vy = torch.where(bounce, vy - 2 * into * normal_y, vy)
    if p.object_collisions:
        moved, bounced = collide_objects(p, torch.stack((mx, my), -1), torch.stack((vx, vy), -1), alive)
        (mx, my), (vx, vy) = moved.unbind(-1), bounced.unbind(-1)
    mx, my = torch.where(alive, mx, px), torch.where(alive, my, py)
    vx, vy = torch.where(alive, vx, vel[..., 0]), torch.where(alive, vy, vel[..., 1])
    return torch.stack((mx, my), dim=-1), torch.stack((vx, vy), dim=-1)


def steer_obstacles(p: Physics, robot_pos: Tensor, pos: Tensor, vel: Tensor, alive: Tensor, steered: Tensor) -> Tensor:
    """The social force model's velocities (B, N, 2) of the `steered` objects (the live obstacles; `alive` and
    `steered` (B, N) are 0/1 floats); the others' stay `vel`. A steered obstacle relaxes toward `object_speed`
    along its heading and is pushed off every other live object, the robot (`avoid_robot`) and the walls within
    `wall_range`, each push `strength * exp(-gap / range)` along the line between them (the gap between the
    surfaces), weighted 1 ahead down to `anisotropy` behind; its speed stays within sqrt(2) * object_speed, the
    bound of a straight obstacle's (and of what the laser senses)."""
    sf, radius = p.social_force, p.object_radius
    (px, py), (vx, vy) = pos.unbind(-1), vel.unbind(-1)  # x and y apart, as in `move_objects`: loops that vectorise
    speed = torch.sqrt(vx * vx + vy * vy).clamp_min(1e-6)
    hx, hy = vx / speed, vy / speed  # the heading; a still obstacle has none, and no pull, until something pushes it
    fx, fy = (p.object_speed * hx - vx) / sf.relax, (p.object_speed * hy - vy) / sf.relax

    def pushes(ax: Tensor, ay: Tensor, touching: float, hx: Tensor, hy: Tensor) -> tuple[Tensor, Tensor]:
        """The pushes along (ax, ay), the offsets from the pushers, at a centre distance `touching` when touching."""
        dist = torch.sqrt(ax * ax + ay * ay)
        nx, ny = ax / dist.clamp_min(1e-6), ay / dist.clamp_min(1e-6)
        behind = nx * hx + ny * hy  # -1: the pusher is straight ahead, 1: straight behind
        size = sf.strength * torch.exp((touching - dist) / sf.range) * (1 - (1 - sf.anisotropy) * (1 + behind) / 2)
        return size * nx, size * ny

    # every live object j on object i: (B, N, N), read from one buffer of contiguous rows (the state's interleaved
    # x and y would cost the pairs' loop 3x). An object's offset from itself is 0, and so is its push: no mask of
    # the pairs i != j, which inside the graph would cost the loop 5x
    jx, jy, ix, iy = torch.stack((px, py, hx, hy)).unbind(0)
    ox, oy = pushes(
        jx[..., None] - jx[:, None, :], jy[..., None] - jy[:, None, :], 2 * radius, ix[..., None], iy[..., None]
    )
    fx, fy = fx + (ox * alive[:, None, :]).sum(-1), fy + (oy * alive[:, None, :]).sum(-1)
    if sf.avoid_robot:
        rx, ry = pushes(px - robot_pos[:, :1], py - robot_pos[:, 1:], radius + p.robot_radius, hx, hy)
        fx, fy = fx + rx, fy + ry
    if not p.clamp:  # the walls: the push out of them of a circle radius + wall_range wide is (wall_range - gap) n
        out_x, out_y = geometry.segment_push_walls(px, py, px, py, radius + sf.wall_range, p.walls)
        depth = torch.sqrt(out_x * out_x + out_y * out_y)
        size = torch.where(depth > 0, sf.wall_strength * torch.exp((depth - sf.wall_range) / sf.range), 0.0)
        fx, fy = fx + size * out_x / depth.clamp_min(1e-6), fy + size * out_y / depth.clamp_min(1e-6)
    sx, sy = vx + fx, vy + fy
    top = math.sqrt(2) * p.object_speed
    cap = top / torch.sqrt(sx * sx + sy * sy).clamp_min(top)
    steer = steered > 0.5
    return torch.stack((torch.where(steer, sx * cap, vx), torch.where(steer, sy * cap, vy)), -1)


def collide_objects(p: Physics, pos: Tensor, vel: Tensor, alive: Tensor) -> tuple[Tensor, Tensor]:
    """Equal-mass elastic collisions between overlapping, approaching objects (pairwise sums)."""
    rel = pos[:, :, None, :] - pos[:, None, :, :]  # (B, N, N, 2) from j to i
    dist = torch.linalg.vector_norm(rel, dim=-1)
    n = p.num_objects
    pair = alive[:, :, None] & alive[:, None, :] & ~torch.eye(n, dtype=torch.bool, device=pos.device)
    overlap = pair & (dist < 2 * p.object_radius) & (dist > 1e-9)
    normal = rel / dist.clamp_min(1e-9)[..., None]
    closing = ((vel[:, :, None, :] - vel[:, None, :, :]) * normal).sum(-1)  # < 0: approaching
    exchange = torch.where(overlap & (closing < 0), closing, 0.0)
    vel = vel - (exchange[..., None] * normal).sum(2)
    depth = torch.where(overlap, 2 * p.object_radius - dist, 0.0)
    pos = pos + 0.5 * (depth[..., None] * normal).sum(2)
    return pos, vel


def goal_events(p: Physics, before: Tensor, robot_pos: Tensor, goal: Tensor, beacon: Tensor, events) -> Tensor:
    """The goal task's part of a tick (eager, a few (B,) ops), in place on `events`: reaching the goal ends the
    episode with `reward.goal`; `reward.progress` pays the distance gained toward the beacon shown during the
    tick. Returns which worlds reached their goal (B,)."""
    reward, terminated, truncated = events[0], events[1], events[2]
    reached = torch.linalg.vector_norm(robot_pos - goal, dim=-1) < p.goal_tolerance
    gained = torch.linalg.vector_norm(beacon - before, dim=-1) - torch.linalg.vector_norm(beacon - robot_pos, dim=-1)
    reward.add_(p.reward.goal * reached + p.reward.progress * gained)
    terminated |= reached
    truncated &= ~terminated
    return reached
