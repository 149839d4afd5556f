"""The batched world: B independent copies of one scenario, stepped together as tensors.

One tick follows the WaterWorld demo's order for every scenario (world.md): act, move the robot and resolve
its wall contact, age the objects, check catches and contacts against the objects where they stand, move the
objects (bounce), remove old ones (waterworld rule), respawn, then sense. `World.step` runs the tick as three
pure tensor functions (robot; events and objects; sensing), optionally `torch.compile`d, and places the few
respawns eagerly between them. Every random number comes from the world's own `torch.Generator`, so a seed
fixes the whole trajectory.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from qnav.sim import geometry
from qnav.sim.config import (
    Boundary,
    CircleRange,
    ConfigError,
    ObstacleContact,
    RayDirection,
    Respawn,
    ScenarioConfig,
    Task,
    WallContact,
)
from qnav.sim.layouts import wall_segments

ACTION_NAMES = ("left", "right", "forward", "backward")
# action k changes the velocity by accel * ACTION_DELTAS[k]: 0: vx -= a, 1: vx += a, 2: vy -= a, 3: vy += a
ACTION_DELTAS = ((-1.0, 0.0), (1.0, 0.0), (0.0, -1.0), (0.0, 1.0))
VALUES_PER_RAY = ("wall_range", "target_range", "obstacle_range", "sensed_vx", "sensed_vy")


@dataclass
class StepOutput:
    """What one tick produced, per world. The events and clearance are the metrics' ground truth."""

    obs: Tensor  # (B, obs_dim) float32
    reward: Tensor  # (B,) float32
    terminated: Tensor  # (B,) bool: obstacle contact with `obstacle_contact: terminate`
    truncated: Tensor  # (B,) bool: `max_steps` reached
    caught: Tensor  # (B,) int32 targets caught this tick
    contacts: Tensor  # (B,) int32 obstacles touched this tick
    wall_contact: Tensor  # (B,) bool robot touched a wall (or was clamped)
    clearance: Tensor  # (B,) float32 smallest robot-obstacle surface distance when events were checked
    reached: Tensor  # (B,) bool the goal was reached (task goal; always false in the chase task)


def _mask(flags: Tensor) -> Tensor:
    """A bool mask from a uint8 (or bool) one, by way of float: inductor's CPU code vectorises that."""
    return flags.float() > 0.5


def _flag(mask: Tensor) -> Tensor:
    """A uint8 0/1 tensor from a bool mask, by way of float (see `_mask`); `.view(torch.bool)` reads it back."""
    return torch.where(mask, 1.0, 0.0).to(torch.uint8)


def _dynamic_batch(*tensors: Tensor) -> tuple[Tensor, ...]:
    """Views of `tensors` (n, ...) whose first dimension the compiled graphs take as dynamic (one graph for
    any n). A mark stays with its tensor, hence views; n == 1 is doubled, as size 1 would be specialised."""
    if tensors[0].shape[0] == 1:
        tensors = tuple(torch.cat((x, x)) for x in tensors)
    else:
        tensors = tuple(x.view(x.shape) for x in tensors)
    for x in tensors:
        torch._dynamo.mark_dynamic(x, 0)
    return tensors


FEW_WORLDS = 16  # up to this many worlds per World, the compiled tick is one graph (two after respawns)

STATE_FIELDS = ("robot_pos", "robot_vel", "obj_pos", "obj_vel", "obj_target", "obj_alive", "obj_age", "steps", "clock")


class World:
    """B worlds of one scenario on one device.

    State tensors (public, read them freely, write through `reset`/`step`): `robot_pos`, `robot_vel` (B, 2);
    `obj_pos`, `obj_vel` (B, N, 2); `obj_target`, `obj_alive` (B, N) bool; `obj_age` (B, N); `steps` (B,)
    ticks since the episode began; `clock` (B,) ticks since reset (the demo's clock). The goal task adds `goal`
    (B, 2) and `beacon` (B, 2), the point the laser shows as the target to reach: the goal itself, or the
    waypoint an attached planner (`attach`) puts there before each reading.
    """

    def __init__(
        self,
        config: ScenarioConfig,
        num_worlds: int = 1,
        device: str | torch.device = "cpu",
        seed: int | None = None,
        compile: bool = False,
    ) -> None:
        if num_worlds <= 0:
            raise ConfigError(f"num_worlds: must be > 0, got {num_worlds}")
        self.config = config
        self.num_worlds = num_worlds
        self.device = torch.device(device)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed if seed is not None else torch.seed())
        c, sensor = config, config.sensor
        self.num_objects = c.total_objects
        self.num_targets = c.n_targets if c.n_objects is None else round(c.n_objects * c.target_fraction)
        self.obs_dim = sensor.obs_dim
        self.clamp = c.boundary is Boundary.clamp
        self.waterworld_sensor = sensor.circle_range is CircleRange.waterworld
        self.waterworld_respawn = c.respawn is Respawn.waterworld

        segments = torch.tensor(wall_segments(c), dtype=torch.float32, device=self.device)
        self.seg_a, self.seg_e = segments[:, :2].contiguous(), (segments[:, 2:] - segments[:, :2]).contiguous()
        self.walls = geometry.Walls(self.seg_a, self.seg_e)
        # (K, 2) with columns contiguous (a transposed (2, K)): the graphs load ux and uy as plain vectors
        self.ray_dirs = self.ray_directions(c).T.contiguous().to(self.device).T
        self.action_deltas = torch.tensor(ACTION_DELTAS, device=self.device) * c.accel
        # Sub-steps keep each robot move below its radius, so it cannot tunnel through a wall.
        self.substeps = 1 if self.clamp else max(1, math.ceil(math.sqrt(2) * c.terminal_speed / c.robot_radius))
        self.obj_vel_scale = 1.0 / c.object_speed if sensor.normalize_velocity and c.object_speed > 0 else 1.0
        self.own_vel_scale = 1.0 / c.terminal_speed if sensor.normalize_velocity else 1.0
        self.spawn_reach = c.object_radius + c.spawn_margin
        # The compiled casting loop visits only so many objects in the laser's reach per world: the expected
        # count plus four standard deviations (Poisson) plus 4, a multiple of 4; worlds with more are read again
        # eagerly (see `geometry.cast_circles`). Dynamic: 24 of 50, stationary: 28 of 60 (in 300k readings of
        # random walks at most 21 and 20 were in reach).
        sensed = self.num_objects + (c.task is Task.goal and c.goal_visible)
        reach = sensor.max_range + c.object_radius + 1
        expected = sensed * min(1.0, math.pi * reach * reach / (c.width * c.height))
        slots = 4 * math.ceil((expected + 4 * math.sqrt(expected) + 4) / 4)
        self.sense_slots = slots if slots < sensed and not self.waterworld_sensor else None
        self.robot_reach = c.robot_radius + c.spawn_margin
        self._boxes: dict[float, tuple[Tensor, Tensor]] = {}

        B, N = num_worlds, self.num_objects
        zeros = lambda *shape, dtype=torch.float32: torch.zeros(*shape, dtype=dtype, device=self.device)
        self.robot_pos, self.robot_vel = zeros(B, 2), zeros(B, 2)
        self.obj_pos, self.obj_vel = zeros(B, N, 2), zeros(B, N, 2)
        self.obj_target = zeros(B, N, dtype=torch.bool)
        self.obj_alive = zeros(B, N, dtype=torch.bool)
        self.obj_age = zeros(B, N, dtype=torch.int64)
        self.obs = zeros(B, self.obs_dim)
        self.steps = zeros(B, dtype=torch.int64)
        self.clock = zeros(B, dtype=torch.int64)
        self.goal_task = c.task is Task.goal
        self.goal, self.beacon = zeros(B, 2), zeros(B, 2)
        self.show_beacon = self.goal_task and c.goal_visible
        self.planner = None  # e.g. qnav.planning.Guide: `update(world)` moves the beacon before each reading
        inner = segments[4:]  # the border box comes first
        self.inner_a, self.inner_b = inner[:, :2].contiguous(), inner[:, 2:].contiguous()
        self.compiled = compile
        if compile:  # each World (scenario, B) is a specialisation of the same code: allow many in one process
            torch._dynamo.config.recompile_limit = max(torch._dynamo.config.recompile_limit, 256)
            torch._dynamo.config.accumulated_recompile_limit = max(
                torch._dynamo.config.accumulated_recompile_limit, 4096
            )
        # The robot and object graphs read the (B, N, 2) state on x and y apart (stride 2): inductor's tiling
        # heuristic would leave such loops scalar; without it they vectorise (gathered loads), 3-7x faster.
        strided = {"cpp.enable_tiling_heuristics": False}
        maybe_compile = (lambda fn, **kw: torch.compile(fn, dynamic=False, **kw)) if compile else (lambda fn, **kw: fn)
        self._tick = None
        if num_worlds <= FEW_WORLDS:  # the tick is overhead-bound: fewer, larger graphs
            self._advance = maybe_compile(self._advance_impl, options=strided)
            self._sense_graphs = maybe_compile(self._sense_impl)
            self._tick = maybe_compile(self._tick_impl, options=strided) if compile else None
        else:  # compute-bound: graphs that inductor fuses without recomputing (see `_robot_impl`, `_sense_fused`)
            move, physics = (
                maybe_compile(self._robot_impl, options=strided),
                maybe_compile(self._physics_impl, options=strided),
            )
            cast, read = maybe_compile(self._cast), maybe_compile(self._reading)
            self._advance = lambda robot_pos, robot_vel, action, *state: physics(
                *move(robot_pos, robot_vel, action), *state
            )
            self._sense_graphs = lambda robot_pos, robot_vel, pos, vel, target, alive: self._sense_impl(
                robot_pos, robot_vel, pos, vel, target, alive, cast, read
            )
        self._free_pick_fused = maybe_compile(self._free_pick_impl)
        self.reset()

    @staticmethod
    def ray_directions(config: ScenarioConfig) -> Tensor:
        """Unit vectors (K, 2) of the laser's rays, in observation order."""
        angles = torch.tensor(config.sensor.ray_angles(), dtype=torch.float64)
        first, second = torch.cos(angles), torch.sin(angles)
        if config.sensor.direction is RayDirection.sin_cos:
            first, second = second, first
        return torch.stack((first, second), dim=-1).to(torch.float32)

    # ----------------------------------------------------------------------------------------------- state
    def state(self) -> tuple[Tensor, ...]:
        return tuple(getattr(self, name) for name in STATE_FIELDS)

    def snapshot(self) -> dict[str, Tensor]:
        """Everything that decides the worlds' future, copied (a checkpoint's part): `restore` continues exactly
        where this left off."""
        names = STATE_FIELDS + (("goal", "beacon") if self.goal_task else ())
        return {name: getattr(self, name).clone() for name in names} | {
            "obs": self.obs.clone(),
            "generator": self.generator.get_state(),
        }

    def restore(self, snapshot: dict[str, Tensor]) -> None:
        """Continue from `snapshot` (worlds of the same scenario and number)."""
        for name, value in snapshot.items():
            if name != "generator":
                setattr(self, name, value.to(self.device).clone())
        self.generator.set_state(snapshot["generator"])

    def _set_state(self, state: tuple[Tensor, ...]) -> None:
        for name, value in zip(STATE_FIELDS, state, strict=True):
            setattr(self, name, value)

    def _uniform(self, *shape: int) -> Tensor:
        return torch.rand(*shape, generator=self.generator, device=self.device)

    # ----------------------------------------------------------------------------------------------- reset
    def reset(self, mask: Tensor | None = None, seed: int | None = None) -> Tensor:
        """Start new episodes in the worlds where `mask` (B,) is true (all when None); returns all observations."""
        if seed is not None:
            self.generator.manual_seed(seed)
        c = self.config
        if mask is None:
            index = torch.arange(self.num_worlds, device=self.device)
        else:
            index = mask.to(self.device).reshape(-1).nonzero().squeeze(-1)
        n = index.numel()
        if n == 0:
            return self.obs
        if c.robot_start is not None:
            robot = torch.tensor(c.robot_start, dtype=torch.float32, device=self.device).expand(n, 2)
        else:
            robot = self._sample_free(n, 1, self.robot_reach, None).squeeze(1)
        N = self.num_objects
        if c.random_types:
            target = self._uniform(n, N) < c.target_fraction
        else:
            target = (torch.arange(N, device=self.device) < self.num_targets).expand(n, N)
        if c.random_initial_age:
            age = (self._uniform(n, N) * c.max_age).long()
        else:
            age = torch.zeros(n, N, dtype=torch.int64, device=self.device)
        # index_copy_/index_fill_ along dim 0 (the rows of `index` are distinct): fewer ops than `x[index] = v`
        self.robot_pos.index_copy_(0, index, robot)
        self.robot_vel.index_fill_(0, index, 0.0)
        keep_out = robot
        if self.goal_task:
            goal = self._sample_goal(robot)
            self.goal.index_copy_(0, index, goal)
            self.beacon.index_copy_(0, index, goal)
            keep_out = torch.stack((robot, goal), 1)
        self.obj_pos.index_copy_(0, index, self._sample_free(n, N, self.spawn_reach, keep_out))
        self.obj_vel.index_copy_(0, index, (self._uniform(n, N, 2) * 2 - 1) * c.object_speed)
        self.obj_target.index_copy_(0, index, target)
        self.obj_alive.index_fill_(0, index, True)
        self.obj_age.index_copy_(0, index, age)
        self.steps.index_fill_(0, index, 0)
        self.clock.index_fill_(0, index, 0)
        if self.planner is not None:
            self.planner.update(self)
        # a fresh tensor (out-of-place index_copy): earlier readings handed out stay as they were
        reading = self._sense_fused(*self._sensed_objects(index)) if self.compiled else self.sense(index)
        self.obs = self.obs.index_copy(0, index, reading)
        return self.obs

    def attach(self, planner) -> None:
        """Let `planner.update(world)` place the beacon (the waypoint shown as the target) before every reading."""
        if not self.goal_task:
            raise ConfigError("task: a planner guides the robot to a goal; this scenario's task is chase")
        self.planner = planner
        planner.update(self)
        self.obs = self.sense()

    def _sample_goal(self, robot: Tensor, tries: int = 16) -> Tensor:
        """A goal per start (n, 2): free, `goal_min_distance` away and, when `goal_behind_wall` and the layout
        has inner walls, out of the start's line of sight (so the way leads around a wall, through a doorway)."""
        c = self.config
        n = robot.shape[0]
        out, todo = robot.clone(), torch.ones(n, dtype=torch.bool, device=self.device)
        lo, span = self._box(self.robot_reach)
        for _ in range(250):
            cand = lo + self._uniform(n, tries, 2) * span
            ok, _ = self._is_free(cand, self.robot_reach, None)
            ok &= torch.linalg.vector_norm(cand - robot[:, None], dim=-1) >= c.goal_min_distance
            if c.goal_behind_wall and len(self.inner_a):
                ok &= geometry.segments_cross(robot[:, None].expand_as(cand), cand, self.inner_a, self.inner_b)
            first = ok.to(torch.uint8).argmax(-1)
            found = ok.any(-1) & todo
            out = torch.where(found[:, None], cand[torch.arange(n, device=self.device), first], out)
            todo &= ~found
            if not todo.any():
                return out
        raise ConfigError("goal_min_distance: no goal found that far from the start in 4000 tries")

    def _sample_free(self, n: int, count: int, reach: float, robot: Tensor | None, tries: int = 4) -> Tensor:
        """`count` free positions in each of `n` worlds: `tries` candidates per position at once, the first free
        one taken, the rare remainder drawn again until every position is free (rejection sampling)."""
        out = todo = None
        for _ in range(250):
            pick, found = self._free_pick(self._uniform(n, count, tries, 2), *self._box(reach), reach, robot)
            if out is None:  # the first round: its picks stand where found, the rest are drawn again
                out, todo = pick, ~found
            else:
                found &= todo
                out = torch.where(found[..., None], pick, out)
                todo &= ~found
            if not todo.any():
                return out
        raise ConfigError("spawn: no free position found in 1000 tries; the layout leaves too little free space")

    def _free_pick(self, unit: Tensor, lo: Tensor, span: Tensor, reach: float, robot: Tensor | None):
        """One round of `_sample_free`. Compiled worlds run it as a graph on float32 distances (batch dimension
        dynamic: one graph for any number of worlds or respawns), and again eagerly in the rare round where a
        distance lies within float32 rounding of its bound, so the answers are always the exact ones."""
        if self.compiled:
            n = unit.shape[0]
            args = _dynamic_batch(unit, *(() if robot is None else (robot,)))
            pick, found, close = self._free_pick_fused(args[0], lo, span, reach, args[1] if len(args) > 1 else None)
            if not bool(close):
                return pick[:n], found[:n]
        return self._free_pick_impl(unit, lo, span, reach, robot, exact=True)[:2]

    def _free_pick_impl(self, unit: Tensor, lo: Tensor, span: Tensor, reach: float, robot: Tensor | None, exact=False):
        """Candidates `lo + unit * span` (n, count, tries, 2): each position's first free one (n, count, 2),
        whether it has one (n, count), and `close` (see `_is_free`)."""
        n, count, tries = unit.shape[:3]
        cand = lo + unit * span
        ok, close = self._is_free(cand.reshape(n, count * tries, 2), reach, robot, exact)
        ok = ok.reshape(n, count, tries)
        first = ok.to(torch.uint8).argmax(dim=-1)  # the first free candidate of each position
        pick = torch.gather(cand, 2, first[..., None, None].expand(n, count, 1, 2)).squeeze(2)
        return pick, ok.any(dim=-1), close

    def _box(self, reach: float) -> tuple[Tensor, Tensor]:
        """(lo, hi - lo) of the box of centres `reach` inside the world, made once per reach."""
        box = self._boxes.get(reach)
        if box is None:
            lo = torch.tensor([reach, reach], device=self.device)
            hi = torch.tensor([self.config.width - reach, self.config.height - reach], device=self.device)
            box = self._boxes[reach] = (lo, hi - lo)
        return box

    @staticmethod
    def _at_least(fast: Tensor, bound: float, exact) -> tuple[Tensor, Tensor | None]:
        """`exact() >= bound` read from `fast` (equal to `exact()` up to float32 rounding, well below 1e-3),
        unless some value lies within 2e-3 of the bound: then `exact()` decides (the very same answers), or,
        when `exact` is None, the second value (a 0-dim bool, else None) says so."""
        close = ((fast - bound).abs() < 2e-3).any()
        if exact is None:
            return fast >= bound, close
        return (exact() if bool(close) else fast) >= bound, None

    def _is_free(
        self, points: Tensor, reach: float, robot: Tensor | None, exact: bool = True
    ) -> tuple[Tensor, Tensor | None]:
        """Free space: `reach` away from every wall and clear of the robot (walls rule only; the demo checks none).

        `robot` is (n, 2), or (n, P, 2) robot-sized places to keep clear (the goal task adds the goal). Returns
        (free, close): without `exact`, `close` (0-dim bool) says whether some answer came within float32
        rounding of its bound (see `_at_least`); with it, the answers are exact and `close` is None."""
        if self.clamp:
            free = torch.ones(points.shape[:-1], dtype=torch.bool, device=self.device)
            return free, None if exact else points.new_zeros((), dtype=torch.bool)
        px, py = points[..., 0], points[..., 1]
        wall = geometry.segment_distance_xy(px, py, self.seg_a, self.seg_e)
        ok, close = self._at_least(
            wall, reach, (lambda: geometry.segment_distance(points, self.seg_a, self.seg_e)) if exact else None
        )
        if robot is not None:
            places = robot if robot.dim() == 3 else robot[:, None, :]
            dx, dy = px[:, :, None] - places[:, None, :, 0], py[:, :, None] - places[:, None, :, 1]
            gap = (dx * dx + dy * dy).amin(-1).sqrt()
            exact_gap = lambda: torch.linalg.vector_norm(points[:, :, None, :] - places[:, None], dim=-1).amin(-1)
            clear, near = self._at_least(gap, self.config.robot_radius + reach, exact_gap if exact else None)
            ok = ok & clear
            close = None if exact else close | near
        return ok, close

    # ------------------------------------------------------------------------------------------------ step
    def step(self, action: Tensor) -> StepOutput:
        """Advance every world one tick with `action` (B,) in {0, 1, 2, 3}. Finished worlds are not reset."""
        # the waterworld rule's draws of this tick: the refill, then one age draw per slot
        rand = self._uniform(self.num_worlds, 1 + self.num_objects) if self.waterworld_respawn else None
        action = action.to(self.device).long().reshape(-1)
        before, inputs = self.robot_pos, (self.robot_pos, self.robot_vel, action, *self._graph_state(), rand)
        if self._tick is not None and self.planner is None:  # one graph, read again only after respawns
            state, need, events, overflow, obs = self._tick(*inputs, self.beacon)
        else:
            (state, need, events), obs = self._advance(*inputs), None
        self._set_state(state[:4] + tuple(flags.view(torch.bool) for flags in state[4:6]) + state[6:])
        need = need.view(torch.bool)
        if self.num_objects and bool(need.any()):  # respawns are few per tick: placed eagerly, exactly
            self._respawn(need)
            obs = None
        reached = self._goal_events(before, events) if self.goal_task else torch.zeros_like(events[1])
        if self.planner is not None:
            self.planner.update(self)
        if obs is None:
            self.obs = self._sense_fused(*self._sensed_objects())
        else:
            self.obs = self._read_again_if_crowded(overflow, obs, self._sensed_objects)
        return StepOutput(self.obs, *events, reached)

    def _goal_events(self, before: Tensor, events: tuple[Tensor, ...]) -> Tensor:
        """The goal task's part of a tick (eager, a few (B,) ops): reaching the goal ends the episode with
        `reward.goal`; `reward.progress` pays the distance gained toward the beacon shown during the tick."""
        c, reward, terminated, truncated = self.config, events[0], events[1], events[2]
        reached = torch.linalg.vector_norm(self.robot_pos - self.goal, dim=-1) < c.goal_tolerance
        gained = torch.linalg.vector_norm(self.beacon - before, dim=-1) - torch.linalg.vector_norm(
            self.beacon - self.robot_pos, dim=-1
        )
        reward.add_(c.reward.goal * reached + c.reward.progress * gained)
        terminated |= reached
        truncated &= ~terminated
        return reached

    def _sensed_objects(self, index: Tensor | None = None) -> tuple[Tensor, ...]:
        """What the laser sees: the objects, and in the goal task the beacon as one more (still) target."""
        state = (self.robot_pos, self.robot_vel, *self._graph_state()[:4])
        if index is not None:
            state = tuple(x.index_select(0, index) for x in state)
        if not self.show_beacon:
            return state
        return self._with_beacon(*state, self.beacon if index is None else self.beacon.index_select(0, index))

    @staticmethod
    def _with_beacon(robot_pos, robot_vel, pos, vel, target, alive, beacon) -> tuple[Tensor, ...]:
        b = robot_pos.shape[0]
        one = torch.ones(b, 1, dtype=torch.uint8, device=robot_pos.device)
        pos, vel = torch.cat((pos, beacon[:, None]), 1), torch.cat((vel, vel.new_zeros(b, 1, 2)), 1)
        return robot_pos, robot_vel, pos, vel, torch.cat((target, one), 1), torch.cat((alive, one), 1)

    def _graph_state(self) -> tuple[Tensor, ...]:
        """The object state as the graphs take it: the (B, N) masks as uint8 views (no copies), since inductor's
        CPU code loads and stores bool tensors element by element; the graphs hand masks back as uint8."""
        return (
            self.obj_pos,
            self.obj_vel,
            self.obj_target.view(torch.uint8),
            self.obj_alive.view(torch.uint8),
            self.obj_age,
            self.steps,
            self.clock,
        )

    def _respawn(self, need: Tensor) -> None:
        """New objects in the slots of `need` (B, N) at free positions, with fresh velocity and age."""
        c = self.config
        world, slot = need.nonzero(as_tuple=True)
        n = world.numel()
        where = (world, slot)
        self.obj_pos.index_put_(where, self._sample_free(n, 1, self.spawn_reach, self.robot_pos[world]).squeeze(1))
        self.obj_vel.index_put_(where, (self._uniform(n, 2) * 2 - 1) * c.object_speed)
        if c.random_types:
            self.obj_target.index_put_(where, self._uniform(n) < c.target_fraction)
        self.obj_age.index_put_(where, self.obj_age.new_zeros(()))  # cheaper than masked_fill_ with a (B, N) mask
        self.obj_alive.index_put_(where, self.obj_alive.new_ones(()))

    # Many worlds tick as four graphs (robot, events and objects, casting, reading): fused into one, inductor
    # would recompute the robot's sub-steps per object and the objects' moves per ray. A few worlds tick as
    # one (`_tick_impl`; `_advance_impl` and `_sense_impl` after respawns or with a planner), since there each
    # graph's call costs more than its loops.
    def _advance_impl(self, robot_pos, robot_vel, action, *state):
        return self._physics_impl(*self._robot_impl(robot_pos, robot_vel, action), *state)

    def _tick_impl(self, robot_pos, robot_vel, action, *state_and_beacon):
        """`_advance_impl`, then the reading of the new state (before any respawn): a few worlds' whole tick."""
        *state, beacon = state_and_beacon
        state, need, events = self._advance_impl(robot_pos, robot_vel, action, *state)
        sensed = state[:6] if not self.show_beacon else self._with_beacon(*state[:6], beacon)
        return state, need, events, *self._sense_impl(*sensed)

    def _robot_impl(self, robot_pos: Tensor, robot_vel: Tensor, action: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Accelerate, damp, move and resolve the walls: (position, velocity, wall contact)."""
        c = self.config
        robot_vel = (robot_vel + self.action_deltas[action]) * c.damping
        if self.clamp:  # the demo: clamp to [1, W-1] x [1, H-1] and stop
            robot_pos = robot_pos + robot_vel
            hi = torch.tensor([c.width - 1.0, c.height - 1.0], device=robot_pos.device)
            wall_contact = ((robot_pos < 1.0) | (robot_pos > hi)).any(-1)
            robot_pos = torch.minimum(robot_pos.clamp_min(1.0), hi)
            return robot_pos, torch.where(wall_contact[:, None], 0.0, robot_vel), wall_contact
        wall_contact = torch.zeros(robot_pos.shape[0], dtype=torch.bool, device=robot_pos.device)
        for _ in range(self.substeps):
            prev = robot_pos
            robot_pos = robot_pos + robot_vel / self.substeps
            push = torch.stack(
                geometry.segment_push_walls(*robot_pos.unbind(-1), *prev.unbind(-1), c.robot_radius, self.walls), -1
            )
            robot_pos = robot_pos + push
            push_len = torch.linalg.vector_norm(push, dim=-1, keepdim=True)
            touched = push_len > 0
            wall_contact = wall_contact | touched[:, 0]
            if c.wall_contact is WallContact.stop:
                robot_vel = torch.where(touched, 0.0, robot_vel)
            else:
                normal = push / push_len.clamp_min(1e-12)
                into = (robot_vel * normal).sum(-1, keepdim=True).clamp_max(0)
                robot_vel = robot_vel - torch.where(touched, into * normal, 0.0)
        return robot_pos, robot_vel, wall_contact

    def _physics_impl(
        self, robot_pos, robot_vel, wall_contact, obj_pos, obj_vel, obj_target, obj_alive, obj_age, steps, clock, rand
    ):
        """Events, object motion, ageing, rewards and episode ends after the robot has moved."""
        c = self.config
        N = self.num_objects
        clock = clock + 1
        steps = steps + 1

        # events, checked against the objects where they stand. The masks are 0/1 floats here (exact: products
        # and sums of small integers), as inductor's CPU code handles bool tensors element by element.
        obj_age = obj_age + obj_alive.long()
        target_flags, is_target, alive = obj_target, obj_target.float(), obj_alive.float()
        gap = torch.linalg.vector_norm(obj_pos - robot_pos[:, None, :], dim=-1) - (c.robot_radius + c.object_radius)
        touching = torch.where(gap < 0, alive, 0.0)
        caught = (touching * is_target).sum(-1).int()
        contacts = (touching * (1 - is_target)).sum(-1).int()
        obstacle = alive * (1 - is_target)
        clearance = torch.where(obstacle > 0.5, gap, geometry.INF).amin(-1) if N else steps * geometry.INF
        removed = touching * is_target if c.obstacle_contact is ObstacleContact.terminate else touching
        alive = alive * (1 - removed)
        obj_alive = alive > 0.5

        # the objects move and bounce
        if c.object_speed > 0:
            obj_pos, obj_vel = self._move_objects(obj_pos, obj_vel, obj_alive)

        # removal by age; the slots that respawn this tick
        if self.waterworld_respawn and N:
            refill_draw, age_draw = rand[:, 0], rand[:, 1:]
            check_age = (clock % c.age_check_every == 0)[:, None]
            obj_alive = obj_alive & ~(check_age & (obj_age > c.max_age) & (age_draw < c.age_removal_prob))
            refill = (obj_alive.sum(-1) < N) & (clock % c.refill_every == 0) & (refill_draw < c.refill_prob)
            first_dead = torch.nn.functional.one_hot((~obj_alive).long().argmax(-1), N).bool()
            need = first_dead & refill[:, None] & ~obj_alive
            need = _flag(need)
        else:
            need = (1 - alive).to(torch.uint8)

        reward = c.reward.target * caught + c.reward.obstacle * contacts + c.reward.step
        reward = reward + c.reward.wall * wall_contact
        if c.reward.safety_penalty > 0 and c.safety_distance > 0:
            near = clearance < c.safety_distance
            shortfall = 1 - clearance.clamp_min(0) / c.safety_distance
            reward = reward - torch.where(near, c.reward.safety_penalty * shortfall, 0.0)
        no = torch.zeros_like(wall_contact)
        terminated = contacts > 0 if c.obstacle_contact is ObstacleContact.terminate else no
        truncated = (steps >= c.max_steps) & ~terminated if c.max_steps is not None else no

        alive_flags = _flag(obj_alive)
        state = (robot_pos, robot_vel, obj_pos, obj_vel, target_flags, alive_flags, obj_age, steps, clock)
        return state, need, (reward.float(), terminated, truncated, caught, contacts, wall_contact, clearance)

    def _move_objects(self, pos: Tensor, vel: Tensor, alive: Tensor) -> tuple[Tensor, Tensor]:
        """The live objects' next positions and velocities (the others stay as they are), (B, N, 2) each.

        Works on x and y apart (no trailing axis of 2) and stacks only the results, so the compiled loop
        vectorises over the objects.
        """
        c = self.config
        (px, py), (vx, vy) = pos.unbind(-1), vel.unbind(-1)
        mx, my = px + vx, py + vy
        if self.clamp:  # the demo: flip the velocity sign outside [1, W-1] x [1, H-1]
            out_x, out_y = (mx < 1.0) | (mx > c.width - 1.0), (my < 1.0) | (my > c.height - 1.0)
            vx, vy = torch.where(out_x, -vx, vx), torch.where(out_y, -vy, vy)
            mx, my = mx.clamp(1.0, c.width - 1.0), my.clamp(1.0, c.height - 1.0)
        else:
            push_x, push_y = geometry.segment_push_walls(mx, my, px, py, c.object_radius, self.walls)
            mx, my = mx + push_x, my + push_y
            push_len = torch.linalg.vector_norm(torch.stack((push_x, push_y), -1), dim=-1)  # as the original
            scale = push_len.clamp_min(1e-12)
            normal_x, normal_y = push_x / scale, push_y / scale
            into = vx * normal_x + vy * normal_y
            bounce = (push_len > 0) & (into < 0)
            vx = torch.where(bounce, vx - 2 * into * normal_x, vx)
            vy = torch.where(bounce, vy - 2 * into * normal_y, vy)
        if c.object_collisions:
            moved, bounced = self._collide_objects(torch.stack((mx, my), -1), torch.stack((vx, vy), -1), alive)
            (mx, my), (vx, vy) = moved.unbind(-1), bounced.unbind(-1)
        mx, my = torch.where(alive, mx, px), torch.where(alive, my, py)
        vx, vy = torch.where(alive, vx, vel[..., 0]), torch.where(alive, vy, vel[..., 1])
        return torch.stack((mx, my), dim=-1), torch.stack((vx, vy), dim=-1)

    def _collide_objects(self, pos: Tensor, vel: Tensor, alive: Tensor) -> tuple[Tensor, Tensor]:
        """Equal-mass elastic collisions between overlapping, approaching objects (pairwise sums)."""
        rel = pos[:, :, None, :] - pos[:, None, :, :]  # (B, N, N, 2) from j to i
        dist = torch.linalg.vector_norm(rel, dim=-1)
        n = self.num_objects
        pair = alive[:, :, None] & alive[:, None, :] & ~torch.eye(n, dtype=torch.bool, device=pos.device)
        overlap = pair & (dist < 2 * self.config.object_radius) & (dist > 1e-9)
        normal = rel / dist.clamp_min(1e-9)[..., None]
        closing = ((vel[:, :, None, :] - vel[:, None, :, :]) * normal).sum(-1)  # < 0: approaching
        exchange = torch.where(overlap & (closing < 0), closing, 0.0)
        vel = vel - (exchange[..., None] * normal).sum(2)
        depth = torch.where(overlap, 2 * self.config.object_radius - dist, 0.0)
        pos = pos + 0.5 * (depth[..., None] * normal).sum(2)
        return pos, vel

    # ----------------------------------------------------------------------------------------------- sense
    def sense(self, index: Tensor | None = None) -> Tensor:
        """The laser reading of the current state, recomputed (eagerly) for the worlds in `index` (all if None).

        `World.obs` holds the reading of the last step or reset; call this after changing the state by hand.
        """
        return self._sense_eager(*self._sensed_objects(index))

    def _sense_eager(self, robot_pos, robot_vel, pos, vel, target, alive) -> Tensor:
        _, *cast = self._cast(robot_pos, pos, alive, unroll=False)
        return self._reading(robot_vel, vel, target, *cast)

    def _sense_fused(self, robot_pos, robot_vel, pos, vel, target, alive) -> Tensor:
        """`sense` by the compiled graphs (`_sense_graphs`; for many worlds, casting and reading apart, as the
        casting loop vectorises only without the payload's gathers), for all worlds after a step or for the few
        a reset starts (`_dynamic_batch`: one graph for every count). The rare worlds with more objects in reach
        than the loop's slots are read again eagerly."""
        n = robot_pos.shape[0]
        state = (robot_pos, robot_vel, pos, vel, target, alive)
        if self.num_worlds > 1:  # a single world reads with a static graph
            robot_pos, robot_vel, pos, vel, target, alive = _dynamic_batch(*state)
        overflow, obs = self._sense_graphs(robot_pos, robot_vel, pos, vel, target, alive)
        return self._read_again_if_crowded(None if overflow is None else overflow[:n], obs[:n], lambda: state)

    def _read_again_if_crowded(self, overflow: Tensor | None, obs: Tensor, state) -> Tensor:
        """`obs` with the worlds flagged in `overflow` read again eagerly from `state()`."""
        if overflow is None or not bool(overflow.any()):
            return obs
        redo = overflow.nonzero().squeeze(-1)
        return obs.index_copy(0, redo, self._sense_eager(*(x.index_select(0, redo) for x in state())))

    def _sense_impl(self, robot_pos, robot_vel, pos, vel, target, alive, cast=None, read=None):
        """(overflow, reading): `_cast`, then `_reading` (or the given compiled forms of each)."""
        overflow, *hits = (cast or self._cast)(robot_pos, pos, alive)
        return overflow, (read or self._reading)(robot_vel, vel, target, *hits)

    def _cast(self, robot_pos, obj_pos, obj_alive, unroll: bool = True) -> tuple[Tensor | None, ...]:
        """(overflow, the rays' nearest wall (B, K), and their nearest live object's key, range, index (B, K));
        `overflow` (B,) or None: see `geometry.cast_circles`'s slots."""
        c, max_range = self.config, self.config.sensor.max_range
        wall_t = geometry.cast_segments(
            robot_pos, self.ray_dirs, max_range, self.seg_a, self.seg_e, self.waterworld_sensor
        )
        if not obj_pos.shape[1]:
            return None, wall_t
        alive = _mask(obj_alive)  # bool or the graphs' uint8 (see `_graph_state`)
        unroll = unroll and self.compiled
        *hits, overflow = geometry.cast_circles(
            robot_pos,
            self.ray_dirs,
            max_range,
            obj_pos,
            c.object_radius,
            alive,
            self.waterworld_sensor,
            unroll,
            self.sense_slots if unroll else None,
        )
        return overflow, wall_t, *hits

    def _reading(self, robot_vel, obj_vel, obj_target, wall_t, key=None, rng=None, index=None) -> Tensor:
        """The (B, 152) observation from the casting's results: 5 values per ray, then the robot's velocity."""
        max_range = self.config.sensor.max_range
        B, K = wall_t.shape
        if key is not None:
            item = key < wall_t  # walls win ties (tested first in the demo)
            is_target = torch.gather(_mask(obj_target), 1, index)
            sensed_vx = torch.gather(obj_vel[..., 0], 1, index) * self.obj_vel_scale
            sensed_vy = torch.gather(obj_vel[..., 1], 1, index) * self.obj_vel_scale
        else:
            item = torch.zeros_like(wall_t, dtype=torch.bool)
            is_target, rng, sensed_vx, sensed_vy = item, wall_t, torch.zeros_like(wall_t), torch.zeros_like(wall_t)
        ones = torch.ones_like(wall_t)
        wall_val = torch.where(~item & (wall_t <= max_range), wall_t / max_range, ones)
        target_val = torch.where(item & is_target, rng / max_range, ones)
        obstacle_val = torch.where(item & ~is_target, rng / max_range, ones)
        sensed_vx, sensed_vy = torch.where(item, sensed_vx, 0.0), torch.where(item, sensed_vy, 0.0)
        rays = torch.stack((wall_val, target_val, obstacle_val, sensed_vx, sensed_vy), dim=-1)
        return torch.cat((rays.reshape(B, K * 5), robot_vel * self.own_vel_scale), dim=-1)

    # ----------------------------------------------------------------------------------------------- truth
    def clearance(self) -> Tensor:
        """Smallest robot-obstacle surface distance now, (B,); inf when no obstacle is present."""
        c = self.config
        dx = self.obj_pos[..., 0] - self.robot_pos[:, 0, None]
        dy = self.obj_pos[..., 1] - self.robot_pos[:, 1, None]
        nearest = torch.where(self.obj_alive & ~self.obj_target, dx * dx + dy * dy, geometry.INF).amin(-1)
        return nearest.sqrt() - (c.robot_radius + c.object_radius)
