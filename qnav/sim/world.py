"""The batched world: B independent copies of one scenario, stepped together as tensors.

`World` holds the state, starts episodes (`reset`) and ticks (`step`); the tick's physics is
`qnav.sim.physics`, the laser `qnav.sim.sensing`, free positions `qnav.sim.spawn`, and `compile_plan` says how
the tick runs as graphs (the optional goal inputs join each reading after them). Every random number comes from
the world's own `torch.Generator`, so a seed fixes the whole trajectory.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import torch
from torch import Tensor

from qnav.sim import aot, geometry, layouts, native, native_tick, sensing
from qnav.sim.config import ConfigError, ScenarioConfig, Task
from qnav.sim.graphs import dynamic_batch
from qnav.sim.layouts import wall_segments
from qnav.sim.physics import NO_COMMAND, Physics, advance, events_and_objects, goal_events, move_robot, wall_reach
from qnav.sim.sensing import Laser
from qnav.sim.spawn import FreeSpace, Spawner, free_pick

STATE_FIELDS = ("robot_pos", "robot_vel", "obj_pos", "obj_vel", "obj_target", "obj_alive", "obj_age", "steps", "clock")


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


FEW_WORLDS = 16  # up to this many worlds per World, the compiled tick is one graph (two after respawns)


@dataclass(frozen=True)
class Graphs:
    """The tick's functions as a World runs them (`compile_plan`); the state goes in as `World._graph_state`."""

    advance: Callable  # (robot_pos, robot_vel, action, *state, rand) -> (state, respawn slots, events)
    sense: Callable  # (robot_pos, robot_vel, obj_pos, obj_vel, obj_target, obj_alive) -> (overflow, reading)
    tick: Callable | None  # (*advance's inputs, beacon) -> advance's outputs, then sense's of the new state
    free_pick: Callable | None  # `spawn.free_pick` with the world's free space bound


def tick(
    physics: Physics,
    laser: Laser,
    show_beacon: bool,
    goal_range: float | None,
    robot_pos,
    robot_vel,
    action,
    *state_and_beacon,
):
    """`advance`, then the reading of the new state (before any respawn) and, with `goal_range` (the goal inputs
    on), the goal inputs toward the beacon (else None): a few worlds' whole tick."""
    *state, beacon = state_and_beacon
    state, need, events = advance(physics, robot_pos, robot_vel, action, *state)
    sensed = state[:6] if not show_beacon else (*state[:6], beacon)
    extras = None if goal_range is None else sensing.goal_inputs(state[0], beacon, goal_range)
    return state, need, events, *sensing.sense(laser, *sensed, unroll=True), extras


def tick_example(physics: Physics, num_worlds: int) -> tuple[Tensor | None, ...]:
    """Inputs of `tick` (zeros) in the shapes, dtypes and layout `World.step` gives it."""
    B, N, device = num_worlds, physics.num_objects, physics.action_deltas.device
    zeros = lambda *shape, dtype=torch.float32: torch.zeros(*shape, dtype=dtype, device=device)
    masks = zeros(B, N, dtype=torch.uint8), zeros(B, N, dtype=torch.uint8)
    rand = zeros(B, 1 + N) if physics.waterworld_respawn else None
    objects = (zeros(B, N, 2), zeros(B, N, 2), *masks, zeros(B, N, dtype=torch.int64))
    clocks = (zeros(B, dtype=torch.int64), zeros(B, dtype=torch.int64))
    return zeros(B, 2), zeros(B, 2), zeros(B, dtype=torch.int64), *objects, *clocks, rand, zeros(B, 2)


def compile_plan(
    config: ScenarioConfig,
    physics: Physics,
    laser: Laser,
    space: FreeSpace,
    num_worlds: int,
    compile: bool,
    native_kernels: bool = False,
) -> Graphs:
    """How the tick runs: the pure functions of `physics`, `sensing` and `spawn`, as `torch.compile`d graphs
    when `compile` (else eagerly, the same functions; with `native_kernels`, the C kernels that compiled worlds on
    the CPU use: the reading, and the physics where `native_tick` runs it).

    A tick is `physics.advance` (the robot, then events and objects), the respawns (eager: few per tick, placed
    exactly), then `sensing.sense` (casting, then reading). The goal inputs (`sensor.goal_inputs`) join the reading
    eagerly, a few ops on (B, 2), except in a few worlds' tick graph, where an eager op would cost more than the
    whole of them inside it. Many worlds tick as two graphs (robot, events and objects: fused into one, inductor
    would recompute the robot's sub-steps per object) and a reading: on the CPU the C kernel of `qnav.sim.native`
    (4x the compiled graphs' speed, which test every ray against every object in reach with buffers between their
    loops), elsewhere one `sensing.sense` graph. A few worlds (up to `FEW_WORLDS`) tick as one graph (`tick`), since
    there each graph's call costs more than its loops; they are read again (`sense`) only after respawns or with a
    guide, which moves the beacon between the move and the reading. With the C kernel, a few worlds (two or more)
    tick as the advance graph and the kernel's reading, whose call costs less than the reading inside the graph.
    On the CPU without object collisions or social force, many worlds' physics is instead the C kernel of
    `qnav.sim.native_tick` (each circle tests only the walls near it; 3-4x the two graphs at B = 1024), and the
    spawn rounds are its kernel too (`spawn.Spawner`), in one layout or a pool's.
    Resets read with `sense` and spawn rounds run `free_pick`; as graphs, both take their batch dimension dynamic
    (one graph for any count; see `graphs.dynamic_batch`). The robot and object graphs read the (B, N, 2) state on x and
    y apart (stride 2): inductor's tiling heuristic would leave such loops scalar, without it they vectorise
    (gathered loads). A single world on the CPU (the Gymnasium env) runs its tick as an AOTInductor package
    (`qnav.sim.aot`): the same graph without dynamo's and the Python wrapper's cost per call, which is most of its
    tick.
    """
    if compile:  # each World (scenario, B) is a specialisation of the same code: allow many in one process
        torch._dynamo.config.recompile_limit = max(torch._dynamo.config.recompile_limit, 256)
        torch._dynamo.config.accumulated_recompile_limit = max(torch._dynamo.config.accumulated_recompile_limit, 4096)
    strided = {"cpp.enable_tiling_heuristics": False}
    gathers = None
    if config.layout_pool:  # the worlds' walls are gathered by computed indices, in bounds by construction: without
        gathers = {"assert_indirect_indexing": False}  # inductor's check of each index, those loops vectorise (3x)
        strided |= gathers
        if compile:
            physics.walls.compile_push(strided)

    def graph(fn, *bound, options=None, **keywords):
        fn = partial(fn, *bound, **keywords)
        return torch.compile(fn, dynamic=False, options=options) if compile else fn

    use_native = (compile or native_kernels) and native.available(physics.action_deltas.device, laser.ray_dirs.shape[0])
    show_beacon = config.task is Task.goal and config.goal_visible
    goal_range = config.sensor.goal_range if config.sensor.goal_inputs else None
    if num_worlds <= FEW_WORLDS:  # the tick is overhead-bound: fewer, larger graphs
        bound = (physics, laser, show_beacon, goal_range)
        # the advance graph, then the C kernel's reading; a pool's worlds' walls change, which a package would bake
        if not compile or (use_native and num_worlds > 1) or config.layout_pool:
            whole_tick = None
        elif num_worlds == 1 and physics.action_deltas.device.type == "cpu":
            example = tick_example(physics, num_worlds)
            whole_tick = aot.compile_tick(partial(tick, *bound), example, repr(config), strided)
        else:
            whole_tick = graph(tick, *bound, options=strided)
        step = graph(advance, physics, options=strided)
        if native_kernels and not compile and native_tick.supports(physics):  # uncompiled: the C kernel's physics
            step = native_tick.Advance(physics)
        return Graphs(
            advance=step,
            sense=partial(native.sense, laser) if use_native else graph(sensing.sense, laser, unroll=compile),
            tick=whole_tick,
            free_pick=graph(free_pick, space, options=gathers) if compile else None,
        )
    # compute-bound: graphs that inductor fuses without recomputing
    move, events = graph(move_robot, physics, options=strided), graph(events_and_objects, physics, options=strided)

    def advance_apart(robot_pos, robot_vel, action, *state):
        return events(*move(robot_pos, robot_vel, action), *state)

    sense = partial(native.sense, laser) if use_native else graph(sensing.sense, laser, unroll=compile)
    if (compile or native_kernels) and native_tick.supports(physics):  # on the CPU: a C kernel
        advance_apart = native_tick.Advance(physics)
    return Graphs(advance_apart, sense, None, graph(free_pick, space, options=gathers) if compile else None)


class World:
    """B worlds of one scenario on one device.

    State tensors (public, read them freely, write through `reset`/`step`): `robot_pos`, `robot_vel` (B, 2);
    `obj_pos`, `obj_vel` (B, N, 2); `obj_target`, `obj_alive` (B, N) bool; `obj_age` (B, N); `steps` (B,)
    ticks since the episode began; `clock` (B,) ticks since reset (the demo's clock). The goal task adds `goal`
    (B, 2) and `beacon` (B, 2), the point the laser shows as the target to reach (and `sensor.goal_inputs`
    points at): the goal itself, or the waypoint an attached guide (`attach`) puts there before each reading.
    With `action_latency` k > 0, `action_queue` (B, k) holds the actions chosen and not yet applied, oldest
    first (`NO_COMMAND` at an episode's start). With `layout_pool` P > 0, `layout` (B,) is each world's plan of
    the pool, drawn again at each reset (`walls_of` gives a world's walls).

    `compile`: the tick and resets as graphs (`compile_plan`). `native_kernels`: an uncompiled world on the CPU
    ticks with the C kernels that compiled ones use, the reading of `qnav.sim.native` (within 1-2 float32 ulps of
    the torch reading) and, without object collisions or social force, the physics of `qnav.sim.native_tick`
    (within float32 rounding of the eager tick), where a C compiler builds them: the Gymnasium envs' path
    without a build.
    """

    ray_directions = staticmethod(sensing.ray_directions)

    def __init__(
        self,
        config: ScenarioConfig,
        num_worlds: int = 1,
        device: str | torch.device = "cpu",
        seed: int | None = None,
        compile: bool = False,
        native_kernels: bool = False,
    ) -> None:
        if num_worlds <= 0:
            raise ConfigError(f"num_worlds: must be > 0, got {num_worlds}")
        self.config = config
        self.num_worlds = num_worlds
        self.device = torch.device(device)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed if seed is not None else torch.seed())
        c = config
        self.num_objects = c.total_objects
        self.num_targets = c.num_targets
        self.obs_dim = c.sensor.obs_dim
        self.goal_task = c.task is Task.goal
        self.show_beacon = self.goal_task and c.goal_visible
        self.goal_inputs = c.sensor.goal_inputs  # the beacon's bearing and distance after the laser's values

        self.pool_size = c.layout_pool
        self.layout = torch.zeros(num_worlds, dtype=torch.int64, device=self.device)
        if self.pool_size:
            pool = layouts.layout_pool(c)
            space = FreeSpace.of(c, pool.segments.to(self.device), pool)
            walls = geometry.WorldWalls(
                pool.segments.to(self.device), num_worlds, c.width, c.height, wall_reach(c), layouts.PADDING
            )
        else:
            space = FreeSpace.of(c, torch.tensor(wall_segments(c), dtype=torch.float32, device=self.device))
            walls = geometry.Walls(space.seg_a, space.seg_e)
        self.physics = Physics.of(c, walls, self.device)
        self.laser = Laser.of(c, space.seg_a, space.seg_e)
        self.ray_dirs = self.laser.ray_dirs
        self.compiled = compile
        self.graphs = compile_plan(c, self.physics, self.laser, space, num_worlds, compile, native_kernels)
        # resets read as steps do: the compiled graphs, or the C kernel
        self.fused_reading = compile or (native_kernels and native.available(self.device, self.ray_dirs.shape[0]))
        self.spawn = Spawner(space, self.generator, self.graphs.free_pick)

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
        self.goal, self.beacon = zeros(B, 2), zeros(B, 2)
        self.guide = None  # e.g. qnav.planning.Guide: `update(world)` moves the beacon before each reading
        self.latency = c.action_latency
        self.action_queue = torch.full((B, self.latency), NO_COMMAND, dtype=torch.int64, device=self.device)
        self.range_noise = c.sensor.range_noise / c.sensor.max_range  # in the reading's units
        self.drop_prob = c.sensor.drop_prob
        self.reset()

    # ----------------------------------------------------------------------------------------------- state
    @property
    def seg_a(self) -> Tensor:
        """(S, 2) wall starts (of world 0's plan, in a `layout_pool`)."""
        return self.walls_of(0)[0]

    @property
    def seg_e(self) -> Tensor:
        """(S, 2) wall end - start (of world 0's plan, in a `layout_pool`)."""
        return self.walls_of(0)[1]

    def walls_of(self, world: int) -> tuple[Tensor, Tensor]:
        """(starts, ends - starts) of world `world`'s walls, (S, 2) each (its plan's, without the padding)."""
        seg_a, seg_e = self.spawn.space.seg_a, self.spawn.space.seg_e
        if not self.pool_size:
            return seg_a, seg_e
        plan = int(self.layout[world])
        real = seg_a[plan, :, 0] > layouts.PADDING[0]
        return seg_a[plan][real], seg_e[plan][real]

    def state(self) -> tuple[Tensor, ...]:
        return tuple(getattr(self, name) for name in STATE_FIELDS)

    def snapshot(self) -> dict[str, Tensor]:
        """Everything that decides the worlds' future, copied (a checkpoint's part): `restore` continues exactly
        where this left off."""
        names = STATE_FIELDS + (("goal", "beacon") if self.goal_task else ())
        names += ("action_queue",) if self.latency else ()
        names += ("layout",) if self.pool_size else ()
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
        if self.pool_size:
            self.physics.walls.assign(torch.arange(self.num_worlds, device=self.device), self.layout)

    def _set_state(self, state: tuple[Tensor, ...]) -> None:
        for name, value in zip(STATE_FIELDS, state, strict=True):
            setattr(self, name, value)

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

    def _uniform(self, *shape: int) -> Tensor:
        return torch.rand(*shape, generator=self.generator, device=self.device)

    # ----------------------------------------------------------------------------------------------- reset
    def reset(self, mask: Tensor | None = None, seed: int | None = None) -> Tensor:
        """Start new episodes in the worlds where `mask` (B,) is true (all when None); returns all observations."""
        if seed is not None:
            self.generator.manual_seed(seed)
        c, space = self.config, self.spawn.space
        if mask is None:
            index = torch.arange(self.num_worlds, device=self.device)
        else:
            index = mask.to(self.device).reshape(-1).nonzero().squeeze(-1)
        n = index.numel()
        if n == 0:
            return self.obs
        plan = None
        if self.pool_size:  # a fresh plan of the pool for each new episode
            plan = (self._uniform(n) * self.pool_size).long().clamp_max(self.pool_size - 1)
            self.layout.index_copy_(0, index, plan)
            self.physics.walls.assign(index, plan)
        if c.robot_start is not None:
            robot = torch.tensor(c.robot_start, dtype=torch.float32, device=self.device).expand(n, 2)
        else:
            robot = self.spawn.free(n, 1, space.robot_reach, None, layout=plan).squeeze(1)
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
            goal = self.spawn.goal(robot)
            self.goal.index_copy_(0, index, goal)
            self.beacon.index_copy_(0, index, goal)
            keep_out = torch.stack((robot, goal), 1)
        self.obj_pos.index_copy_(0, index, self.spawn.free(n, N, space.object_reach, keep_out, layout=plan))
        self.obj_vel.index_copy_(0, index, (self._uniform(n, N, 2) * 2 - 1) * c.object_speed)
        self.obj_target.index_copy_(0, index, target)
        self.obj_alive.index_fill_(0, index, True)
        self.obj_age.index_copy_(0, index, age)
        self.steps.index_fill_(0, index, 0)
        self.clock.index_fill_(0, index, 0)
        if self.latency:
            self.action_queue.index_fill_(0, index, NO_COMMAND)
        if self.guide is not None:
            self.guide.update(self)
        objects = self._sensed_objects(index)
        reading = self._sense_fused(*objects) if self.fused_reading else self._sense_eager(*objects)
        # a fresh tensor (out-of-place index_copy): earlier readings handed out stay as they were
        self.obs = self.obs.index_copy(0, index, self._with_extras(self._perceive(reading), index))
        return self.obs

    def attach(self, guide) -> None:
        """Let `guide.update(world)` place the beacon (the waypoint shown as the target) before every reading."""
        if not self.goal_task:
            raise ConfigError("task: a guide leads the robot to a goal; this scenario's task is chase")
        self.guide = guide
        guide.update(self)
        self.obs = self.sense()

    # ------------------------------------------------------------------------------------------------ step
    def step(self, action: Tensor) -> StepOutput:
        """Advance every world one tick with `action` (B,) in {0, 1, 2, 3} (applied `action_latency` ticks later).
        Finished worlds are not reset."""
        # the waterworld rule's draws of this tick: the refill, then one age draw per slot
        rand = self._uniform(self.num_worlds, 1 + self.num_objects) if self.physics.waterworld_respawn else None
        action = action.to(self.device).long().reshape(-1)
        if self.latency:  # apply the oldest queued action, queue this one
            queue = self.action_queue
            action, self.action_queue = queue[:, 0], torch.cat((queue[:, 1:], action[:, None]), 1)
        before, inputs = self.robot_pos, (self.robot_pos, self.robot_vel, action, *self._graph_state(), rand)
        if self.graphs.tick is not None and self.guide is None:  # one graph, read again only after respawns
            state, need, events, overflow, obs, extras = self.graphs.tick(*inputs, self.beacon)
        else:
            (state, need, events), obs, extras = self.graphs.advance(*inputs), None, None
        self._set_state(state[:4] + tuple(flags.view(torch.bool) for flags in state[4:6]) + state[6:])
        if isinstance(self.graphs.advance, native_tick.Advance):  # the C kernel lists the slots to respawn as it ticks
            where = self.graphs.advance.respawns()
        else:
            need = need.view(torch.bool)
            where = need.nonzero(as_tuple=True) if self.num_objects and bool(need.any()) else None
        if where is not None:  # respawns are few per tick: placed eagerly, exactly
            self._respawn(where)
            obs = None
        if self.goal_task:
            reached = goal_events(self.physics, before, self.robot_pos, self.goal, self.beacon, events)
        else:
            reached = torch.zeros_like(events[1])
        if self.guide is not None:
            self.guide.update(self)
        if obs is None:
            obs, extras = self._sense_fused(*self._sensed_objects()), None
        else:
            obs = self._read_again_if_crowded(overflow, obs, self._sensed_objects)
        self.obs = self._with_extras(self._perceive(obs), extras=extras)
        return StepOutput(self.obs, *events, reached)

    def _respawn(self, where: tuple[Tensor, Tensor]) -> None:
        """New objects in the slots `where` (world and slot indices) at free positions, with fresh velocity and age."""
        c = self.config
        world = where[0]
        n = world.numel()
        plan = self.layout[world] if self.pool_size else None
        self.obj_pos.index_put_(
            where, self.spawn.free(n, 1, self.spawn.space.object_reach, self.robot_pos[world], layout=plan).squeeze(1)
        )
        self.obj_vel.index_put_(where, (self._uniform(n, 2) * 2 - 1) * c.object_speed)
        if c.random_types:
            self.obj_target.index_put_(where, self._uniform(n) < c.target_fraction)
        self.obj_age.index_put_(where, self.obj_age.new_zeros(()))  # cheaper than masked_fill_ with a (B, N) mask
        self.obj_alive.index_put_(where, self.obj_alive.new_ones(()))

    # ----------------------------------------------------------------------------------------------- sense
    def sense(self, index: Tensor | None = None) -> Tensor:
        """The laser reading of the current state, recomputed (eagerly) for the worlds in `index` (all if None).

        `World.obs` holds the reading of the last step or reset; call this after changing the state by hand.
        """
        return self._with_extras(self._perceive(self._sense_eager(*self._sensed_objects(index))), index)

    def _perceive(self, reading: Tensor) -> Tensor:
        """The exact laser `reading` of some worlds as the robot's laser returns it: `sensing.perceive` with the
        range noise and dropped rays drawn from the world's generator (the reading itself when both are off)."""
        if not (self.range_noise or self.drop_prob):
            return reading
        shape = (reading.shape[0], self.laser.ray_dirs.shape[0])
        noise = dropped = None
        if self.range_noise:
            noise = torch.randn(*shape, generator=self.generator, device=self.device) * self.range_noise
        if self.drop_prob:
            dropped = self._uniform(*shape) < self.drop_prob
        return sensing.perceive(reading, noise, dropped)

    def _with_extras(self, reading: Tensor, index: Tensor | None = None, extras: Tensor | None = None) -> Tensor:
        """The observation of the worlds in `index` (all if None): the laser's `reading`, then the goal inputs
        (`sensor.goal_inputs`) toward the beacon: `extras` when the tick's graph gave them, else computed here."""
        if not self.goal_inputs:
            return reading
        if extras is None:
            robot, beacon = self.robot_pos, self.beacon
            if index is not None:
                robot, beacon = robot.index_select(0, index), beacon.index_select(0, index)
            extras = sensing.goal_inputs(robot, beacon, self.config.sensor.goal_range)
        return torch.cat((reading, extras), -1)

    def _sense_eager(self, *state: Tensor) -> Tensor:
        return sensing.sense(self.laser, *state)[1]

    def _sense_fused(self, *state: Tensor) -> Tensor:
        """`sense` by the compiled graphs (`graphs.sense`), for all worlds after a step or for the few a reset
        starts (`dynamic_batch`: one graph for every count). The rare worlds with more objects in reach than
        the casting loop's slots are read again eagerly."""
        n = state[0].shape[0]
        # a single world reads with a static graph, the C kernel (`native.sense`) takes any count as it is
        graph = self.num_worlds > 1 and self.compiled and getattr(self.graphs.sense, "func", None) is not native.sense
        overflow, obs = self.graphs.sense(*(dynamic_batch(*state) if graph else state))
        return self._read_again_if_crowded(None if overflow is None else overflow[:n], obs[:n], lambda: state)

    def _read_again_if_crowded(self, overflow: Tensor | None, obs: Tensor, state) -> Tensor:
        """`obs` with the worlds flagged in `overflow` read again eagerly from `state()`."""
        if overflow is None or not bool(overflow.any()):
            return obs
        redo = overflow.nonzero().squeeze(-1)
        again = (None if x is None else x.index_select(0, redo) for x in state())
        return obs.index_copy(0, redo, self._sense_eager(*again))

    def _sensed_objects(self, index: Tensor | None = None) -> tuple[Tensor, ...]:
        """What the laser reads (`sensing.sense`'s state): the robot and the objects, and in the goal task the
        beacon; in a `layout_pool`, no beacon and each world's plan."""
        state = (self.robot_pos, self.robot_vel, *self._graph_state()[:4])
        if self.pool_size:
            state = (*state, self.layout)
        if index is not None:
            state = tuple(x.index_select(0, index) for x in state)
        if self.pool_size:
            return *state[:-1], None, state[-1]
        if not self.show_beacon:
            return state
        return *state, self.beacon if index is None else self.beacon.index_select(0, index)

    # ----------------------------------------------------------------------------------------------- truth
    def clearance(self) -> Tensor:
        """Smallest robot-obstacle surface distance now, (B,); inf when no obstacle is present."""
        c = self.config
        dx = self.obj_pos[..., 0] - self.robot_pos[:, 0, None]
        dy = self.obj_pos[..., 1] - self.robot_pos[:, 1, None]
        nearest = torch.where(self.obj_alive & ~self.obj_target, dx * dx + dy * dy, geometry.INF).amin(-1)
        return nearest.sqrt() - (c.robot_radius + c.object_radius)
